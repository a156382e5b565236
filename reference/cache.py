"""A disk cache of references, keyed by everything that affects the image.

An entry is one ``.npz`` file named by the key: the arrays, and a JSON header holding
the reference's metadata and the SHA-256 of every array. It is written beside its final
name and renamed into place, so a reader sees a whole entry or none; an entry that does
not load, whose checksums do not match, or whose key differs is deleted and reported as
a miss, never returned.

The key holds the scene, the settings, the versions of the libraries and a hash of the
code that makes a reference (:func:`code_hash`), so an entry made by older code is
never found by newer code.

Location: ``$SHADECMP_CACHE``, else ``$XDG_CACHE_HOME/shadecmp/references``, else
``~/.cache/shadecmp/references``. The folder is shadecmp's own: made with its marker
(:mod:`localmodel._files`), or an existing empty one. A folder that cannot be made or
written, or one that holds other files and no marker, is not used: one warning says so,
and references are rendered without the cache.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import re
import warnings
import zipfile

import numpy as np

from localmodel._files import atomic_write, claim_folder, clean_stale, content_key, is_ours, mark
from localmodel.errors import FileError, NotOurs

__all__ = ["cache_dir", "cache_key", "code_hash", "load", "store", "load_reference", "store_reference", "FORMAT",
           "CODE_PACKAGES"]

FORMAT = 2
"""Bumped whenever the entry layout or the meaning of a stored field changes."""


def cache_dir() -> str:
    if os.environ.get("SHADECMP_CACHE"):
        return os.environ["SHADECMP_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "shadecmp", "references")


CODE_PACKAGES = ("reference", "localmodel")
"""The packages whose sources :func:`code_hash` covers: ``reference`` (both tiers, the
Mitsuba plugins, the surfaces, this cache) and the whole of ``localmodel``, which
``import reference`` loads in full (the scene's defaults and validation, the lighting
function the exact tier evaluates, the transforms, the sample rays, the meshes)."""


def _package_folders() -> tuple[str, ...]:
    import importlib

    return tuple(os.path.dirname(os.path.abspath(importlib.import_module(p).__file__)) for p in CODE_PACKAGES)


def code_hash(folders: tuple[str, ...] | None = None) -> str:
    """SHA-256 of the Python sources that make a reference.

    Every ``*.py`` file under each folder of ``folders`` (default: the installed
    :data:`CODE_PACKAGES`), named by its path relative to the folder's parent
    (``reference/exact.py``), in sorted order. Whole packages rather than a chosen list of
    modules: a file that does not matter costs a cache miss after it is edited, a
    forgotten one would return references made by older code. The content, not the
    location, counts: the same sources anywhere give the same hash. The installed
    packages' hash is computed once per process.
    """
    return _installed_code_hash() if folders is None else _hash_sources(tuple(folders))


@functools.lru_cache(maxsize=1)
def _installed_code_hash() -> str:
    return _hash_sources(_package_folders())


def _hash_sources(folders: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for folder in folders:
        parent = os.path.dirname(os.path.abspath(folder))
        files = []
        for root, dirs, names in os.walk(folder):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            files += [os.path.join(root, n) for n in names if n.endswith(".py")]
        for path in sorted(files, key=lambda p: os.path.relpath(p, parent)):
            h.update(os.path.relpath(path, parent).replace(os.sep, "/").encode() + b"\0")
            with open(path, "rb") as f:
                data = f.read()
            h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def versions() -> dict:
    """Versions of everything whose change could change a reference image, the code
    included (``"code"``: :func:`code_hash`)."""
    import drjit
    import mitsuba

    import localmodel
    from localmodel._platform import VARIANT

    return {"shadecmp": localmodel.__version__, "mitsuba": mitsuba.__version__, "drjit": drjit.__version__,
            "numpy": np.__version__, "variant": VARIANT, "format": FORMAT, "code": code_hash()}


def cache_key(settings: dict) -> str:
    """SHA-256 of ``settings`` (plain data: the scene's ``to_dict``, tier, spp, ...) and
    :func:`versions` (library versions and the hash of the code)."""
    return content_key({"settings": settings, "versions": versions()})


_ENTRY = re.compile(r"^[0-9a-f]{64}\.npz$")
_UNUSABLE: dict[str, str] = {}      # folder → why it is not used (warned once)


def _usable(folder: str) -> bool:
    """Whether the cache may use ``folder``: it is (or is made) shadecmp's. Warns once per
    folder when it is not."""
    if folder in _UNUSABLE:
        return False
    try:
        if os.path.isdir(folder) and not is_ours(folder) and all(_ENTRY.match(n) for n in os.listdir(folder)):
            mark(folder, "reference cache")         # a cache of an earlier shadecmp: its entries only
        claim_folder(folder, "reference cache")
        clean_stale(folder)
        return True
    except NotOurs:
        why = f"{folder} holds files shadecmp did not write (set SHADECMP_CACHE to another folder)"
    except OSError as e:
        why = str(e)
    _UNUSABLE[folder] = why
    warnings.warn(f"shadecmp: not using the reference cache: {why}; rendering without it", stacklevel=3)
    return False


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() + f":{a.dtype.str}:{a.shape}"


def _path(key: str, folder: str | None) -> str:
    return os.path.join(folder or cache_dir(), f"{key}.npz")


def load(key: str, folder: str | None = None) -> tuple[dict, dict] | None:
    """``(arrays, meta)`` of a whole, verified entry, or None (a corrupt entry is deleted)."""
    path = _path(key, folder)
    if not os.path.exists(path) or not _usable(os.path.dirname(path)):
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


def store(key: str, arrays: dict, meta: dict, folder: str | None = None) -> str | None:
    """Write an entry whole or not at all; return its path, or None when the cache cannot
    be written (one warning says why; the caller goes on without it)."""
    folder = folder or cache_dir()
    if not _usable(folder):
        return None
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items() if v is not None}
    header = {**meta, "key": key, "arrays": {k: _digest(v) for k, v in arrays.items()}}
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array(json.dumps(header, default=float)), **arrays)
    try:
        return atomic_write(_path(key, folder), buf.getvalue(), durable=True)
    except FileError as e:
        _UNUSABLE[folder] = str(e)
        warnings.warn(f"shadecmp: not using the reference cache: {e}; rendering without it", stacklevel=2)
        return None


_ARRAYS = ("image", "variance", "coverage", "defined", "objects")
_META = ("tier", "integrator", "spp", "samples", "seed", "seconds", "mapping", "stderr", "key")


def store_reference(key: str, ref, folder: str | None = None) -> str | None:
    """Store a :class:`reference.Reference` under ``key`` (:func:`store`)."""
    return store(key, {k: getattr(ref, k) for k in _ARRAYS}, ref.meta(), folder)


def load_reference(key: str, folder: str | None = None):
    """The :class:`reference.Reference` stored under ``key`` (``cached`` set), or None."""
    from .tiers import Reference

    hit = load(key, folder)
    if hit is None:
        return None
    arrays, meta = hit
    return Reference(**{k: arrays.get(k) for k in _ARRAYS}, notes=tuple(meta.get("notes", ())), cached=True,
                     **{k: meta[k] for k in _META})
