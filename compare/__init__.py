"""shadecmp's comparisons, reports and command line (DESIGN.md section 5).

- :mod:`compare.analysis`: the research API; :func:`~compare.analysis.compare_scene`
  computes one scene's :class:`~compare.comparison.SceneComparison`.
- :mod:`compare.metrics`: every metric, one registry; :mod:`compare.timing`: run time.
- :mod:`compare.report`: a comparison presented as an offline HTML folder.
- :mod:`compare.regression`: ``shadecmp diff``, ``assert_image_close`` and the pytest plugin.
- :mod:`compare.studies`: parameter studies on Dask; :mod:`compare.stability`: stiff cases.
- :mod:`compare.notebook`: :func:`show`, the report's flip viewer in a notebook cell.
- :mod:`compare.cli`: the ``shadecmp`` command (nothing else imports it).
"""

__all__ = ["show"]


def show(*images, **options):
    """The report's flip viewer of ``images`` in a notebook cell (:func:`compare.notebook.show`)."""
    from .notebook import show as _show

    return _show(*images, **options)
