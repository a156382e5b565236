"""``python -m compare``: the ``shadecmp`` command line."""

import sys

from .cli import main

sys.exit(main())
