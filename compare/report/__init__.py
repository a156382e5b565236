"""Reports: a comparison presented as one folder that opens offline from disk.

    comparison = compare.analysis.compare_scene(scene)        # compute one object
    compare.report.write_scene(comparison, "reports/seed-example-2")   # present it

:func:`write_scene` draws the figures and error maps :mod:`compare.report.build` asks for
(:mod:`compare.report.plots`, in worker processes: :mod:`compare.report.drawing`), writes the page (:mod:`compare.report.html`),
``images.exr`` (every image, variance and error map as one multi-layer float32 OpenEXR,
layers named by :func:`compare.report.exr.exr_layers`) and ``results.json``
(:meth:`SceneComparison.save`) into a folder built beside its destination
and swapped in at the end (:func:`localmodel._files.build_folder`): an interrupted run
leaves the previous report or none, never half of one, and a folder shadecmp did not make
is never replaced. :func:`write_study` does the same for a study's page;
:func:`write_index` links several reports.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from localmodel._files import build_folder, ensure_folder

from ..comparison import SceneComparison, StudyComparison
from . import build, exr, html, study_page
from .drawing import draw

__all__ = ["write_scene", "write_study", "write_index", "draw", "build", "html", "plots"]


def __getattr__(name: str):
    """``compare.report.plots`` (matplotlib) is imported on first use: ``shadecmp report``
    starts its drawing server before it loads matplotlib (:mod:`compare.report.drawing`)."""
    if name == "plots":
        import importlib

        return importlib.import_module(f"{__name__}.plots")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def write_scene(comparison: SceneComparison, folder: str | os.PathLike) -> str:
    """Write ``comparison``'s report into ``folder`` (replaced whole, or left as it was);
    return the page's path. A comparison read back from ``results.json`` has no arrays:
    its page has no images and no error maps."""
    folder = os.fspath(folder)
    page, figures, maps = build.scene_page(comparison)
    with build_folder(folder, "report") as tmp:
        draw(tmp, figures, maps, comparison.maps)
        html.write_report(tmp, page)
        layers, metadata = exr.exr_layers(comparison)
        if layers:
            from localmodel.imageio import write_exr_layers

            write_exr_layers(os.path.join(tmp, "images.exr"), layers, metadata)
        comparison.save(tmp)
    return os.path.join(folder, "index.html")


def write_study(study: StudyComparison, folder: str | os.PathLike) -> str:
    """Write a study's page into ``folder`` (an existing folder of shadecmp's, the study's
    output folder, which also holds its results and task store); return its path."""
    folder = os.fspath(folder)
    page, figures = study_page.study_page(study)
    draw(folder, figures)
    return html.write_report(folder, page)


def write_index(root: str | os.PathLike, comparisons: Sequence[SceneComparison], folders: Sequence[str],
                title: str = "shadecmp reports") -> str:
    """``root/index.html`` linking the reports in ``root/<folder>/``."""
    root = os.fspath(root)
    ensure_folder(root)
    return html.write_index(root, [build.index_entry(c, f) for c, f in zip(comparisons, folders)], title=title)
