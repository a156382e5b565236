"""Silhouettes: where the rendered and the reference coverage disagree, and the pixels a
comparison uses by default (fully covered in both, one object, defined in the reference).

Coverage is the (H, W) share of each pixel the geometry covers, in [0, 1] (a count of
covered samples over all samples); the reference is linear sRGB, NaN where undefined.
"""

from __future__ import annotations

import numpy as np

from .inputs import as_rgb, finite_pixels

__all__ = ["silhouette", "compared_mask"]


def _as_coverage(name: str, a, shape=None) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) coverage array, found shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"coverage and reference_coverage differ in shape: coverage {shape}, "
                         f"reference_coverage {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite fractions in [0, 1], found "
                         f"{int(np.sum(~np.isfinite(a)))} non-finite value(s)")
    return a


def silhouette(coverage, reference_coverage, objects=None, reference_objects=None) -> dict:
    """
    Count the pixels where the two silhouettes disagree.

    Parameters
    ----------
    coverage
        (H, W) share of each pixel the rendered image's geometry covers, in [0, 1].
    reference_coverage
        (H, W) the same for the reference.
    objects, reference_objects
        Optional (H, W) int object index of each pixel (-1 none, -2 several): pixels
        both cover fully but with different objects (one object's silhouette in front
        of another) are counted in ``object_mismatch_pixels``.

    Returns
    -------
    :class:`dict`
        - ``mismatch_pixels``: pixels covered (> 0) in exactly one of the two.
        - ``mismatch_share``: ``mismatch_pixels`` over the pixels covered in either
          (0.0 when neither covers any pixel).
        - ``partial_pixels``: pixels with 0 < coverage < 1 in either.
        - ``covered_pixels``, ``reference_covered_pixels``, ``union_pixels``: the
          counts behind the share.
        - ``object_mismatch_pixels``: with object maps, fully covered pixels whose
          objects differ (0 without them).

    Examples
    --------
    >>> silhouette(np.array([[1.0, 0.5, 0.0]]), np.array([[1.0, 0.0, 0.0]]))["mismatch_pixels"]
    1
    """
    c = _as_coverage("coverage", coverage)
    c_r = _as_coverage("reference_coverage", reference_coverage, c.shape)
    covered, covered_r = c > 0.0, c_r > 0.0
    union = int(np.sum(covered | covered_r))
    mismatch = int(np.sum(covered ^ covered_r))
    partial = ((c > 0.0) & (c < 1.0)) | ((c_r > 0.0) & (c_r < 1.0))
    objects_differ = 0
    if objects is not None and reference_objects is not None:
        objects_differ = int(np.sum((c >= 1.0) & (c_r >= 1.0) & (np.asarray(objects) != np.asarray(reference_objects))))
    return {
        "object_mismatch_pixels": objects_differ,
        "mismatch_pixels": mismatch,
        "mismatch_share": mismatch / union if union else 0.0,
        "partial_pixels": int(partial.sum()),
        "covered_pixels": int(covered.sum()),
        "reference_covered_pixels": int(covered_r.sum()),
        "union_pixels": union,
    }


def compared_mask(coverage, reference_coverage, reference, objects=None, reference_objects=None) -> np.ndarray:
    """
    The pixels the comparison uses by default: fully covered in both and defined.

    Parameters
    ----------
    coverage, reference_coverage
        (H, W) coverage fractions in [0, 1]; a pixel counts as fully covered when its
        coverage is >= 1 (exactly 1 for a count of covered samples over all samples).
    reference
        (H, W, 3) reference, *linear* sRGB; NaN marks an undefined pixel.
    objects, reference_objects
        Optional (H, W) int object index of each pixel (-1 none, -2 several); when
        given, a pixel is compared only where both show the same single object.

    Returns
    -------
    :class:`numpy.ndarray`
        (H, W) bool: coverage == 1 in both and the reference finite in every channel.
        Silhouette pixels (covered in one, or partly) are left out, to be counted by
        :func:`silhouette`.

    Examples
    --------
    >>> compared_mask(np.array([[1.0, 0.5]]), np.array([[1.0, 1.0]]),
    ...               np.zeros((1, 2, 3))).tolist()
    [[True, False]]
    """
    c = _as_coverage("coverage", coverage)
    c_r = _as_coverage("reference_coverage", reference_coverage, c.shape)
    r = as_rgb("reference", reference)
    if r.shape[:2] != c.shape:
        raise ValueError(f"reference: expected shape {c.shape + (3,)} (the coverage's H, W), "
                         f"found {r.shape}")
    mask = (c >= 1.0) & (c_r >= 1.0) & finite_pixels(r)
    if objects is not None and reference_objects is not None:
        o, o_r = np.asarray(objects), np.asarray(reference_objects)
        mask &= (o == o_r) & (o >= 0)
    return mask
