"""The house's layout (docs/design.md, "Layers"), checked from the source:

- no import circle among localmodel, reference and compare, counting imports inside
  functions (an import moved into a function to dodge a circle still makes one); an edge
  into a package's ``__init__`` is not counted;
- imports flow localmodel ← reference ← compare;
- no module over 700 lines but the data catalogues named here, each with its reason;
- the command line, the metric registry and the row readers load no renderer (a fresh
  interpreter, the same Python and path);
- no module of ``reference`` imports its own package or one above it, so two threads can
  import ``reference`` at once (a Dask worker unpickling a Reference while its task
  imports the package; see ``reference/__init__.py``).

The import graph is built here with :mod:`ast`, independently of
``/work/shared/tools/import_circles.py`` and of the packages themselves (nothing here
imports them).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("localmodel", "reference", "compare")
LAYER = {name: i for i, name in enumerate(PACKAGES)}      # a module imports only its own layer or below

MAX_LINES = 700
CATALOGUES = {
    "compare/stability/cases.py": "the stability battery: a catalogue of cases (data, and the small functions "
                                  "that build each case's scene and points)",
}
"""Modules allowed past :data:`MAX_LINES`: data catalogues, by path, with the reason."""


RENDERERS = ("drjit", "mitsuba", "matplotlib", "colour")


# ---- The import graph, from the source ----------------------------------------------------------

def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted name → file of every module under ``packages`` (a package is its ``__init__``)."""
    out = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def from_base(here: str, node: ast.ImportFrom) -> str:
    """The absolute module a ``from ... import`` names, resolved from ``here`` (the package
    a relative import starts in)."""
    if not node.level:
        return node.module or ""
    parts = here.split(".")[: len(here.split(".")) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """Module → the project modules it imports anywhere in its file (at the top, inside
    functions, under ``if``), an imported name resolved to the deepest module it names;
    edges into a package (its ``__init__``) and to itself left out."""
    mods = modules(root, packages)
    is_package = {m for m, p in mods.items() if p.name == "__init__.py"}

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        here = m if m in is_package else m.rpartition(".")[0]         # the package a relative import starts in
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = from_base(here, node)
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                target = resolve(name)
                if target is not None and target != m and target not in is_package:
                    graph[m].add(target)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()      # restored: a raised limit would change other tests' verdicts
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


# ---- Circles --------------------------------------------------------------------------------------



@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_circle_among_localmodel_reference_and_compare(package):
    found = [c for c in circles(import_graph(REPO)) if any(m.partition(".")[0] == package for m in c)]
    assert not found, "import circles (imports inside functions count):\n" + "\n".join(" <-> ".join(c) for c in found)


def test_the_graph_sees_a_circle_hidden_inside_a_function_and_ignores_package_inits(tmp_path):
    """The check can fail: a circle made by an import inside a function (relative and
    absolute) is found; an edge into a package's ``__init__`` is no circle."""
    pkg = tmp_path / "compare"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .a import f\n")
    (pkg / "a.py").write_text("from .sub import b\n\ndef f():\n    return b.g()\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("def g():\n    from ..a import f   # hidden\n    return f\n")
    (pkg / "c.py").write_text("import compare\nfrom compare import a\n")           # into __init__, then to a
    graph = import_graph(tmp_path, ("compare",))
    assert graph["compare.a"] == {"compare.sub.b"} and graph["compare.sub.b"] == {"compare.a"}
    assert graph["compare.c"] == {"compare.a"}
    assert circles(graph) == [["compare.a", "compare.sub.b"]]
    (pkg / "sub" / "b.py").write_text("def g():\n    import compare   # the package: not an edge\n")
    assert circles(import_graph(tmp_path, ("compare",))) == []


def test_imports_flow_localmodel_then_reference_then_compare():
    graph = import_graph(REPO)
    upward = sorted(f"{m} imports {t}" for m, ts in graph.items() for t in ts
                    if LAYER[t.partition(".")[0]] > LAYER[m.partition(".")[0]])
    assert not upward, "imports against the layers:\n" + "\n".join(upward)


# ---- Module sizes ---------------------------------------------------------------------------------

def _sizes() -> list:
    out = []
    for path in sorted(modules(REPO).values()):
        rel = path.relative_to(REPO).as_posix()
        out.append(pytest.param(rel, id=rel))
    return out


@pytest.mark.parametrize("rel", _sizes())
def test_no_module_is_over_700_lines_but_the_data_catalogues(rel):
    lines = len((REPO / rel).read_text(encoding="utf-8").splitlines())
    if rel in CATALOGUES:
        return
    assert lines <= MAX_LINES, f"{rel}: {lines} lines (at most {MAX_LINES} but for the catalogues {sorted(CATALOGUES)})"


def test_the_catalogues_named_exist_and_are_past_the_limit():
    """An entry of CATALOGUES that no longer needs its exception is taken out."""
    for rel, why in CATALOGUES.items():
        assert why and (REPO / rel).is_file(), rel
        assert len((REPO / rel).read_text(encoding="utf-8").splitlines()) > MAX_LINES, f"{rel} is small again"


# ---- Importing from two threads -------------------------------------------------------------------

def imports_of_own_package(root: Path, packages=("reference",)) -> list[str]:
    """``module:line statement`` for each import anywhere in a module's file that makes it
    wait for a package it belongs to (its own or one above) to be initialised:
    ``from . import x``, ``from .. import x``, ``from reference import x``, ``import
    reference.x``. ``from .x import name`` (a module) waits only for that module. A
    package's ``__init__`` importing its own modules is its own initialisation."""
    mods = modules(root, packages)
    is_package = {m for m, p in mods.items() if p.name == "__init__.py"}
    found = []
    for m, path in mods.items():
        here = m if m in is_package else m.rpartition(".")[0]
        above = {".".join(m.split(".")[:i]) for i in range(1, m.count(".") + 1)}    # packages m is inside
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                waits = [a.name.partition(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = from_base(here, node)
                waits = [base] if base in is_package else []
            else:
                continue
            if any(w in above for w in waits):
                found.append(f"{m}:{node.lineno} {ast.unparse(node)}")
    return found


def test_no_module_of_reference_imports_its_own_package():
    found = imports_of_own_package(REPO)
    assert not found, ("imports that wait for their own package (use `from .module import name`):\n"
                       + "\n".join(found))


def test_the_own_package_check_can_fail(tmp_path):
    pkg = tmp_path / "reference"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from . import a\nfrom .a import f\n")           # its own: allowed
    (pkg / "a.py").write_text("from .sub import b\nfrom .sub.b import g\n\ndef f():\n    from . import sub\n")
    (pkg / "sub" / "__init__.py").write_text("from . import b\n")
    (pkg / "sub" / "b.py").write_text("import reference.a\nfrom .. import a\nfrom ..a import f\n")
    assert imports_of_own_package(tmp_path) == ["reference.a:5 from . import sub", "reference.sub.b:1 import reference.a",
                                                "reference.sub.b:2 from .. import a"]


def test_reference_imports_from_two_threads_at_once():
    """A fresh interpreter with localmodel loaded (a study's worker plugin loads it): one
    thread imports ``reference`` while another imports ``reference.tiers`` (what
    unpickling a Reference does) the moment the package is in ``sys.modules``."""
    probe = """
import importlib, sys, threading
import localmodel
errors = []
def enter(name, after=None):
    while after and after not in sys.modules:
        pass
    try:
        importlib.import_module(name)
    except Exception as e:
        errors.append(f"{name}: {type(e).__name__}: {e}")
other = threading.Thread(target=enter, args=("reference.tiers", "reference"))
other.start()
enter("reference")
other.join()
print(errors)
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout


# ---- What importing loads -------------------------------------------------------------------------

def loaded_after(code: str, modules: tuple[str, ...] = RENDERERS) -> list[str]:
    """The ``modules`` (default: the renderers, plotting, colour science) in ``sys.modules``
    after ``code`` runs in a fresh interpreter: the same Python, this checkout first on the path."""
    probe = (f"import sys\n{code}\n"
             f"print(','.join(m for m in {modules!r} if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    return [m for m in line.split(",") if m]


def _main(*args: str) -> str:
    """Code that runs ``shadecmp ARGS`` in the probe, its output swallowed."""
    return ("import contextlib, io\nfrom compare.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    try:\n        main({list(args)!r})\n"
            "    except SystemExit:\n        pass")


def test_importing_the_command_line_loads_no_renderer():
    assert loaded_after("import compare.cli") == []


def test_shadecmp_help_loads_no_renderer():
    assert loaded_after(_main("--help")) == []
    assert loaded_after(_main("diff", "--help")) == []


def test_the_metric_registry_rows_and_stats_load_no_renderer():
    """What a report's wording and a study's aggregation read: labels, ties, fronts."""
    assert loaded_after("import compare.metrics, compare.rows, compare.stats\n"
                        "compare.metrics.metric_label('highlight_de2000_mean')") == []


def test_the_probe_sees_a_renderer_when_one_is_loaded():
    """The import checks can fail: the probe reports what the code loaded."""
    assert "colour" in loaded_after("import compare.metrics\ncompare.metrics.SRGB_COLOURSPACE")


def test_a_report_loads_scipy_optimize_only_to_fit_a_material():
    """scipy.optimize takes longer to import than the rest of ``reference``; a warm report
    (its fits cached) needs none of it, a fit does."""
    assert loaded_after("import reference, compare.analysis, compare.report", ("scipy.optimize",)) == []
    assert loaded_after("import reference.fitting as f, numpy as np\n"
                        "f._bounded_least_squares(np.eye(2), np.array([0.5, 2.0]))", ("scipy.optimize",)) \
        == ["scipy.optimize"]


def test_shadecmp_scenes_loads_no_renderer():
    assert loaded_after(_main("scenes")) == []


def test_the_report_package_loads_matplotlib_only_to_draw():
    """``shadecmp report`` starts its drawing server before matplotlib is loaded here
    (compare.report.drawing); a figure, or ``compare.report.plots``, loads it."""
    assert loaded_after("import compare.report, compare.report.drawing", ("matplotlib",)) == []
    assert loaded_after("import compare.report\ncompare.report.plots", ("matplotlib",)) == ["matplotlib"]
