"""Files shadecmp writes: the one home of whole-or-nothing writes, folder replacement,
names made from data, JSON and content keys.

The rules (docs/design.md, "Safety", says them to users):

- **Names from data are names, never paths.** A path component derived from file content
  (a scene's or a study's ``name``, a label, a parameter value) goes through
  :func:`safe_name`: one component of NFC letters, digits and ``._-``, no leading dot,
  at most :data:`MAX_NAME` characters, never ``..``, never absolute, no separator or NUL.
- **shadecmp replaces only what it made.** A folder is replaced only if it holds the
  marker file :data:`MARKER`, written when shadecmp made it (:func:`check_replaceable`).
  An empty folder holds nothing to lose and may be filled too.
- **Whole or nothing.** A file is written beside its name and renamed into place
  (:func:`atomic_write`); a folder is built beside its destination, in
  ``.NAME.partial-XXXX``, and swapped in at the end (:func:`build_folder`). Both take the
  user's umask.
- **No litter.** A partial folder holds a lock (``flock``) while its process lives; the
  next build beside it removes the partials whose lock is free, so a killed run's litter
  goes, and a live concurrent run is never disturbed. Temporary files carry their host
  and process, and are removed when that process is gone.
- **OS faults are one line.** Every OS error here is raised as
  :class:`~localmodel.errors.FileError`: the path, the operation and the OS's reason.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import socket
import time
import unicodedata
from collections.abc import Callable, Iterable, Iterator, Mapping

from ._version import VERSION
from .errors import FileError, NotOurs

__all__ = [
    "MARKER", "MAX_NAME", "FolderBuild", "atomic_write", "build_folder", "check_replaceable", "claim_folder", "clean_stale",
    "check_owned", "content_key", "ensure_folder", "is_ours", "mark", "plain", "safe_name", "to_json", "unique_names", "user_umask",
    "write_owned", "os_error",
]

MARKER = ".shadecmp"
"""Name of the marker file in every folder shadecmp made (JSON: who, what kind, when)."""

MAX_NAME = 80
"""Longest name :func:`safe_name` returns (longer ones are cut and get a hash suffix)."""

_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
_TMP = re.compile(r"^\..+\.tmp-(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-[0-9a-f]+")
_PARTIAL = re.compile(r"^\.(?P<name>.+)\.partial-[0-9a-f]+(?:\.old)?$")
_LOCK_SUFFIX = ".lock"


# ---- Errors --------------------------------------------------------------------------------

def os_error(e: OSError, operation: str, path: str | os.PathLike | None = None) -> FileError:
    """An :class:`OSError` as a :class:`FileError` naming the path, the operation and the
    OS's reason (``cannot write out/x.js: No space left on device``)."""
    if isinstance(e, FileError):
        return e
    where = os.fspath(path) if path is not None else (e.filename or "")
    reason = e.strerror or str(e) or type(e).__name__
    return FileError(where, operation, reason)


@contextlib.contextmanager
def _faults(operation: str, path) -> Iterator[None]:
    try:
        yield
    except FileError:
        raise
    except OSError as e:
        raise os_error(e, operation, getattr(e, "filename", None) or path) from None


# ---- Names ---------------------------------------------------------------------------------

_WINDOWS_RESERVED = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}


def safe_name(text, fallback: str = "unnamed", max_length: int = MAX_NAME) -> str:
    """One safe path component made from ``text`` (data, never a path).

    NFC-normalised; letters and digits (any script) and ``._-`` are kept, every other run of
    characters (separators, spaces, NUL, control and bidirectional marks, ``:``) becomes one
    ``-``; no leading dot or dash; a Windows device name gets a ``_`` prefix; a name longer
    than ``max_length`` is cut and ends in 8 hex digits of the SHA-256 of the whole text, so
    long names stay distinct. An empty result is ``fallback``.

    >>> [safe_name(s) for s in ("seed-example-2", "/srv/data/victim", "../../escaped", "a/b", "C:\\\\x")]
    ['seed-example-2', 'srv-data-victim', 'escaped', 'a-b', 'C-x']
    """
    text = unicodedata.normalize("NFC", str(text))
    kept = "".join(c if (c.isalnum() or c in "._-") else "\0" for c in text)
    name = re.sub("\0+", "-", kept)
    name = re.sub(r"\.{2,}", ".", name).lstrip(".-").rstrip(".- ")
    if name.split(".")[0].lower() in _WINDOWS_RESERVED:
        name = "_" + name
    if len(name) > max_length:
        digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        name = name[:max_length - 9].rstrip(".-") + "-" + digest
    return name or fallback


