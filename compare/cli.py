"""The ``shadecmp`` command line.

    shadecmp render SCENE [--mode flat|gouraud|phong] [-o out.png|out.exr] [--set name=value ...]
    shadecmp reference SCENE [--tier exact|physical] [--stderr E | --spp N] [-o ref.exr]
    shadecmp report [SCENE ...] [-o DIR] [--tier exact,physical] [--modes ...] [--tessellation ...]
                    [--sweep name=start:stop:step ...] [--quick]
    shadecmp diff TEST REF [--metric M] [--fail T] [--failpercent P] [--warn T] [--warnpercent P]
                  [--hardfail T] [--variance REF_VAR] [-o diff.png] [--json]
    shadecmp study STUDY.toml [-o DIR] [--scheduler ADDRESS] [--workers N] [--variant llvm_ad_rgb|cuda_ad_rgb|auto]
    shadecmp stability [SCENE] [--json PATH] [--case NAME ...] [--no-heavy] [--markdown]
    shadecmp scenes

Errors in the user's input (a bad scene, a bad ``--set``, an unwritable output) print one
line and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


class UsageError(Exception):
    """A command-line mistake: printed as one line, exit status 2."""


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


def _check_output(path: str) -> None:
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".png", ".exr"):
        raise UsageError(f"-o {path}: output must end in .png (sRGB, 8-bit) or .exr (linear float)")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"-o {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"-o {path}: folder {folder} is not writable")


def cmd_render(args) -> int:
    import localmodel
    from localmodel.imageio import write_image

    out = args.output or f"{os.path.splitext(os.path.basename(args.scene))[0]}-{args.mode}.png"
    _check_output(out)
    scene = localmodel.load_scene(args.scene, **_parse_sets(args.set))
    t0 = time.perf_counter()
    img = localmodel.render(scene, mode=args.mode, precision=args.precision, samples=args.samples)
    seconds = time.perf_counter() - t0
    write_image(out, img)
    print(f"{out}: {scene.name}, {args.mode}, {img.shape[1]}x{img.shape[0]}, "
          f"{args.precision}, {args.samples}x{args.samples} samples/pixel, {seconds:.2f} s")
    return 0


def _sidecar(path: str, suffix: str) -> str:
    return f"{os.path.splitext(path)[0]}.{suffix}"


def cmd_reference(args) -> int:
    import json

    import localmodel
    import reference
    from localmodel.imageio import write_image

    out = args.output or f"{os.path.splitext(os.path.basename(args.scene))[0]}-{args.tier}.exr"
    _check_output(out)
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
    written = [out]
    write_image(out, ref.image)
    if ref.variance is not None:
        var_path = _sidecar(out, "variance.exr")
        write_image(var_path, ref.variance)
        written.append(var_path)
    meta_path = _sidecar(out, "json")
    tmp = meta_path + ".part"
    with open(tmp, "w") as f:
        json.dump({"scene": scene.name, "source": scene.source, "parameters": dict(scene.parameters),
                   "cached": ref.cached, **ref.meta()}, f, indent=1, default=float)
    os.replace(tmp, meta_path)
    written.append(meta_path)
    quality = ""
    if ref.tier == "physical":
        quality = (f", {ref.spp} spp, standard error {ref.stderr['rms']:.3g} RMS, "
                   f"{ref.stderr['p99']:.3g} p99 over lit pixels")
    source = "from the cache" if ref.cached else f"{ref.seconds:.2f} s"
    print(f"{', '.join(written)}: {scene.name}, {ref.tier} ({ref.integrator}){quality}, {source}")
    for note in ref.notes:
        print(f"  note: {note}")
    return 0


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


def cmd_report(args) -> int:
    import localmodel
    from compare import study
    from compare.report import ReportSettings, report_scenes

    tiers = _csv(args.tier, "tier", ("exact", "physical"))
    if "exact" not in tiers:
        tiers.insert(0, "exact")       # the shading error's reference is always needed
    modes = _csv(args.modes, "modes", localmodel.MODES)
    levels = None
    if args.tessellation:
        levels = _csv(args.tessellation, "tessellation", conv=int)
        if any(n < 3 for n in levels):
            raise UsageError("--tessellation: levels must be >= 3")
    sweeps = []
    for text in args.sweep:
        try:
            sweeps.append(study.parse_sweep(text))
        except ValueError as e:
            raise UsageError(str(e)) from None
    if args.stderr is not None and not args.stderr > 0:
        raise UsageError(f"--stderr must be > 0 (got {args.stderr})")
    names = args.scenes or localmodel.builtin_scenes()
    overrides = _parse_sets(args.set)
    scenes = [localmodel.load_scene(n, **{k: v for k, v in overrides.items()}) for n in names]
    for name, _ in sweeps:
        for sc in scenes:
            if name not in sc.parameters:
                raise UsageError(f"--sweep {name}: scene {sc.name} has no parameter {name!r} "
                                 f"(it has: {', '.join(sc.parameters) or 'none'})")
    out = args.output or "reports"
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"-o {out}: exists and is not a folder")
    parent = os.path.dirname(os.path.abspath(out))
    if not os.access(parent if not os.path.isdir(out) else out, os.W_OK):
        raise UsageError(f"-o {out}: not writable")
    settings = ReportSettings(tiers=tiers, modes=modes, levels=levels, sweeps=sweeps, quick=args.quick,
                              stderr=args.stderr, max_spp=args.max_spp, samples=args.samples)
    t0 = time.perf_counter()
    page = report_scenes(scenes, out, settings)
    print(f"{page}: {len(scenes)} scene{'s' if len(scenes) > 1 else ''}, tiers {', '.join(tiers)}, "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


def cmd_scenes(args) -> int:
    import localmodel

    for name in localmodel.builtin_scenes():
        scene = localmodel.load_scene(name)
        params = ", ".join(f"{k}={v:g}" for k, v in scene.parameters.items())
        print(f"{name:20s} {scene.document.get('description', '')}" + (f"  [{params}]" if params else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shadecmp", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a scene with the local model (flat, Gouraud or Phong)")
    r.add_argument("scene", help="a TOML scene file or a built-in name (see `shadecmp scenes`)")
    r.add_argument("--mode", choices=("flat", "gouraud", "phong"), default="phong")
    r.add_argument("-o", "--output", help="out.png (sRGB 8-bit) or out.exr (linear); default SCENE-MODE.png")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene parameter, e.g. --set spin_angle=45 (repeatable)")
    r.add_argument("--precision", choices=("float32", "float64"), default="float32")
    r.add_argument("--samples", type=int, default=1, metavar="K",
                   help="KxK stratified samples per pixel, box filtered (default 1: pixel centres)")
    r.set_defaults(func=cmd_render)

    f = sub.add_parser("reference", help="render a reference: exact (local model on the true surface) "
                                         "or physical (Mitsuba path tracing)")
    f.add_argument("scene", help="a TOML scene file or a built-in name")
    f.add_argument("--tier", choices=("exact", "physical"), default="exact")
    f.add_argument("-o", "--output", help="ref.exr (linear; NaN where undefined) or ref.png; the variance "
                                          "goes to ref.variance.exr and the metadata to ref.json")
    f.add_argument("--stderr", type=float, metavar="E",
                   help="physical: render until the RMS over lit pixels of the per-pixel standard "
                        "error is at most E (linear RGB; default 0.005)")
    f.add_argument("--spp", type=int, metavar="N", help="physical: exactly N paths per sample ray")
    f.add_argument("--max-spp", type=int, default=1024, metavar="N", help="physical: hard cap (default 1024)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--samples", type=int, default=1, metavar="K", help="KxK sample rays per pixel (default 1)")
    f.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="set a scene parameter")
    f.add_argument("--no-cache", action="store_true", help="neither read nor write the reference cache")
    f.set_defaults(func=cmd_reference)

    q = sub.add_parser("report", help="compare flat, Gouraud and Phong against the references: an HTML report")
    q.add_argument("scenes", nargs="*", metavar="SCENE", help="TOML files or built-in names (default: every built-in)")
    q.add_argument("-o", "--output", metavar="DIR", help="output folder (default reports/); one sub-folder per scene")
    q.add_argument("--tier", default="exact,physical", help="references: exact, physical or both (default both)")
    q.add_argument("--modes", default="flat,gouraud,phong", help="shading modes (default all three)")
    q.add_argument("--tessellation", metavar="N,N,...", help="tessellation levels to sweep (default: log-spaced, "
                                                              "4…400 for spheres, 4…800 for tori)")
    q.add_argument("--sweep", action="append", default=[], metavar="NAME=START:STOP:STEP",
                   help="sweep a scene parameter, e.g. spin_angle=0:360:15 (repeatable)")
    q.add_argument("--quick", action="store_true", help="fewer tessellation levels")
    q.add_argument("--stderr", type=float, metavar="E", help="physical reference's standard error (default: a "
                                                             "quarter of the model error)")
    q.add_argument("--max-spp", type=int, default=1024, metavar="N", help="physical reference's spp cap")
    q.add_argument("--samples", type=int, default=1, metavar="K", help="KxK sample rays per pixel everywhere")
    q.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="set a scene parameter")
    q.set_defaults(func=cmd_report)

    from compare import diff, stability, studies
    diff.add_parser(sub)
    studies.add_parser(sub)
    stability.add_parser(sub)

    s = sub.add_parser("scenes", help="list the built-in scenes and their parameters")
    s.set_defaults(func=cmd_scenes)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from localmodel.errors import SceneError

    try:
        if getattr(args, "samples", 1) < 1:
            raise UsageError(f"--samples must be >= 1 (got {args.samples})")
        return args.func(args)
    except (SceneError, UsageError) as e:
        print(f"shadecmp: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shadecmp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
