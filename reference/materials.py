"""The fitted materials of a scene: per lit object, GL's shininess, the closed-form α and the
GGX and Beckmann microfacet fits with their residuals (:mod:`reference.fitting`), as a
table the report prints (``results.json["materials"]``) and :func:`reference.decompose`
carries.
"""

from __future__ import annotations

from dataclasses import dataclass

from localmodel import Scene, load_scene

from .fitting import closed_form_alpha, fit_gl_material
from .physical import physical_mapping
from .plugins.glphong import clamp_energy
from .tiers import _surfaces_and_hits

__all__ = ["MaterialsTable", "materials_table"]


@dataclass(frozen=True, eq=False)
class MaterialsTable:
    """The fitted materials, one row per lit object (:func:`materials_table`).

    Each row (a dict): ``object`` (its index in the scene), ``shape``, ``shininess`` (GL's
    n), ``lobe`` ("blinn" or "phong"; None without a specular term, and then no fits),
    ``diffuse`` and ``specular`` (the physical tier's energy-clamped ρd and ρs, linear
    RGB), ``alpha_closed_form`` (√(2/(n + 2))), and ``fits``: per distribution ("ggx",
    "beckmann") the fitted ``alpha``, ``residual_lobe`` and ``residual_lobe_closed_form``
    (the relative L2 error of the fitted BSDF, and of the closed form's, against GL's lobe
    ρs·L alone), ``residual`` and ``residual_closed_form`` (the same against the whole GL
    BSDF), the fitted ``diffuse`` and ``specular`` (linear RGB) and ``converged``
    (:class:`reference.fitting.Fit`). Indexing and iteration give the rows.
    """

    rows: tuple = ()

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, k):
        return self.rows[k]

    def to_dict(self) -> list[dict]:
        """Plain JSON-able data, ``results.json["materials"]``: the rows, copied."""
        return [row | {"fits": {k: dict(f) for k, f in row["fits"].items()}} for row in self.rows]


def materials_table(scene, mapping: dict | None = None) -> MaterialsTable:
    """The fitted materials of ``scene`` (a Scene or anything :func:`localmodel.load_scene`
    takes): per lit object, GL's shininess, the closed-form α and the GGX and Beckmann
    microfacet fits with their residuals (:class:`MaterialsTable`). ``mapping``: the
    scene's :func:`reference.physical.physical_mapping`, if at hand. About a second per
    material, cached per material in the process."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if mapping is None:
        mapping = physical_mapping(scene, _surfaces_and_hits(scene, 1)[0])
    rows = []
    lobe = scene.options.specular
    for m in mapping["materials"]:
        obj = scene.objects[m["object"]]
        d, s, _ = clamp_energy(obj.material.diffuse[:3], obj.material.specular[:3])
        row = {"object": m["object"], "shape": obj.shape, "shininess": float(obj.material.shininess),
               "lobe": lobe if any(s) else None, "diffuse": [float(x) for x in d], "specular": [float(x) for x in s],
               "alpha_closed_form": closed_form_alpha(obj.material.shininess), "fits": {}}
        if any(s):
            for dist in ("ggx", "beckmann"):
                f = fit_gl_material(d, s, float(obj.material.shininess), lobe, "microfacet", dist)
                row["fits"][dist] = {"alpha": f.value, "residual_lobe": f.residual_lobe,
                                     "residual_lobe_closed_form": f.residual_lobe_closed_form,
                                     "residual": f.residual, "residual_closed_form": f.residual_closed_form,
                                     "diffuse": f.linear["diffuse"], "specular": f.linear["specular"],
                                     "converged": f.converged}
        rows.append(row)
    return MaterialsTable(tuple(rows))