def unique_names(texts: Iterable, fallback: str = "unnamed") -> list[str]:
    """:func:`safe_name` of each text, made distinct: texts that differ but map to one name
    get a hash of the text as a suffix (stable whatever the order); equal texts get
    ``-2``, ``-3``, ... in order."""
    texts = [str(t) for t in texts]
    names = [safe_name(t, fallback) for t in texts]
    by_name: dict[str, set] = {}
    for t, n in zip(texts, names):
        by_name.setdefault(n, set()).add(t)
    out, seen = [], {}
    for t, n in zip(texts, names):
        if len(by_name[n]) > 1:
            n = safe_name(f"{n}-{hashlib.sha256(t.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}", fallback)
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}-{seen[n]}")
    return out


# ---- JSON and content keys -----------------------------------------------------------------

def plain(o):
    """Plain JSON data: numpy scalars and arrays as Python values, tuples and sets as lists,
    non-finite floats as None (standard JSON has no NaN or infinity)."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, Mapping):
        return {str(k): plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain(v) for v in o]
    if isinstance(o, (set, frozenset)):
        return sorted(plain(v) for v in o)
    if isinstance(o, np.ndarray):
        return plain(o.tolist())
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    return o


def to_json(o, indent: int | None = 1) -> str:
    """Standard JSON text of ``o`` (through :func:`plain`)."""
    return json.dumps(plain(o), indent=indent, allow_nan=False, ensure_ascii=False)


def _canonical_default(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    return str(o)


def content_key(o) -> str:
    """SHA-256 (hex) of the canonical JSON of ``o`` (sorted keys, no spaces; NaN and
    infinities kept distinct): the one recipe for every content-addressed name."""
    text = json.dumps(o, sort_keys=True, separators=(",", ":"), default=_canonical_default, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


# ---- Files -----------------------------------------------------------------------------

def user_umask() -> int:
    """The process's umask (read without changing it for long)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _tmp_name(path: str) -> str:
    folder, name = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(name)
    return os.path.join(folder, f".{stem[:60]}.tmp-{_HOST}-{os.getpid()}-{secrets.token_hex(4)}{ext}")


def atomic_write(path: str | os.PathLike, data: bytes | str | Callable[[str], None], *,
                 durable: bool = False) -> str:
    """Write ``path`` whole or not at all, with the user's umask; return ``path``.

    ``data``: bytes, text (UTF-8), or a function that writes the file at the temporary
    path it is given (for writers that want a file name: matplotlib, Pillow, OpenEXR). The
    temporary file lies beside ``path``, keeps its extension, and is renamed onto it.
    ``durable``: fsync before the rename (cache entries, study results).
    Raises :class:`FileError` (path, operation, the OS's reason).
    """
    path = os.fspath(path)
    tmp = _tmp_name(path)
    try:
        with _faults("write", path):
            if callable(data):
                data(tmp)
                if durable:
                    with open(tmp, "rb+") as f:
                        os.fsync(f.fileno())
            else:
                raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
                with open(tmp, "xb") as f:
                    f.write(raw)
                    if durable:
                        f.flush()
                        os.fsync(f.fileno())
            os.chmod(tmp, 0o666 & ~user_umask())
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock_free(lock_path: str) -> bool:
    """Whether nobody holds ``lock_path`` (a missing file is free)."""
    try:
        fd = os.open(lock_path, os.O_RDWR)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    finally:
        os.close(fd)
    return True


