"""Run a command's ``main(argv)`` in this process, as ``subprocess.run`` would report it.

A Python start that imports Mitsuba and Dr.Jit costs one to two seconds; the tests of a
command's many arguments and exit codes run its ``main`` here instead, and each command
keeps at least one test through ``python -m ...`` (the entry point, the exit status of
the process).
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess


def run_main(main, argv, cwd=None) -> subprocess.CompletedProcess:
    """``main(argv)`` with stdout and stderr captured and, if given, ``cwd`` as the working
    folder; argparse's ``SystemExit`` is its exit status."""
    argv = [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())
