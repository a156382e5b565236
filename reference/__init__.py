"""shadecmp's references: exact and physical ground truth with Mitsuba 3 (docs/design.md §4)::

    ref = reference.render("seed-example-2", tier="exact")            # shading error's truth
    ref = reference.render("seed-example-2", tier="physical",         # model error's truth
                           stderr=0.002)
    ref.image, ref.variance, ref.spp, ref.mapping
    parts = reference.decompose("seed-example-2")                     # where the model error
    parts.parts, parts.total, parts.materials                         # comes from
    reference.materials_table("seed-coefficients").to_dict()          # fitted materials

:mod:`reference.cache` is the disk cache of references (``reference.cache.entries()``,
``clear()``, ``prune(max_bytes)``; ``shadecmp cache``).

Imports flow ``localmodel`` ← ``reference`` ← ``compare``.

Two threads may import this package at once. A Dask worker that joins a running study
unpickles a :class:`Reference` it fetches from another worker (importing
``reference.tiers``) on its event loop while its task thread runs ``import reference``.
That is why no module here imports the package itself (``from . import module``,
``import reference.module``): siblings are imported by name (``from .module import name``).
Such an import waits until this ``__init__`` has finished, and this ``__init__`` waits for
the module that is importing. Python breaks that deadlock by handing one thread a
partly initialised module, and the result is an ImportError
(``tests/test_architecture.py`` checks both).
"""

from localmodel import _platform  # noqa: F401  (LLVM and the Mitsuba variant first)

from . import cache
from .decomposition import ModelErrorDecomposition, decompose
from .materials import MaterialsTable, materials_table
from .exact import Hits, part_masks, trace
from .fitting import Fit, fit, fit_gl_material, fit_to_gl
from .physical import physical_mapping
from .surfaces import Surface, surfaces
from .tiers import DEFAULT_MAX_SPP, DEFAULT_STDERR, TIERS, Reference, forget, render

__all__ = ["TIERS", "Reference", "render", "forget", "DEFAULT_STDERR", "DEFAULT_MAX_SPP",
           "Surface", "surfaces", "Hits", "trace", "part_masks", "physical_mapping", "cache", "decompose",
           "ModelErrorDecomposition", "MaterialsTable", "materials_table", "Fit", "fit", "fit_gl_material", "fit_to_gl"]