def clean_stale(folder: str | os.PathLike, name: str | None = None) -> list[str]:
    """Remove what killed runs left in ``folder``: partial folders (and their locks) whose
    lock is free, and temporary files of this host whose process is gone. ``name``: only
    the partials of that destination. Returns what was removed; never raises."""
    folder = os.fspath(folder)
    removed = []
    try:
        entries = os.listdir(folder)
    except OSError:
        return removed
    for entry in entries:
        path = os.path.join(folder, entry)
        m = _PARTIAL.match(entry[:-len(_LOCK_SUFFIX)] if entry.endswith(_LOCK_SUFFIX) else entry)
        if m and (name is None or m.group("name") == name[:100]):
            base = path[:-len(_LOCK_SUFFIX)] if entry.endswith(_LOCK_SUFFIX) else path
            base = base[:-len(".old")] if base.endswith(".old") else base
            if _lock_free(base + _LOCK_SUFFIX):
                for p in (base, base + ".old"):
                    if os.path.isdir(p) and not os.path.islink(p):
                        shutil.rmtree(p, ignore_errors=True)
                        removed.append(p)
                with contextlib.suppress(OSError):
                    os.unlink(base + _LOCK_SUFFIX)
            continue
        t = _TMP.match(entry)
        if t and t.group("host") == _HOST and not _pid_alive(int(t.group("pid"))):
            with contextlib.suppress(OSError):
                os.unlink(path)
                removed.append(path)
    return removed


# ---- Folders shadecmp made -------------------------------------------------------------------

