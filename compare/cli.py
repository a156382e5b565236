"""The ``shadecmp`` command line: every subcommand, one way to fail.

    shadecmp render SCENE [--mode flat|gouraud|phong] [-o out.png|out.exr] [--set name=value ...]
    shadecmp reference SCENE [--tier exact|physical] [--stderr E | --spp N] [-o ref.exr]
    shadecmp report [SCENE ...] [-o DIR] [--tier exact,physical] [--modes ...] [--tessellation ...]
                    [--sweep name=start:stop:step ...] [--quick]
    shadecmp diff TEST REF [--metric M] [--fail T] [--failpercent P] [--allowfailures N] [--warn T]
                  [--warnpercent P] [--hardfail T] [--variance REF_VAR] [-o diff.png] [--json | -q]
    shadecmp doctor [--json] [-o DIR]
    shadecmp study STUDY.toml [-o DIR] [--scheduler ADDRESS] [--workers N] [--variant ...]
    shadecmp stability [SCENE] [--json PATH] [--case NAME ...] [--no-heavy] [--markdown]
    shadecmp scenes
    shadecmp cache list|size|clear|prune [--max-size 2G] [--cache DIR]
    shadecmp approve RESULTS_DIR TEST_ID

Each command reads: parse the arguments, compute one object, present it. A mistake prints
one line and no traceback; the exit status says what kind (:data:`EXIT_STATUS`): 2 for a
usage or scene error (and ``diff``'s failure, as idiff), 3 for ``diff``'s size mismatch,
4 for a file that cannot be read or written (the path, the operation, the OS's reason),
130 when interrupted. ``study`` exits 1 when some tasks failed, ``stability`` when a case
fails, ``diff`` when it warns; ``doctor`` 1 when something optional is missing, 2 when
something a report needs is.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time

__all__ = ["EXIT_STATUS", "UsageError", "build_parser", "main"]


class UsageError(Exception):
    """A command-line mistake: printed as one line, exit status 2."""


EXIT_STATUS = {"usage": 2, "scene": 2, "size": 3, "file": 4, "interrupted": 130}
"""Exit status by kind of failure (``diff``'s results use idiff's 0, 1, 2 as well)."""


# ---- Arguments shared by several commands ---------------------------------------------------

def _parse_sets(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise UsageError(f"--set {item!r}: expected name=value")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"--set {item!r}: value must be a number") from None
    return out


def _csv(text: str, what: str, choices=None, conv=str) -> list:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise UsageError(f"--{what}: empty list")
    out = []
    for x in items:
        if choices and x not in choices:
            raise UsageError(f"--{what}: unknown {x!r} (choose from {', '.join(choices)})")
        try:
            out.append(conv(x))
        except ValueError:
            raise UsageError(f"--{what}: {x!r} is not a valid value") from None
    return out


def _output_file(path: str, option: str = "-o", extensions=(".png", ".exr")) -> str:
    """Check a file the user names for output: its extension, and that its folder exists."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in extensions:
        kinds = {".png": ".png (sRGB, 8-bit)", ".exr": ".exr (linear float)", ".npy": ".npy (values)"}
        raise UsageError(f"{option} {path}: output must end in " + " or ".join(kinds.get(e, e) for e in extensions))
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise UsageError(f"{option} {path}: is a folder")
    if not os.path.isdir(folder):
        raise UsageError(f"{option} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"{option} {path}: folder {folder} is not writable")
    return path


def _scene_arguments(p, samples: bool = True) -> None:
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene parameter (a TOML [parameters] entry, a Mitsuba XML <default>), e.g. --set spin_angle=45 (repeatable)")
    if samples:
        p.add_argument("--samples", type=int, default=1, metavar="K",
                       help="KxK stratified samples per pixel, box filtered (default 1: pixel centres)")


def _command_line(argv) -> str:
    return "shadecmp " + " ".join(shlex.quote(a) for a in argv)


# ---- render, reference, scenes -----------------------------------------------------------

def cmd_render(args) -> int:
    import localmodel
    from localmodel.imageio import write_image

    out = _output_file(args.output or f"{os.path.splitext(os.path.basename(args.scene))[0]}-{args.mode}.png")
    scene = localmodel.load_scene(args.scene, **_parse_sets(args.set))
    t0 = time.perf_counter()
    img = localmodel.render(scene, mode=args.mode, precision=args.precision, samples=args.samples)
    seconds = time.perf_counter() - t0
    write_image(out, img)
    print(f"{out}: {scene.name}, {args.mode}, {img.shape[1]}x{img.shape[0]}, "
          f"{args.precision}, {args.samples}x{args.samples} samples/pixel, {seconds:.2f} s")
    return 0


def cmd_reference(args) -> int:
    import localmodel
    import reference
    from localmodel._files import atomic_write, to_json
    from localmodel.imageio import write_image

    out = _output_file(args.output or f"{os.path.splitext(os.path.basename(args.scene))[0]}-{args.tier}.exr")
    if args.spp is not None and args.spp < 2:
        raise UsageError(f"--spp must be >= 2 (got {args.spp})")
    if args.stderr is not None and not args.stderr > 0:
        raise UsageError(f"--stderr must be > 0 (got {args.stderr})")
    if args.max_spp < 2:
        raise UsageError(f"--max-spp must be >= 2 (got {args.max_spp})")
    if args.tier == "exact" and (args.spp is not None or args.stderr is not None):
        raise UsageError("--spp and --stderr apply to the physical tier only")
    scene = localmodel.load_scene(args.scene, **_parse_sets(args.set))
    ref = reference.render(scene, args.tier, spp=args.spp, stderr=args.stderr, seed=args.seed,
                           samples=args.samples, max_spp=args.max_spp, cache=not args.no_cache)
    stem = os.path.splitext(out)[0]
    written = [write_image(out, ref.image)]
    if ref.variance is not None:
        written.append(write_image(f"{stem}.variance.exr", ref.variance))
    written.append(atomic_write(f"{stem}.json", to_json({"scene": scene.name, "source": scene.source,
                                                         "parameters": dict(scene.parameters), "cached": ref.cached,
                                                         **ref.meta()})))
    quality = ""
    if ref.tier == "physical":
        quality = (f", {ref.spp} spp, standard error {ref.stderr['rms']:.3g} RMS, "
                   f"{ref.stderr['p99']:.3g} p99 over lit pixels")
    source = "from the cache" if ref.cached else f"{ref.seconds:.2f} s"
    print(f"{', '.join(written)}: {scene.name}, {ref.tier} ({ref.integrator}){quality}, {source}")
    for note in ref.notes:
        print(f"  note: {note}")
    return 0


def cmd_scenes(args) -> int:
    import localmodel

    for name in localmodel.builtin_scenes():
        scene = localmodel.load_scene(name)
        params = ", ".join(f"{k}={v:g}" for k, v in scene.parameters.items())
        print(f"{name:20s} {scene.document.get('description', '')}" + (f"  [{params}]" if params else ""))
    return 0


# ---- cache, approve -------------------------------------------------------------------------

def _size_text(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024


def _age_text(seconds: float) -> str:
    for unit, length in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= length:
            return f"{seconds / length:.0f} {unit}"
    return f"{max(seconds, 0):.0f} s"


def cmd_cache(args) -> int:
    from reference import cache

    folder = args.cache or cache.cache_dir()
    cap = cache.max_size()
    if args.action == "prune":
        try:
            limit = cache.parse_size(args.max_size) if args.max_size else cap
        except ValueError as e:
            raise UsageError(f"--max-size: expected {e}") from None
        if limit is None:
            raise UsageError("prune needs --max-size SIZE (or SHADECMP_CACHE_MAX)")
        removed = cache.prune(limit, folder)
    elif args.action == "clear":
        removed = cache.clear(folder)
    else:
        removed = None
    found = cache.entries(folder, meta=args.action == "list")
    total = sum(e.size for e in found)
    if removed is not None:
        print(f"{folder}: removed {len(removed)} entries ({_size_text(sum(e.size for e in removed))}); "
              f"{len(found)} left, {_size_text(total)}")
        return 0
    print(f"{folder}: {len(found)} entries, {_size_text(total)}"
          + (f" (cap {_size_text(cap)}, SHADECMP_CACHE_MAX)" if cap is not None else ""))
    if args.action == "list" and found:
        now = time.time()
        print(f"  {'used':>7}  {'size':>10}  {'tier':8}  {'spp':>5}  {'scene':20}  key")
        for e in reversed(found):                     # the most recently used first
            m = e.meta or {}
            spp = "-" if m.get("spp") is None else str(m["spp"])
            scene = m.get("scene", "?") if e.meta is not None else "(no header: earlier format or damaged)"
            print(f"  {_age_text(now - e.used):>7}  {_size_text(e.size):>10}  {m.get('tier', '?'):8}  {spp:>5}  "
                  f"{scene:20}  {e.key[:12]}")
    return 0


def cmd_approve(args) -> int:
    from .regression.approve import ApproveError, approve

    try:
        approvals = approve(args.results, args.test_id)
    except ApproveError as e:
        raise UsageError(str(e)) from None
    for a in approvals:
        print(a)
    return 0


# ---- report ---------------------------------------------------------------------------------

def cmd_report(args) -> int:
    import localmodel
    from localmodel._files import check_owned, check_replaceable, unique_names

    from .analysis import ComparisonSettings, compare_scene, parse_sweep
    from .report import html, write_index, write_scene

    # ---- Parse ----
    tiers = _csv(args.tier, "tier", ("exact", "physical"))
    modes = _csv(args.modes, "modes", localmodel.MODES)
    levels = _csv(args.tessellation, "tessellation", conv=int) if args.tessellation else None
    try:
        sweeps = [parse_sweep(text) for text in args.sweep]
        settings = ComparisonSettings(tiers=tiers, modes=modes, levels=levels, sweeps=sweeps, quick=args.quick,
                                      stderr=args.stderr, max_spp=args.max_spp, samples=args.samples,
                                      command=_command_line(args.argv), opengl=not args.no_opengl,
                                      decompose=not args.no_decomposition)
    except ValueError as e:
        raise UsageError(str(e)) from None
    overrides = _parse_sets(args.set)
    scenes = [localmodel.load_scene(n, **overrides) for n in (args.scenes or localmodel.builtin_scenes())]
    for name, _ in sweeps:
        for sc in scenes:
            if name not in sc.parameters:
                raise UsageError(f"--sweep {name}: scene {sc.name} has no parameter {name!r} "
                                 f"(it has: {', '.join(sc.parameters) or 'none'})")
    root = args.output or "reports"
    if os.path.exists(root) and not os.path.isdir(root):
        raise UsageError(f"-o {root}: exists and is not a folder")
    folders = unique_names(sc.name for sc in scenes)      # names from files are names, never paths
    for folder in folders:                                 # before anything is computed
        check_replaceable(os.path.join(root, folder))
    if len(scenes) > 1:
        check_owned(root, html.INDEX_FILES)

    # ---- Compute one comparison per scene, present each ----
    t0 = time.perf_counter()
    comparisons, pages = [], []
    for scene, folder in zip(scenes, folders):
        comparison = compare_scene(scene, settings)
        pages.append(write_scene(comparison, os.path.join(root, folder)))
        comparisons.append(comparison)
        print(pages[-1])
    if len(scenes) > 1:
        print(write_index(root, comparisons, folders))
    print(f"{len(scenes)} scene{'s' if len(scenes) > 1 else ''}, tiers {', '.join(settings.tiers)}, "
          f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


# ---- diff -----------------------------------------------------------------------------------

def cmd_diff(args) -> int:
    import math

    from localmodel.errors import FileError
    from localmodel.imageio import read_image, write_image

    from .metrics import METRICS
    from .regression.diff import EXIT_FAIL, STATUS, SizeMismatch, diff_images, shape_text
    from .regression.ztest import VarianceError, pvalue_display
    from .report.plots import error_map

    # ---- Parse ----
    for name in ("fail", "warn", "hardfail"):
        t = getattr(args, name)
        if t is not None and (math.isnan(t) or t < 0):
            raise UsageError(f"--{name}: expected a threshold >= 0, found {t:g}")
    for name in ("failpercent", "warnpercent"):
        if not 0.0 <= getattr(args, name) <= 100.0:
            raise UsageError(f"--{name}: expected a percentage in [0, 100], found {getattr(args, name):g}")
    if not 0.0 < args.alpha < 1.0:
        raise UsageError(f"--alpha: expected a significance level in (0, 1), found {args.alpha:g}")
    if not 0.0 <= args.pass_rate <= 1.0:
        raise UsageError(f"--pass-rate: expected a share in [0, 1], found {args.pass_rate:g}")
    if not args.z_bound > 0.0:
        raise UsageError(f"--z-bound: expected a positive bound, found {args.z_bound:g}")
    if not (args.variance_floor >= 0.0 and math.isfinite(args.variance_floor)):
        raise UsageError(f"--variance-floor: expected a finite value >= 0, found {args.variance_floor:g}")
    if args.test_variance and not args.variance:
        raise UsageError("--test-variance needs --variance (the reference's)")
    if args.allowfailures < 0:
        raise UsageError(f"--allowfailures: expected a count of pixels >= 0, found {args.allowfailures}")
    outputs = (".png", ".exr", ".npy")
    for option, path in (("-o", args.output), ("--pvalue-map", args.pvalue_map)):
        if path:
            try:
                _output_file(path, option, outputs)
            except UsageError as e:
                raise FileError(path, "write", str(e).split(": ", 1)[1]) from None
    test, ref = read_image(args.test), read_image(args.reference)
    if test.shape != ref.shape:
        raise SizeMismatch(f"images differ in size: {args.test} is {shape_text(test)}, "
                           f"{args.reference} {shape_text(ref)}")
    if args.metric in ("relative", "flip", "de2000") and test.shape[2] not in (1, 3):
        raise FileError(args.test, "compare", f"metric {args.metric} needs RGB (3 channels) or grey (1), found "
                                              f"{test.shape[2]} channels")
    variances = {}
    for option, path in (("--variance", args.variance), ("--test-variance", args.test_variance)):
        if path:
            v = read_image(path)
            if v.shape != test.shape:
                raise SizeMismatch(f"{option} {path} is {shape_text(v)}, its image {shape_text(test)}")
            variances[option] = v

    # ---- Compute ----
    try:
        result = diff_images(test, ref, metric=args.metric, fail=args.fail, failpercent=args.failpercent,
                             hardfail=args.hardfail, allowfailures=args.allowfailures, warn=args.warn, warnpercent=args.warnpercent,
                             variance=variances.get("--variance"), test_variance=variances.get("--test-variance"),
                             alpha=args.alpha, z_bound=args.z_bound, pass_rate=args.pass_rate,
                             variance_floor=args.variance_floor, test_name=args.test, reference_name=args.reference)
    except VarianceError as e:
        option, path = (("--test-variance", args.test_variance) if e.which == "test_variance"
                        else ("--variance", args.variance))
        raise FileError(path, "read", f"{option}: {e.detail}") from None
    except ValueError as e:
        raise UsageError(str(e)) from None

    # ---- Present ----
    def write_map(path, values, title, label):
        if path.lower().endswith(".png"):
            error_map(path, values, title=title, label=label)
        else:
            write_image(path, values)

    notes = []
    if args.output:
        write_map(args.output, result.error_map, f"{args.metric}: {os.path.basename(args.test)} vs "
                                                 f"{os.path.basename(args.reference)}", METRICS[args.metric].label)
    z = result.ztest
    if z is not None and not z.passed:
        path = args.pvalue_map or os.path.splitext(args.output or args.test)[0] + ".pvalue.exr"
        values = pvalue_display(z.p_map) if path.lower().endswith(".png") else z.p_map
        try:
            write_map(path, values, f"z-test: -log10 p (Sidak level {z.alpha_pixel:.2g})", "-log10 p")
            notes.append(f"p-value map: {path}")
        except FileError as e:
            if args.pvalue_map:
                raise
            if not args.quiet:
                print(f"shadecmp: warning: {e}", file=sys.stderr)
    if args.quiet:              # idiff -q: nothing on a match or a warning; "FAILURE" on stderr
        if result.exit_code == EXIT_FAIL:
            print(STATUS[EXIT_FAIL], file=sys.stderr)
    elif args.json:
        print(json.dumps(_json_plain(result.to_dict()), indent=1))
    else:
        print(result.summary())
        for n in notes:
            print(f"  {n}")
    return result.exit_code


def _json_plain(v):
    """JSON-able data with non-finite floats as the strings "inf", "-inf", "nan"."""
    import math

    import numpy as np

    if isinstance(v, dict):
        return {k: _json_plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_plain(x) for x in v]
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, (np.integer, np.bool_)):
        return v.item()
    return v


# ---- doctor -------------------------------------------------------------------------------

def cmd_doctor(args) -> int:
    from .doctor import diagnose, format_text

    result = diagnose(args.output)
    print(json.dumps(_json_plain(result), indent=1) if args.as_json else format_text(result))
    return result["exit_code"]


# ---- study ------------------------------------------------------------------------------

def cmd_study(args) -> int:
    from .studies import run_study

    summary = run_study(args.study, args.output, workers=args.workers, scheduler=args.scheduler,
                        variant=args.variant, retries=args.retries, cache_dir=False if args.no_cache else args.cache,
                        trace=args.trace, progress=False if args.no_progress else None,
                        command=_command_line(args.argv))
    return 1 if summary["tasks"]["failed"] else 0


# ---- stability ------------------------------------------------------------------------------

def cmd_stability(args) -> int:
    from localmodel._files import atomic_write, to_json

    from .stability import CASES, format_markdown, format_table, scene_cases, stability, stability_table

    if args.json:
        _output_file(args.json, "--json", (".json",))
    if args.scene is not None:
        import localmodel

        cases = scene_cases(localmodel.load_scene(args.scene))
    else:
        cases = [c for c in CASES if not (args.no_heavy and c.heavy)]
    if args.case:
        cases = [c for c in cases if any(s in c.name for s in args.case)]
        if not cases:
            raise UsageError(f"--case {', '.join(args.case)}: no such case")
    rows = stability(cases=cases)
    print(format_markdown(rows) if args.markdown else format_table(rows))
    if args.json:
        atomic_write(args.json, to_json({"rows": rows, "table": stability_table(rows)}))
    return 1 if any(r["verdict"] == "fail" for r in rows) else 0


# ---- The parser and main ---------------------------------------------------------------------

def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("shadecmp")
    except PackageNotFoundError:        # a source tree that was never installed
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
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
    r.set_defaults(func=cmd_render)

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
    f.set_defaults(func=cmd_reference)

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
    q.set_defaults(func=cmd_report)

    from .metrics import METRICS
    from .regression.ztest import DEFAULT_ALPHA, DEFAULT_PASS_RATE, DEFAULT_Z_BOUND

    d = sub.add_parser(
        "diff", help="compare an image with its reference (idiff's options and exit codes)",
        description="Compare TEST with REF as OpenImageIO's idiff does. Exit status: 0 pass, 1 warning, "
                    "2 failure, 3 size mismatch, 4 file error. With --variance (a physical reference's "
                    "variance), a per-pixel z-test with a Sidak-corrected significance decides.")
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
    d.set_defaults(func=cmd_diff)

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
    o.set_defaults(func=cmd_doctor)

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
    s.set_defaults(func=cmd_study)

    t = sub.add_parser("stability", help="numerical stability: the battery of stiff and extreme cases, "
                                         "or the cases derived from a scene")
    t.add_argument("scene", nargs="?", help="a TOML scene file or built-in name (default: the battery)")
    t.add_argument("--json", metavar="PATH", help="also write the rows as JSON to PATH")
    t.add_argument("--case", action="append", default=[], metavar="NAME",
                   help="run only the battery cases whose name contains NAME (repeatable)")
    t.add_argument("--no-heavy", action="store_true", help="leave out the largest scene")
    t.add_argument("--markdown", action="store_true", help="print a Markdown table instead")
    t.set_defaults(func=cmd_stability)

    c = sub.add_parser("scenes", help="list the built-in scenes and their parameters")
    c.set_defaults(func=cmd_scenes)

    k = sub.add_parser("cache", help="the reference cache: list, size, clear, prune",
                       description="List or remove the entries of the reference cache ($SHADECMP_CACHE, default "
                                   "~/.cache/shadecmp/references). Only files the cache wrote are touched.")
    k.add_argument("action", choices=("list", "size", "clear", "prune"),
                   help="list: entries (last used, size, tier, spp, scene); size: the total; clear: remove every "
                        "entry; prune: remove the least recently used until under --max-size")
    k.add_argument("--max-size", metavar="SIZE", help="prune: e.g. 2G, 500M (default $SHADECMP_CACHE_MAX)")
    k.add_argument("--cache", metavar="DIR", help="the cache folder (default $SHADECMP_CACHE or ~/.cache/...)")
    k.set_defaults(func=cmd_cache)

    a = sub.add_parser("approve", help="copy the new image of one failed image test over its baseline",
                       description="Copy the new image of one failure of the pytest plugin's failure page over "
                                   "its baseline, atomically, and say what it replaced.")
    a.add_argument("results", metavar="RESULTS_DIR", help="the failure page's folder (reports/image-failures)")
    a.add_argument("test_id", metavar="TEST_ID", help="the failure's id on the page (a test's node id)")
    a.set_defaults(func=cmd_approve)
    return p


def _status(e: BaseException) -> tuple[int, str]:
    """The exit status and the one line for an error (None: not one of ours)."""
    from localmodel._files import os_error
    from localmodel.errors import FileError, SceneError

    from .regression.diff import SizeMismatch
    from .studies.description import StudyError

    if isinstance(e, (UsageError, StudyError)):
        return EXIT_STATUS["usage"], str(e)
    if isinstance(e, SceneError):
        return EXIT_STATUS["scene"], str(e)
    if isinstance(e, SizeMismatch):
        return EXIT_STATUS["size"], str(e)
    if isinstance(e, FileError):
        return EXIT_STATUS["file"], str(e)
    if isinstance(e, OSError):
        return EXIT_STATUS["file"], str(os_error(e, "access"))
    raise e


def main(argv: list[str] | None = None) -> int:
    """``shadecmp``: run one subcommand; return its exit status. shadecmp's own warnings
    are one line each (``shadecmp: warning: ...``)."""
    import warnings

    python_show = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if text.startswith("shadecmp: "):
            print(f"shadecmp: warning: {text[len('shadecmp: '):]}", file=file or sys.stderr)
        else:
            python_show(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.showwarning = show
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        if getattr(args, "samples", 1) < 1:
            raise UsageError(f"--samples must be >= 1 (got {args.samples})")
        return args.func(args)
    except KeyboardInterrupt:
        print("shadecmp: interrupted", file=sys.stderr)
        return EXIT_STATUS["interrupted"]
    except Exception as e:  # noqa: BLE001  (ours become one line; anything else is re-raised by _status)
        code, message = _status(e)
        if getattr(args, "json", None) is True:        # diff --json: the result as JSON, also on failure
            from .regression.diff import STATUS

            print(json.dumps({"result": STATUS.get(code, "ERROR"), "exit_code": code, "error": message}, indent=1))
        print(f"shadecmp: error: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
