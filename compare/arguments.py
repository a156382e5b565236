"""The ``shadecmp`` command line's arguments: the parser of every subcommand (the "parse"
of "parse → compute one object → present it"; :mod:`compare.cli` runs the commands).

Nothing here imports a renderer: ``shadecmp --help`` and ``shadecmp scenes`` stay light. A
subcommand whose options need a heavier module (``diff``'s metric names, from the metric
registry, which loads numpy) gets them only when it is the command being parsed
(:func:`build_parser`'s ``commands``).
"""

from __future__ import annotations

import argparse

__all__ = ["build_parser"]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("shadecmp")
    except PackageNotFoundError:        # a source tree that was never installed
        return "(not installed)"


def _scene_arguments(p, samples: bool = True) -> None:
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene parameter (a TOML [parameters] entry, a Mitsuba XML <default>), e.g. --set spin_angle=45 (repeatable)")
    if samples:
        p.add_argument("--samples", type=int, default=1, metavar="K",
                       help="KxK stratified samples per pixel, box filtered (default 1: pixel centres)")


def build_parser(commands: set[str] | None = None) -> argparse.ArgumentParser:
    """The ``shadecmp`` parser. ``commands``: the subcommands whose options are needed (None:
    all); the others get their name and help only, so that ``shadecmp --help`` imports
    nothing it does not show."""
    p = argparse.ArgumentParser(prog="shadecmp", description="How wrong are flat, Gouraud and Phong shading? "
                                "OpenGL's fixed-function lighting in Dr.Jit against Mitsuba 3 ground truth.")
    p.add_argument("--version", action="version", version=f"shadecmp {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a scene with the local model (flat, Gouraud or Phong)")
    r.add_argument("scene", help="a scene file (TOML, Mitsuba XML, PLY, OBJ) or a built-in name "
                                  "(see `shadecmp scenes`)")
    r.add_argument("--mode", choices=("flat", "gouraud", "phong"), default="phong")
    r.add_argument("-o", "--output", help="out.png (sRGB 8-bit) or out.exr (linear); default SCENE-MODE.png")
    r.add_argument("--precision", choices=("float32", "float64"), default="float32")
    _scene_arguments(r)

    f = sub.add_parser("reference", help="render a reference: exact (local model on the true surface) "
                                         "or physical (Mitsuba path tracing)")
    f.add_argument("scene", help="a scene file (TOML, Mitsuba XML, PLY, OBJ) or a built-in name")
    f.add_argument("--tier", choices=("exact", "physical"), default="exact")
    f.add_argument("-o", "--output", help="ref.exr (linear; NaN where undefined) or ref.png; the variance "
                                          "goes to ref.variance.exr and the metadata to ref.json")
    f.add_argument("--stderr", type=float, metavar="E",
                   help="physical: render until the RMS over lit pixels of the per-pixel standard "
                        "error is at most E (linear RGB; default 0.005)")
    f.add_argument("--spp", type=int, metavar="N", help="physical: exactly N paths per sample ray")
    f.add_argument("--max-spp", type=int, default=1024, metavar="N", help="physical: hard cap (default 1024)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--no-cache", action="store_true", help="neither read nor write the reference cache")
    _scene_arguments(f)

    q = sub.add_parser("report", help="compare flat, Gouraud and Phong against the references: an HTML report")
    q.add_argument("scenes", nargs="*", metavar="SCENE", help="scene files (TOML, Mitsuba XML, PLY, OBJ) or built-in names "
                                                                "(default: every built-in)")
    q.add_argument("-o", "--output", metavar="DIR", help="output folder (default reports/); one sub-folder per scene")
    q.add_argument("--tier", default="exact,physical", help="references: exact, or exact,physical (default); the "
                                                            "exact tier is the shading error's reference")
    q.add_argument("--modes", default="flat,gouraud,phong", help="shading modes (default all three)")
    q.add_argument("--tessellation", metavar="N,N,...", help="tessellation levels to sweep (default: log-spaced, "
                                                              "4…400 for spheres, 4…800 for tori)")
    q.add_argument("--sweep", action="append", default=[], metavar="NAME=START:STOP:STEP",
                   help="sweep a scene parameter, e.g. spin_angle=0:360:15 (repeatable)")
    q.add_argument("--quick", action="store_true", help="fewer tessellation levels")
    q.add_argument("--stderr", type=float, metavar="E", help="physical reference's standard error (default: a "
                                                             "quarter of the model error)")
    q.add_argument("--max-spp", type=int, default=1024, metavar="N", help="physical reference's spp cap")
    q.add_argument("--no-opengl", action="store_true", help="do not time the configurations in real OpenGL "
                                                            "(default: where the gl extra and a GL context exist)")
    q.add_argument("--no-decomposition", action="store_true",
                   help="do not say where the model error comes from (the chain of renders from GL's equations to "
                        "light transport, about as long as the physical reference itself)")
    _scene_arguments(q)

    d = sub.add_parser(
        "diff", help="compare an image with its reference (idiff's options and exit codes)",
        description="Compare TEST with REF as OpenImageIO's idiff does. Exit status: 0 pass, 1 warning, "
                    "2 failure, 3 size mismatch, 4 file error. With --variance (a physical reference's "
                    "variance), a per-pixel z-test with a Sidak-corrected significance decides.")
    if commands is None or "diff" in commands:
        _diff_arguments(d)

    o = sub.add_parser(
        "doctor", help="check what shadecmp needs and uses here: versions, LLVM, Mitsuba, OpenGL, browser, cache, CPU",
        description="Check this machine for shadecmp: the versions, the libLLVM Dr.Jit loaded and why, Mitsuba's "
                    "variants and CUDA, OpenGL through EGL, chromium for the browser tests, the reference cache, the "
                    "CPU and the SIMD width of Dr.Jit's kernels, and the report folder. Exit status: 0 all there, "
                    "1 something optional missing (a report still works), 2 something a report needs missing; each "
                    "problem comes with its fix.")
    o.add_argument("-o", "--output", metavar="DIR", default="reports",
                   help="the report folder to check for writing (default reports, as shadecmp report's)")
    o.add_argument("--json", dest="as_json", action="store_true", help="print the checks as JSON")

    s = sub.add_parser(
        "study", help="run a parameter study (TOML) here or on a Dask cluster: one report and a results table",
        description="Run a study: scenes × parameter grids × tessellations × modes × tiers, each cell a task on "
                    "Dask (a LocalCluster by default). Finished tasks are kept in DIR/tasks/ and reused when the "
                    "study runs again.")
    s.add_argument("study", metavar="STUDY.toml", help="the study description")
    s.add_argument("-o", "--output", metavar="DIR", help="output folder (default reports/<study name>)")
    s.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--workers", type=int, metavar="N", help="worker processes of the LocalCluster started here "
                                                            "(default: one per core, memory permitting); 0: run "
                                                            "in this process without Dask")
    s.add_argument("--variant", choices=("llvm_ad_rgb", "cuda_ad_rgb", "auto"), default="llvm_ad_rgb",
                   help="Mitsuba variant of the workers: cuda_ad_rgb when a CUDA device is available "
                        "(else llvm_ad_rgb, and the report says so), auto, or llvm_ad_rgb (default)")
    s.add_argument("--retries", type=int, default=2, metavar="N", help="resubmissions of a task that raised "
                                                                       "(default 2)")
    s.add_argument("--cache", metavar="DIR", help="reference cache the workers use (a folder they all see; "
                                                  "default their $SHADECMP_CACHE)")
    s.add_argument("--no-cache", action="store_true", help="workers neither read nor write a reference cache")
    s.add_argument("--trace", metavar="FILE", help="append one JSON line per task start and end to FILE "
                                                   "(a file every worker can write)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    t = sub.add_parser("stability", help="numerical stability: the battery of stiff and extreme cases, "
                                         "or the cases derived from a scene")
    t.add_argument("scene", nargs="?", help="a TOML scene file or built-in name (default: the battery)")
    t.add_argument("--json", metavar="PATH", help="also write the rows as JSON to PATH")
    t.add_argument("--case", action="append", default=[], metavar="NAME",
                   help="run only the battery cases whose name contains NAME (repeatable)")
    t.add_argument("--no-heavy", action="store_true", help="leave out the largest scene")
    t.add_argument("--markdown", action="store_true", help="print a Markdown table instead")

    sub.add_parser("scenes", help="list the built-in scenes and their parameters")

    k = sub.add_parser("cache", help="the reference cache: list, size, clear, prune",
                       description="List or remove the entries of the reference cache ($SHADECMP_CACHE, default "
                                   "~/.cache/shadecmp/references). Only files the cache wrote are touched.")
    k.add_argument("action", choices=("list", "size", "clear", "prune"),
                   help="list: entries (last used, size, tier, spp, scene); size: the total; clear: remove every "
                        "entry; prune: remove the least recently used until under --max-size")
    k.add_argument("--max-size", metavar="SIZE", help="prune: e.g. 2G, 500M (default $SHADECMP_CACHE_MAX)")
    k.add_argument("--cache", metavar="DIR", help="the cache folder (default $SHADECMP_CACHE or ~/.cache/...)")

    a = sub.add_parser("approve", help="copy the new image of one failed image test over its baseline",
                       description="Copy the new image of one failure of the pytest plugin's failure page over "
                                   "its baseline, atomically, and say what it replaced.")
    a.add_argument("results", metavar="RESULTS_DIR", help="the failure page's folder (reports/image-failures)")
    a.add_argument("test_id", metavar="TEST_ID", help="the failure's id on the page (a test's node id)")
    return p