def _marker_text(kind: str) -> str:
    return json.dumps({"made_by": "shadecmp", "version": VERSION, "kind": kind,
                       "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=1) + "\n"


def mark(folder: str | os.PathLike, kind: str) -> None:
    """Write shadecmp's marker into ``folder`` (one it made, or an earlier version made)."""
    atomic_write(os.path.join(os.fspath(folder), MARKER), _marker_text(kind))


def is_ours(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is a real folder (not a link) holding shadecmp's marker."""
    folder = os.fspath(folder)
    marker = os.path.join(folder, MARKER)
    return (os.path.isdir(folder) and not os.path.islink(folder)
            and os.path.isfile(marker) and not os.path.islink(marker))


def check_replaceable(path: str | os.PathLike) -> None:
    """Raise :class:`NotOurs` unless shadecmp may replace ``path``: it does not exist, or
    it is a folder shadecmp made (:func:`is_ours`), or an empty folder."""
    path = os.fspath(path)
    if not os.path.lexists(path):
        return
    if os.path.islink(path) or not os.path.isdir(path):
        raise NotOurs(path)
    if is_ours(path):
        return
    try:
        empty = not os.listdir(path)
    except OSError as e:
        raise os_error(e, "read", path) from None
    if not empty:
        raise NotOurs(path)


def ensure_folder(path: str | os.PathLike, kind: str = "folder") -> str:
    """Create ``path`` (and parents) if missing, marking what it creates as shadecmp's;
    an existing folder is used as it is. Returns ``path``."""
    path = os.fspath(path)
    with _faults("create folder", path):
        if os.path.lexists(path) and not os.path.isdir(path):
            raise FileError(path, "create folder", "it exists and is not a folder")
        if not os.path.isdir(path):
            parent = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(parent):
                ensure_folder(parent, kind)
            try:
                os.mkdir(path, 0o777)
            except FileExistsError:
                return path
            atomic_write(os.path.join(path, MARKER), _marker_text(kind))
    return path


def claim_folder(path: str | os.PathLike, kind: str) -> str:
    """Make ``path`` a folder shadecmp owns: created with its marker, or, if it exists,
    checked (:func:`check_replaceable`) and marked. For folders whose contents shadecmp
    rewrites in place (the reference cache, a study's task store)."""
    path = os.fspath(path)
    if os.path.isdir(path) and is_ours(path):
        return path
    check_replaceable(path)
    ensure_folder(path, kind)
    if not is_ours(path):
        atomic_write(os.path.join(path, MARKER), _marker_text(kind))
    return path


def check_owned(folder: str | os.PathLike, rels) -> None:
    """Raise :class:`NotOurs` unless shadecmp may write the files ``rels`` directly in
    ``folder`` (a folder it may not own, e.g. the ``-o`` root): the folder is shadecmp's,
    or none of them exists yet."""
    folder = os.fspath(folder)
    if is_ours(folder):
        return
    for rel in rels:
        if os.path.lexists(os.path.join(folder, rel)):
            raise NotOurs(os.path.join(folder, rel))


def write_owned(folder: str | os.PathLike, files: Mapping, kind: str = "folder") -> list[str]:
    """Write ``files`` (relative path → data, as :func:`atomic_write` takes) directly in
    ``folder``, checked first by :func:`check_owned`; the folder is then marked, so later
    runs may overwrite them. Returns the paths written."""
    folder = os.fspath(folder)
    check_owned(folder, files)
    written = []
    for rel, data in files.items():
        target = os.path.join(folder, rel)
        ensure_folder(os.path.dirname(target) or ".", kind)
        written.append(atomic_write(target, data))
    if not is_ours(folder):
        atomic_write(os.path.join(folder, MARKER), _marker_text(kind))
    return written


def _swap_in(tmp: str, dst: str) -> None:
    """Rename the finished folder ``tmp`` onto ``dst``, moving an existing ``dst`` aside
    first (only one of shadecmp's, checked again now) and removing it after."""
    old = tmp + ".old"
    for _ in range(100):
        try:
            os.rename(tmp, dst)
            break
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.EISDIR, errno.ENOTDIR):
                raise
        check_replaceable(dst)
        try:
            os.rename(dst, old)
        except FileNotFoundError:
            continue                       # a concurrent run moved it: try again
        shutil.rmtree(old, ignore_errors=True)
    else:
        raise FileError(dst, "replace", "another process keeps replacing it")
    shutil.rmtree(old, ignore_errors=True)


class FolderBuild:
    """A folder built beside its destination ``dst`` and swapped onto it whole, or not at all.

    :meth:`open` checks that ``dst`` may be replaced (:func:`check_replaceable`), removes
    stale partials beside it, and makes a new partial folder (``.NAME.partial-XXXX``,
    marked, and locked for as long as this process holds it); fill it, then
    :meth:`commit` (swap it onto ``dst``) or :meth:`abort` (remove it; ``dst`` stays as it
    was). As a context manager it opens on entry and commits on a normal exit, aborts on
    an exception; ``with build_folder(dst, kind) as tmp:`` gives the partial's path.
    """

    def __init__(self, dst: str | os.PathLike, kind: str):
        self.dst = os.path.abspath(os.fspath(dst))
        self.kind = kind
        self.path: str | None = None
        self._lock: int | None = None
        self._lock_paths: tuple = ()

    def open(self) -> str:
        parent, name = os.path.split(self.dst)
        check_replaceable(self.dst)
        ensure_folder(parent)
        clean_stale(parent, name)
        tmp = os.path.join(parent, f".{name[:100]}.partial-{secrets.token_hex(4)}")
        lock_path = tmp + _LOCK_SUFFIX
        # The lock is taken under a temporary name and renamed into place, so that no other
        # run ever sees this partial's lock free.
        unlocked = _tmp_name(lock_path)
        with _faults("create", lock_path):
            self._lock = os.open(unlocked, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666 & ~user_umask())
        self._lock_paths = (lock_path, unlocked)
        try:
            with _faults("create", lock_path):
                fcntl.flock(self._lock, fcntl.LOCK_EX)
                os.write(self._lock, f"{socket.gethostname()} {os.getpid()}\n".encode())
                os.rename(unlocked, lock_path)
            with _faults("create folder", tmp):
                os.mkdir(tmp, 0o777 & ~user_umask())
                self.path = tmp
                atomic_write(os.path.join(tmp, MARKER), _marker_text(self.kind))
        except BaseException:
            self.abort()
            raise
        return tmp

    def commit(self) -> str:
        """Swap the finished folder onto ``dst``; return ``dst``."""
        try:
            with _faults("replace", self.dst):
                _swap_in(self.path, self.dst)
        finally:
            self.abort()
        return self.dst

    def abort(self) -> None:
        """Remove the partial folder (if any) and release the lock."""
        if self.path is not None and os.path.isdir(self.path):
            shutil.rmtree(self.path, ignore_errors=True)
        self.path = None
        for p in self._lock_paths:
            with contextlib.suppress(OSError):
                os.unlink(p)
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def __enter__(self) -> str:
        return self.open()

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()


def build_folder(dst: str | os.PathLike, kind: str) -> FolderBuild:
    """A :class:`FolderBuild` of ``dst``: ``with build_folder(dst, "report") as tmp: ...``."""
    return FolderBuild(dst, kind)
