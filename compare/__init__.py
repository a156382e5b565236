"""shadecmp's comparisons, reports and command line (docs/design.md §5).

- :mod:`compare.analysis`: the research API; :func:`~compare.analysis.compare_scene`
  computes one scene's :class:`~compare.comparison.SceneComparison`.
- :mod:`compare.rows`: reading result rows (Pareto front, equal quality, ties, the
  crossover); :mod:`compare.stats`: a median's interval and ties.
- :mod:`compare.metrics`: every metric, one registry; :mod:`compare.timing`: run time.
- :mod:`compare.report`: a comparison presented as an offline HTML folder.
- :mod:`compare.regression`: ``shadecmp diff``, ``assert_image_close`` and the pytest plugin.
- :mod:`compare.studies`: parameter studies on Dask; :mod:`compare.stability`: stiff cases.
- :mod:`compare.notebook`: :func:`show`, the report's flip viewer in a notebook cell, and a
  comparison shown in a cell.
- :mod:`compare.cli`: the ``shadecmp`` command (nothing else imports it).

Importing :mod:`compare` loads nothing else: ``shadecmp --help`` and a test session that
only collects stay light. Inside IPython or Jupyter it also lets a ``SceneComparison``
show itself (:func:`compare.notebook.register`, the presentation loaded on first display).
"""

import functools
import sys

__all__ = ["show"]


def show(*images, **options):
    """The report's flip viewer of ``images`` in a notebook cell (:func:`compare.notebook.show`)."""
    from .notebook import show as _show      # the presentation (report, Jinja2): loaded when first shown

    return _show(*images, **options)


def _present(name: str, comparison):
    from . import notebook                   # the presentation: loaded when a comparison is first displayed

    return getattr(notebook, name)(comparison)


def _show_comparisons_in_ipython() -> None:
    """Inside IPython or Jupyter (the shell already running), display a ``SceneComparison``
    through :mod:`compare.notebook` (registered by the class's name: nothing is imported)."""
    ipython = sys.modules.get("IPython")
    shell = getattr(ipython, "get_ipython", lambda: None)() if ipython is not None else None
    if shell is None or not hasattr(shell, "display_formatter"):
        return
    formatters = shell.display_formatter.formatters
    for mime, name in (("text/html", "comparison_html"), ("image/png", "comparison_png")):
        formatters[mime].for_type_by_name("compare.comparison", "SceneComparison", functools.partial(_present, name))


_show_comparisons_in_ipython()
