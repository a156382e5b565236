"""The TOML scene format (docs/design.md §2): a file's text becomes a scene document.

TOML is read by the standard library's ``tomllib`` (Python ≥ 3.11) or its backport
``tomli`` (Python 3.10), which is the same parser.
"""

from __future__ import annotations

try:
    import tomllib
except ModuleNotFoundError:     # Python 3.10
    import tomli as tomllib

from ..errors import SceneError

__all__ = ["parse_toml", "read_toml"]


def read_toml(path: str) -> dict:
    """The document of the TOML scene file at ``path`` (UTF-8 text).

    Raises :class:`SceneError` naming the file when it cannot be read, is not UTF-8, or is
    not TOML (with the parser's line and column).
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(path, "", f"must be UTF-8 TOML text ({e})") from None
    except OSError as e:
        raise SceneError(path, "", f"cannot be read ({e.strerror})") from None
    return parse_toml(text, path)


def parse_toml(text: str, source: str) -> dict:
    """The document of TOML ``text``; ``source`` names it in errors."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, "", f"malformed TOML: {e}") from None
    except RecursionError:
        raise SceneError(source, "", "malformed TOML: nested too deeply") from None
