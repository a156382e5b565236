"""A disk cache of arrays, keyed by everything that affects them: the references' store.

It stores bytes and keys only: an entry is a set of named arrays and a dict of plain data
(``meta``) under a key. :meth:`reference.Reference.to_entry` and
:meth:`~reference.Reference.from_entry` turn a reference into one and back.

An entry is one file, ``<key>.entry``, written beside its name and renamed into place, so
a reader sees a whole entry or none:

========  ==========================================================================
bytes     what
========  ==========================================================================
0–15      :data:`MAGIC`
16–23     ``n``, the length of the header (unsigned, little-endian)
24–55     the SHA-256 of the header
56–       the header: ``n`` bytes of UTF-8 JSON, ``{"format", "key", "meta", "arrays":
          {name: {"dtype", "shape", "offset", "nbytes", "sha256"}}}``
then      each array's bytes in C order, at ``offset`` bytes after the first multiple of
          64 that follows the header (offsets are multiples of 64); the file ends with
          the last array
========  ==========================================================================

Loading an entry (:func:`load`) reads and checks its header only; each array is read
from the file when first asked for and checked against its SHA-256 then, so an array
nobody asks for costs nothing. An entry whose header does not load or match its
checksum, whose key differs, or whose file is shorter than its arrays is deleted and
reported as a miss; an array whose bytes do not match is never returned: the entry is
deleted and :class:`CorruptEntry` raised (one warning says so).

The key holds the scene, the settings, the versions of the libraries and a hash of the
code that makes a reference (:func:`code_hash`), so an entry made by older code is
never found by newer code.

Location: ``$SHADECMP_CACHE``, else ``$XDG_CACHE_HOME/shadecmp/references``, else
``~/.cache/shadecmp/references``. The folder is shadecmp's own: made with its marker
(:mod:`localmodel._files`), or an existing empty one. A folder that cannot be made or
written, or one that holds other files and no marker, is not used: one warning says so,
and references are rendered without the cache.

Size: :func:`entries`, :func:`total_size`, :func:`clear` and :func:`prune` (oldest
first: an entry's age is the time since it was last stored or loaded) list and remove
entries, and ``$SHADECMP_CACHE_MAX`` (``2G``, ``500M``, bytes) caps the folder each time
an entry is stored (:func:`max_size`). None of them touches a file the cache did not
write: only files named like an entry that begin like one are entries.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import struct
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from localmodel._files import atomic_write, claim_folder, clean_stale, content_key, is_ours, mark
from localmodel.errors import FileError, NotOurs

__all__ = ["cache_dir", "cache_key", "code_hash", "versions", "load", "store", "entry_path", "Entry", "CorruptEntry",
           "EntryInfo", "entries", "total_size", "clear", "prune", "max_size", "parse_size", "FORMAT", "MAGIC",
           "CODE_PACKAGES"]

FORMAT = 3
"""Bumped whenever the entry layout or the meaning of a stored field changes (3: the
``.entry`` layout, arrays read when first asked for; 2: one ``.npz``)."""

MAGIC = b"\x93shadecmp-cache\n"
"""The first 16 bytes of every entry."""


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


# ---- Entries -------------------------------------------------------------------------------

_EXT = ".entry"
_ENTRY = re.compile(r"^[0-9a-f]{64}\.(?:entry|npz)$")   # .npz: an entry of FORMAT 2 (listed and removed only)
_EARLIER = b"PK\x03\x04"                                 # how a FORMAT 2 entry (a zip) begins
_PREAMBLE = len(MAGIC) + 8 + 32
_ALIGN = 64
_UNUSABLE: dict[str, str] = {}      # folder → why it is not used (warned once)


class CorruptEntry(ValueError):
    """An entry, or one of its arrays, that does not load or does not match its checksum.
    The entry has been deleted when this is raised."""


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


def entry_path(key: str, folder: str | None = None) -> str:
    """The file of the entry ``key`` in ``folder`` (default :func:`cache_dir`), whether or not it exists."""
    return os.path.join(folder or cache_dir(), f"{key}{_EXT}")


def _raw(a: np.ndarray) -> np.ndarray:
    """The bytes of the C-contiguous array ``a``, as a flat uint8 view (no copy)."""
    return a.reshape(-1).view(np.uint8)


def _sha256(a: np.ndarray) -> str:
    return hashlib.sha256(_raw(a)).hexdigest()


def _discard(path: str, why) -> None:
    warnings.warn(f"shadecmp: discarding corrupt reference cache entry {path}: {why}", stacklevel=3)
    try:
        os.unlink(path)
    except OSError:
        pass


def _json_default(o):
    return o.item() if isinstance(o, np.generic) else float(o)


def _read_header(f, size: int) -> dict:
    """The checked header of the open entry ``f`` (``size`` bytes long); raises ValueError."""
    pre = f.read(_PREAMBLE)
    if len(pre) < _PREAMBLE or pre[:len(MAGIC)] != MAGIC:
        raise ValueError("not an entry of this cache (no magic)")
    (n,) = struct.unpack("<Q", pre[len(MAGIC):len(MAGIC) + 8])
    if n > size - _PREAMBLE:
        raise ValueError("the file is shorter than its header")
    text = f.read(n)
    if hashlib.sha256(text).digest() != pre[len(MAGIC) + 8:]:
        raise ValueError("checksum mismatch in the header")
    header = json.loads(text.decode("utf-8"))
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"format {header.get('format') if isinstance(header, dict) else None!r}, "
                         f"expected {FORMAT}")
    start = -(-(_PREAMBLE + n) // _ALIGN) * _ALIGN
    end = start
    for name, spec in header["arrays"].items():
        shape, dtype = spec["shape"], np.dtype(spec["dtype"])
        if not (isinstance(shape, list) and all(type(n) is int and n >= 0 for n in shape)
                and type(spec["offset"]) is int and spec["offset"] >= 0 and isinstance(spec["sha256"], str)
                and not dtype.hasobject and spec["nbytes"] == int(np.prod(shape, dtype=np.int64)) * dtype.itemsize):
            raise ValueError(f"array {name!r}: bad layout {spec}")
        spec["start"] = start + spec["offset"]
        end = max(end, spec["start"] + spec["nbytes"])
    if size < end:
        raise ValueError(f"truncated: {size} bytes, its arrays end at {end}")
    return header


class Entry(Mapping):
    """One stored entry, its header checked (:func:`load`).

    ``key``, ``meta`` (the plain data stored with it) and ``path``; as a mapping, its
    arrays by name, each read from the file when asked for (not kept: ask once) and
    checked against its SHA-256. An array that cannot be read or does not match is never
    returned: the entry is deleted, one warning says so, and :class:`CorruptEntry` is
    raised.
    """

    def __init__(self, path: str, header: dict):
        self.path, self.key, self.meta = path, header["key"], header["meta"]
        self._arrays = header["arrays"]

    def __getitem__(self, name: str) -> np.ndarray:
        spec = self._arrays[name]
        try:
            a = np.empty(tuple(spec["shape"]), np.dtype(spec["dtype"]))
            with open(self.path, "rb") as f:
                f.seek(spec["start"])
                got = f.readinto(_raw(a))
            if got != a.nbytes:
                raise ValueError(f"truncated in {name!r}")
            if _sha256(a) != spec["sha256"]:
                raise ValueError(f"checksum mismatch in {name!r}")
        except FileNotFoundError:                 # pruned or cleared by another process since
            warnings.warn(f"shadecmp: reference cache entry {self.path} was removed before {name!r} was read",
                          stacklevel=2)
            raise CorruptEntry(f"{self.path}: removed before {name!r} was read") from None
        except (OSError, ValueError) as e:
            _discard(self.path, e)
            raise CorruptEntry(f"{self.path}: {e}") from None
        return a

    def __iter__(self) -> Iterator[str]:
        return iter(self._arrays)

    def __len__(self) -> int:
        return len(self._arrays)

    @property
    def nbytes(self) -> int:
        """The bytes of all its arrays."""
        return sum(spec["nbytes"] for spec in self._arrays.values())

    def read_all(self) -> dict[str, np.ndarray]:
        """Every array, read and checked now (raises :class:`CorruptEntry`)."""
        return {name: self[name] for name in self}


def load(key: str, folder: str | None = None) -> Entry | None:
    """The entry stored under ``key``, its header checked (its arrays are read when asked
    for), or None. An entry that does not load is deleted (one warning). A hit counts as
    a use for :func:`prune` (the file's time is set to now)."""
    path = entry_path(key, folder)
    if not os.path.exists(path) or not _usable(os.path.dirname(path)):
        return None
    try:
        with open(path, "rb") as f:
            header = _read_header(f, os.fstat(f.fileno()).st_size)
        if header.get("key") != key:
            raise ValueError("the entry belongs to another key")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:     # JSON and Unicode errors included
        _discard(path, e)
        return None
    try:
        os.utime(path)
    except OSError:
        pass
    return Entry(path, header)


def store(key: str, arrays: Mapping[str, np.ndarray | None], meta: dict, folder: str | None = None, *,
          capped: bool = True) -> str | None:
    """Write an entry whole or not at all; return its path, or None when the cache cannot
    be written (one warning says why; the caller goes on without it).

    ``arrays``: name → array (None values are left out); ``meta``: plain data (JSON).
    ``capped``: then cap the folder at :func:`max_size` (``$SHADECMP_CACHE_MAX``), if set,
    removing the oldest entries other than this one (:func:`prune`).
    """
    folder = folder or cache_dir()
    if not _usable(folder):
        return None
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items() if v is not None}
    layout, offset = {}, 0
    for name, a in arrays.items():
        layout[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset, "nbytes": a.nbytes,
                        "sha256": _sha256(a)}
        offset += -(-a.nbytes // _ALIGN) * _ALIGN
    text = json.dumps({"format": FORMAT, "key": key, "meta": meta, "arrays": layout},
                      default=_json_default).encode("utf-8")
    start = -(-(_PREAMBLE + len(text)) // _ALIGN) * _ALIGN

    def write(tmp: str) -> None:
        with open(tmp, "xb") as f:
            f.write(MAGIC + struct.pack("<Q", len(text)) + hashlib.sha256(text).digest() + text)
            for name, a in arrays.items():
                f.write(b"\0" * (start + layout[name]["offset"] - f.tell()))
                f.write(_raw(a))

    try:
        path = atomic_write(entry_path(key, folder), write, durable=True)
    except FileError as e:
        _UNUSABLE[folder] = str(e)
        warnings.warn(f"shadecmp: not using the reference cache: {e}; rendering without it", stacklevel=2)
        return None
    cap = max_size() if capped else None
    if cap is not None:
        prune(cap, folder, keep=(path,))
    return path


# ---- The folder's size ---------------------------------------------------------------------

@dataclass(frozen=True)
class EntryInfo:
    """One entry as :func:`entries` lists it: ``path``, ``key``, ``size`` (bytes), ``used``
    (when it was last stored or loaded, seconds since the epoch) and ``meta`` (None for an
    entry of an earlier format or one whose header does not load)."""

    path: str
    key: str
    size: int
    used: float
    meta: dict | None


def _is_cache(folder: str) -> bool:
    """Whether ``folder`` is a reference cache: shadecmp's marker, or (an earlier
    shadecmp's) nothing but entries."""
    return is_ours(folder) or all(_ENTRY.match(n) for n in os.listdir(folder))


def entries(folder: str | None = None, *, meta: bool = True) -> list[EntryInfo]:
    """The entries in ``folder`` (default :func:`cache_dir`), least recently used first.

    Only files the cache wrote: named like an entry and beginning like one. ``meta``:
    read each entry's header for :attr:`EntryInfo.meta` (False: None, faster). A missing
    folder has none; a folder that is not a reference cache raises
    :class:`~localmodel.errors.NotOurs`.
    """
    folder = folder or cache_dir()
    if not os.path.isdir(folder):
        return []
    if not _is_cache(folder):
        raise NotOurs(folder, "SHADECMP_CACHE")
    found = []
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        if not _ENTRY.match(name) or os.path.islink(path) or not os.path.isfile(path):
            continue
        try:
            with open(path, "rb") as f:
                st = os.fstat(f.fileno())
                begin = f.read(len(MAGIC))
                about = None
                if name.endswith(_EXT) and begin == MAGIC:
                    f.seek(0)
                    try:
                        about = _read_header(f, st.st_size)["meta"] if meta else None
                    except (ValueError, KeyError, TypeError, AttributeError):
                        pass
                elif not (name.endswith(".npz") and begin.startswith(_EARLIER)):
                    continue                                # named like one, but not the cache's
        except OSError:
            continue
        found.append(EntryInfo(path, name.split(".")[0], st.st_size, st.st_mtime, about))
    return sorted(found, key=lambda e: (e.used, e.path))


def total_size(folder: str | None = None) -> int:
    """The bytes of every entry in ``folder`` (:func:`entries`)."""
    return sum(e.size for e in entries(folder, meta=False))


def _remove(found: Iterable[EntryInfo]) -> list[EntryInfo]:
    removed = []
    for e in found:
        try:
            os.unlink(e.path)
            removed.append(e)
        except FileNotFoundError:
            pass                                            # another process removed it
        except OSError as err:
            raise FileError(e.path, "remove", err.strerror or str(err)) from None
    return removed


def clear(folder: str | None = None) -> list[EntryInfo]:
    """Remove every entry in ``folder`` (and temporary files of killed runs); return what
    was removed. The folder, its marker and any file the cache did not write stay."""
    folder = folder or cache_dir()
    found = entries(folder, meta=False)
    if os.path.isdir(folder):
        clean_stale(folder)
    return _remove(found)


def prune(max_bytes: int, folder: str | None = None, keep: Iterable[str] = ()) -> list[EntryInfo]:
    """Remove the least recently used entries of ``folder`` until its entries take at
    most ``max_bytes``; never those in ``keep`` (paths). Returns what was removed."""
    folder = folder or cache_dir()
    found = entries(folder, meta=False)
    keep = {os.path.abspath(p) for p in keep}
    total, doomed = sum(e.size for e in found), []
    for e in found:
        if total <= max_bytes:
            break
        if os.path.abspath(e.path) not in keep:
            doomed.append(e)
            total -= e.size
    return _remove(doomed)


_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def parse_size(text: str) -> int:
    """Bytes of a size such as ``2G``, ``1.5GB``, ``500M``, ``800k`` or ``123456``: units
    of 1024 (K, M, G, T; an optional ``B`` or ``iB``). Raises ValueError."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([KMGT]?)(?:I?B)?\s*", str(text), re.IGNORECASE)
    if not m:
        raise ValueError(f"a size such as 2G, 500M or 123456 bytes (got {text!r})")
    return int(float(m.group(1)) * _UNITS[m.group(2).upper()])


_BAD_MAX: set[str] = set()


def max_size() -> int | None:
    """The cap ``$SHADECMP_CACHE_MAX`` sets (bytes), or None when it is unset. A value
    that is not a size warns once and sets no cap."""
    text = os.environ.get("SHADECMP_CACHE_MAX", "").strip()
    if not text:
        return None
    try:
        return parse_size(text)
    except ValueError as e:
        if text not in _BAD_MAX:
            _BAD_MAX.add(text)
            warnings.warn(f"shadecmp: SHADECMP_CACHE_MAX: expected {e}; no cap", stacklevel=3)
        return None
