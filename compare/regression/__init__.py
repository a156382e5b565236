"""Regression use (docs/design.md §5): ``shadecmp diff``'s comparison
(:mod:`~compare.regression.diff`, :mod:`~compare.regression.ztest`), the pytest helpers
(:mod:`~compare.regression.testing`) and the plugin (:mod:`~compare.regression.pytest_plugin`)."""
