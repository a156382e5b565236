"""Numerical stability of the local model: stiff and extreme cases, measured
(``shadecmp stability``).

:mod:`~compare.stability.cases` is the catalogue (the battery and the cases a scene gives),
:mod:`~compare.stability.judge` evaluates a case in float32 and float64 against
:mod:`~compare.stability.independent` (an extended-precision evaluation with its own
transforms) and gives the verdict, :mod:`~compare.stability.bounds` holds the bounds.
"""

from .bounds import FLOAT32_BOUND, FLOAT64_BOUND, VERDICTS
from .cases import CASES, Case, Probe, scene_cases
from .judge import TABLE_COLUMNS, format_markdown, format_table, run_case, stability, stability_table

__all__ = ["CASES", "FLOAT32_BOUND", "FLOAT64_BOUND", "TABLE_COLUMNS", "VERDICTS", "Case", "Probe", "format_markdown",
           "format_table", "run_case", "scene_cases", "stability", "stability_table"]