def _diff_arguments(d: argparse.ArgumentParser) -> None:
    """``shadecmp diff``'s options: its metric names come from the metric registry, which
    loads numpy, so they are added only when ``diff`` is the command (``shadecmp --help``
    stays light)."""
    from .metrics import METRICS
    from .regression.ztest import DEFAULT_ALPHA, DEFAULT_PASS_RATE, DEFAULT_Z_BOUND


    d.add_argument("test", metavar="TEST", help="the image under test (.exr, .png 8/16-bit, .npy, ...)")
    d.add_argument("reference", metavar="REF", help="the reference image")
    d.add_argument("--metric", choices=tuple(m.name for m in METRICS.values() if m.pixel), default="rmse",
                   help="per-pixel error the thresholds apply to (default rmse: largest channel |test - ref|)")
    d.add_argument("--fail", type=float, metavar="T",
                   help="failure threshold on a pixel's error (default 1e-6; off with --variance)")
    d.add_argument("--failpercent", type=float, default=0.0, metavar="P",
                   help="allow P%% of the pixels over --fail (default 0)")
    d.add_argument("--hardfail", type=float, metavar="T", help="fail if any pixel's error is over T")
    d.add_argument("--allowfailures", type=int, default=0, metavar="N",
                   help="pass when at most N pixels are over --fail, by any amount (idiff's -allowfailures; "
                        "default 0: off)")
    d.add_argument("--warn", type=float, metavar="T", help="warning threshold (default 1e-6; off with --variance)")
    d.add_argument("--warnpercent", type=float, default=0.0, metavar="P",
                   help="allow P%% of the pixels over --warn (default 0)")
    d.add_argument("--variance", metavar="REF_VAR",
                   help="the reference's variance image (e.g. ref.variance.exr): run the z-test")
    d.add_argument("--test-variance", metavar="TEST_VAR",
                   help="the test image's own variance (two independent renders), added to REF_VAR")
    d.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"z-test: whole-image significance (default {DEFAULT_ALPHA:g}), Sidak-corrected per pixel")
    d.add_argument("--z-bound", type=float, default=DEFAULT_Z_BOUND, metavar="Z",
                   help=f"z-test: a pixel passes the pass rate when |z| < Z (default {DEFAULT_Z_BOUND:g})")
    d.add_argument("--pass-rate", type=float, default=DEFAULT_PASS_RATE, metavar="R",
                   help=f"z-test: required share of pixels with |z| < Z (default {DEFAULT_PASS_RATE:g})")
    d.add_argument("--variance-floor", type=float, default=0.0, metavar="V",
                   help="z-test: raise every variance to at least V (default 0)")
    d.add_argument("--pvalue-map", metavar="PATH",
                   help="where the z-test writes its p-value map on failure (.exr, .npy or .png; "
                        "default beside -o, else beside TEST: NAME.pvalue.exr)")
    d.add_argument("-o", "--output", metavar="DIFF",
                   help="write the per-pixel error map: .png (colour bar), .exr or .npy (values)")
    out = d.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the result as JSON instead of the summary")
    out.add_argument("-q", "--quiet", action="store_true",
                     help="print nothing: the exit status says it (idiff's -q: on a failure, FAILURE on stderr; "
                          "an error still prints its one line)")
