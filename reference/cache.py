"""A disk cache of references, keyed by everything that affects the image.

An entry is one ``.npz`` file named by the key: the arrays, and a JSON header holding
the reference's metadata and the SHA-256 of every array. It is written beside its final
name and renamed into place, so a reader sees a whole entry or none; an entry that does
not load, whose checksums do not match, or whose key differs is deleted and reported as
a miss, never returned.

Location: ``$SHADECMP_CACHE``, else ``$XDG_CACHE_HOME/shadecmp/references``, else
``~/.cache/shadecmp/references``.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
import zipfile

import numpy as np

__all__ = ["cache_dir", "cache_key", "load", "store", "FORMAT"]

FORMAT = 2
"""Bumped whenever the entry layout or the meaning of a stored field changes."""


def cache_dir() -> str:
    if os.environ.get("SHADECMP_CACHE"):
        return os.environ["SHADECMP_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "shadecmp", "references")


def versions() -> dict:
    """Versions of everything whose change could change a reference image."""
    import drjit
    import mitsuba

    import localmodel
    from localmodel._platform import VARIANT

    return {"shadecmp": localmodel.__version__, "mitsuba": mitsuba.__version__, "drjit": drjit.__version__,
            "numpy": np.__version__, "variant": VARIANT, "format": FORMAT}


def cache_key(settings: dict) -> str:
    """SHA-256 of ``settings`` (plain data: the scene's ``to_dict``, tier, spp, ...) and
    :func:`versions`."""
    blob = json.dumps({"settings": settings, "versions": versions()}, sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() + f":{a.dtype.str}:{a.shape}"


def _path(key: str, folder: str | None) -> str:
    return os.path.join(folder or cache_dir(), f"{key}.npz")


def load(key: str, folder: str | None = None) -> tuple[dict, dict] | None:
    """``(arrays, meta)`` of a whole, verified entry, or None (a corrupt entry is deleted)."""
    path = _path(key, folder)
    if not os.path.exists(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            arrays = {name: z[name] for name in meta["arrays"]}
        if meta.get("key") != key:
            raise ValueError("the entry belongs to another key")
        for name, digest in meta["arrays"].items():
            if _digest(arrays[name]) != digest:
                raise ValueError(f"checksum mismatch in {name!r}")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as e:
        warnings.warn(f"shadecmp: discarding corrupt reference cache entry {path}: {e}", stacklevel=2)
        try:
            os.unlink(path)
        except OSError:
            pass
        return None
    return arrays, meta


def store(key: str, arrays: dict, meta: dict, folder: str | None = None) -> str:
    """Write an entry atomically; returns its path."""
    folder = folder or cache_dir()
    os.makedirs(folder, exist_ok=True)
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items() if v is not None}
    header = {**meta, "key": key, "arrays": {k: _digest(v) for k, v in arrays.items()}}
    fd, tmp = tempfile.mkstemp(suffix=".npz.part", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, __meta__=np.array(json.dumps(header, default=float)), **arrays)
            f.flush()
            os.fsync(f.fileno())
        path = _path(key, folder)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
