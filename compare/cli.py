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

import json
import os
import shlex
import sys
import time

from .arguments import build_parser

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
    from .report import drawing

    drawing.start()          # the figures' server imports matplotlib on another core meanwhile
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
    drawing.ready()          # its imports done, it sits idle: nothing of it runs beside a timed section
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

COMMANDS = {
    "render": cmd_render,
    "reference": cmd_reference,
    "report": cmd_report,
    "diff": cmd_diff,
    "doctor": cmd_doctor,
    "study": cmd_study,
    "stability": cmd_stability,
    "scenes": cmd_scenes,
    "cache": cmd_cache,
    "approve": cmd_approve,
}
"""Each subcommand's function: ``COMMANDS[args.command](args)`` returns its exit status."""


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
    args = build_parser({a for a in argv[:1] if not a.startswith("-")}).parse_args(argv)
    args.argv = argv
    try:
        if getattr(args, "samples", 1) < 1:
            raise UsageError(f"--samples must be >= 1 (got {args.samples})")
        return COMMANDS[args.command](args)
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
