"""Notebooks: ``compare.show(images...)`` embeds the report's flip viewer in a cell, and a
:class:`~compare.comparison.SceneComparison` shows itself as the report words it.

    import compare
    compare.show(exact, gouraud, phong, labels=["exact", "Gouraud", "Phong"])
    compare.show(comparison)          # a SceneComparison: its images, as on its report page
    comparison                        # a cell's last value: summary, picture and tables

The cell is self-contained and offline: the viewer's script and style and the images'
data are inline (deflated half floats, read when an image is first shown); nothing is
fetched. Flip with a click or, once the viewer has the focus (click the image), keys 1–9;
exposure, zoom, pan, the pixel readout, the A/B split (``s``), the difference view (``d``)
and the region statistics (``r`` or Shift+drag) work as on the report page; B, the
split's and difference's second image and ΔE00's reference, is ``reference`` (default
the first image; Shift+1–9 picks another). A ``Reference`` shows itself (its
``_repr_png_``).

A comparison is data (:mod:`compare.comparison` imports no presentation), so its
notebook presentation lives here: :func:`comparison_png` (the exact reference and each
mode side by side) and :func:`comparison_html` (summary, picture and tables, as
:mod:`compare.report.build` words them). :func:`register` installs both as IPython's
display formatters for ``SceneComparison``; ``import compare`` does it when it runs inside
IPython or Jupyter, and ``%load_ext compare.notebook`` does it by hand.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from localmodel._files import unique_names
from localmodel.imageio import png_bytes

from .comparison import SceneComparison
from .report.build import notebook_view, strip_images, viewer_images
from .report.html import notebook_fragment, viewer_fragment

__all__ = ["Viewer", "show", "comparison_png", "comparison_html", "register", "load_ipython_extension"]


class Viewer:
    """A flip viewer for a notebook cell; Jupyter shows it through :meth:`_repr_html_`.

    ``images``: ``[{"key", "label", "linear"}]`` as :func:`compare.report.html.write_report`
    takes them; ``html`` (the cell's HTML) is made on first use."""

    def __init__(self, images: list[dict], pixel_type: str = "float16"):
        self.images = images
        self.pixel_type = pixel_type
        self._html: str | None = None

    def _repr_html_(self) -> str:
        if self._html is None:
            self._html = viewer_fragment(self.images, pixel_type=self.pixel_type)
        return self._html

    @property
    def html(self) -> str:
        return self._repr_html_()

    def __repr__(self) -> str:
        return f"<shadecmp viewer: {', '.join(im['label'] for im in self.images)}>"


def _entries(item, label) -> list[dict]:
    if isinstance(item, SceneComparison):
        if not item.images:
            raise ValueError(f"{item.name}: this comparison has no images (read back without images.exr?)")
        return viewer_images(item)
    if hasattr(item, "image") and hasattr(item, "tier"):             # a reference.Reference
        return [{"label": label or item.tier, "linear": np.asarray(item.image)}]
    a = np.asarray(item)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"show: expected linear RGB images of shape (H, W, 3) or (H, W), got shape {a.shape}")
    return [{"label": label, "linear": a}]


def show(*images, labels: Sequence[str] | None = None, reference: int = 0, pixel_type: str = "float16") -> Viewer:
    """The report's flip viewer of ``images`` in a notebook cell.

    Parameters
    ----------
    images : ndarray (H, W, 3) or (H, W), Reference, or SceneComparison
        Linear RGB (sRGB primaries, D65), row 0 at the top, all of one size; grey images
        are shown as grey; a comparison contributes all its images.
    labels : sequence of str, optional
        One per array (default: "image 1", "image 2", ...; a Reference's tier).
    reference : int
        Which image (0-based, over all images shown) is B at first: the split's right
        side, the difference's subtrahend and the reference of the region's ΔE00.
    pixel_type : "float16" or "float32"
        What the readout reads: float16 (3 significant digits, the default) or float32.

    Returns
    -------
    Viewer
        Shown by Jupyter (``_repr_html_``); its ``html`` is the cell's HTML.
    """
    if not images:
        raise ValueError("show: give at least one image")
    labels = list(labels) if labels is not None else []
    entries = []
    for i, item in enumerate(images):
        label = labels[i] if i < len(labels) else None
        for e in _entries(item, label):
            e.setdefault("label", None)
            if e["label"] is None:
                e["label"] = f"image {len(entries) + 1}"
            entries.append(e)
    for e, key in zip(entries, unique_names([e.get("key") or e["label"] for e in entries], "image")):
        e["key"] = key
    if not 0 <= reference < len(entries):
        raise ValueError(f"show: reference must index one of the {len(entries)} images, got {reference}")
    for i, e in enumerate(entries):
        e["reference"] = i == reference
    return Viewer(entries, pixel_type)


# ---- A comparison in a cell -------------------------------------------------------------------

def comparison_png(c: SceneComparison) -> bytes | None:
    """The exact reference and each mode at the scene's own level side by side, sRGB,
    exposure 0 (4 white pixels apart), as a PNG file; None for a comparison without images."""
    images, _ = strip_images(c)
    if not images:
        return None
    gap = np.ones((images[0].shape[0], 4, 3))
    return png_bytes(np.concatenate([x for im in images for x in (im, gap)][:-1], axis=1))


def comparison_html(c: SceneComparison) -> str:
    """A comparison's cell: its summary, picture (:func:`comparison_png`) and tables, as
    :func:`compare.report.build.notebook_view` words them; offline, no script."""
    return notebook_fragment(notebook_view(c, comparison_png(c)))


def register(shell) -> None:
    """Show every :class:`SceneComparison` in ``shell`` (an IPython ``InteractiveShell``)
    through :func:`comparison_html` (``text/html``) and :func:`comparison_png`
    (``image/png``), by IPython's display formatters."""
    formatters = shell.display_formatter.formatters
    formatters["text/html"].for_type(SceneComparison, comparison_html)
    formatters["image/png"].for_type(SceneComparison, comparison_png)


def load_ipython_extension(shell) -> None:
    """``%load_ext compare.notebook``: :func:`register` in this shell."""
    register(shell)
