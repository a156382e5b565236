"""The errors users see: a scene that breaks a rule (:class:`SceneError`) and a file that
cannot be read or written (:class:`FileError`). Both pickle whole, so that one raised in a
worker process (a figure, a study task) reaches the command line as it was."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene (file, dict or mesh) that breaks a rule.

    The message names the source, the field and the rule, e.g.
    ``scene.toml: lights[1].spot_cutoff: must be in [0, 90] or equal 180 (got 95.0)``.

    Attributes
    ----------
    source : str
        File path, ``"<dict>"`` or ``"builtin:NAME"``.
    field : str
        Dotted path of the offending field (``""`` for the whole document).
    rule : str
        What was expected, with what was found.
    """

    def __init__(self, source: str, field: str, rule: str):
        self.source, self.field, self.rule = source, field, rule
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {rule}")

    def __reduce__(self):                 # pickled whole: raised in a worker process, caught here
        return type(self), (self.source, self.field, self.rule)


class FileError(OSError):
    """A file or folder that cannot be read or written: the path, the operation and the
    reason, e.g. ``cannot write out/x/images/exact.js: No space left on device``.

    The command line prints it as one line and exits with status 4 (as ``shadecmp diff``
    does for file errors). Attributes ``path``, ``operation`` and ``reason``.
    """

    def __init__(self, path: str, operation: str, reason: str):
        super().__init__(f"cannot {operation} {path}: {reason}" if path else f"cannot {operation}: {reason}")
        self.path, self.operation, self.reason = path, operation, reason

    def __str__(self) -> str:
        return self.args[0]

    def __reduce__(self):                 # pickled whole: raised in a worker process, caught here
        return _rebuild, (type(self), self.__dict__ | {"args": self.args})


def _rebuild(cls, state: dict):
    """A :class:`FileError` (or subclass) unpickled: its attributes and message as they were."""
    e = cls.__new__(cls)
    OSError.__init__(e, *state.pop("args"))
    e.__dict__.update(state)
    return e


class NotOurs(FileError):
    """A path shadecmp would replace but did not make (it holds no marker). ``option``:
    the option that chose the path, named in the advice."""

    def __init__(self, path: str, option: str = "-o"):
        super().__init__(path, "replace", "it exists and was not made by shadecmp")
        self.args = (f"{path} exists and was not made by shadecmp; choose another {option} or remove it",)
