"""The one error type of scene loading and validation."""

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
