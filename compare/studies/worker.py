"""The worker side of a study: what runs one task, in a Dask worker or in this process.

This module imports nothing of shadecmp at its top: a Dask worker imports it (to run
:func:`execute`) before :func:`ensure_variant` has chosen the process's Mitsuba variant,
which Dr.Jit fixes when :mod:`localmodel` is first imported.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

from ..doctor import cpu_count

__all__ = ["VARIANTS", "default_workers", "ensure_variant", "execute", "resolve_variant", "stuck_tasks",
           "worker_plugin"]

VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb", "auto")


def ensure_variant(variant: str) -> str:
    """Select ``variant`` in this process before Dr.Jit is imported (``$SHADECMP_VARIANT``,
    read by :mod:`localmodel._platform`); fail clearly when the process already runs another."""
    if "localmodel._platform" not in sys.modules:
        os.environ["SHADECMP_VARIANT"] = variant
    from localmodel import _platform

    if _platform.VARIANT != variant:
        raise RuntimeError(f"this process already runs the Mitsuba variant {_platform.VARIANT} but the study asks "
                           f"for {variant}: start it (or its Dask workers) with SHADECMP_VARIANT={variant}")
    return variant


def _worker_info() -> dict:
    from localmodel._platform import VARIANT, dr

    address = None
    try:
        from distributed import get_worker

        address = get_worker().address
    except (ImportError, ValueError):
        pass
    from ..timing import cpu_count, cpu_name     # localmodel (and so the variant) is set up by now

    return {"host": socket.gethostname(), "hardware": f"{cpu_name()}, {cpu_count()} cores", "pid": os.getpid(),
            "worker": address, "variant": VARIANT, "threads": dr.thread_count()}


def _trace(path: str | None, event: str, payload: dict, **extra) -> None:
    """Append one JSON line to ``path`` (a file every worker can write): a debugging and
    testing aid that records each task's start and end, with the process that ran it."""
    if not path:
        return
    line = json.dumps({"event": event, "key": payload["key"], "kind": payload["kind"], "tier": payload.get("tier"),
                       "mode": payload.get("mode"), "level": payload.get("level"), "pid": os.getpid(),
                       "host": socket.gethostname(), "time": time.time(), **extra})
    with open(path, "a") as f:
        f.write(line + "\n")


def _build_scene(recipe: dict, level):
    import localmodel as lm

    from ..analysis import with_level

    if recipe.get("file"):                      # its own physical truth: the file, then the document
        scene = lm.load_scene(recipe["file"], **recipe["parameters"]).edited(recipe["document"])
    elif recipe["builtin"]:
        scene = lm.load_scene(recipe["builtin"]).edited(recipe["document"], **recipe["parameters"])
    else:
        scene = lm.load_scene(recipe["document"], **recipe["parameters"])
    return with_level(scene, level) if level is not None else scene


def execute(payload: dict, *deps, cache_dir=None, trace: str | None = None) -> dict:
    """Run one task (in a Dask worker or in this process); returns its result.

    ``deps``: the results of the reference tasks it uses. ``cache_dir``: the reference
    cache (None: the worker's default, ``$SHADECMP_CACHE``; False: none).
    """
    _trace(trace, "start", payload)
    ensure_variant(payload["variant"])
    from localmodel import lod
    from localmodel._files import content_key, plain
    from reference.cache import versions as _versions

    from ..analysis import evaluate_modes, model_error
    from ..timing import opengl_status
    from .plan import FORMAT, scene_content

    out = {"kind": payload["kind"], "key": payload["key"],
           "versions": {**_versions(), "simplifier": lod.simplifier_version(), "study_format": FORMAT},
           "run": _worker_info()}
    if payload["kind"] == "model_error":
        exact, physical = deps[0]["reference"], deps[1]["reference"]
        out["result"] = plain(model_error(exact, physical, payload["clamped"]))
    else:
        scene = _build_scene(payload["recipe"], payload["level"])
        out["scene_hash"] = content_key(scene_content(scene))
        if out["scene_hash"] != payload["scene_hash"]:
            raise RuntimeError(f"this worker built a different scene than the client (hash {out['scene_hash'][:12]} "
                               f"vs {payload['scene_hash'][:12]}): are its shadecmp and its mesh files the same?")
        if payload["kind"] == "reference":
            import reference

            q = payload["quality"]
            ref = reference.render(scene, payload["tier"], spp=q.get("spp"), stderr=q.get("stderr"),
                                   seed=q.get("seed", 0), samples=payload["samples"],
                                   max_spp=q.get("max_spp", reference.DEFAULT_MAX_SPP), min_spp=q.get("min_spp", 16),
                                   cache=cache_dir is not False, cache_dir=cache_dir or None, progress=False)
            out["reference"] = ref
        else:
            ref = deps[0]["reference"]
            rows, _ = evaluate_modes(scene, ref, [payload["mode"]], precision=payload["precision"],
                                     samples=payload["samples"], runs=payload["runs"], flip=payload["flip"],
                                     opengl=payload.get("opengl", False) and opengl_status()[0])
            out["result"] = plain(rows[0])
    _trace(trace, "end", payload)
    return out


def given(result: dict) -> dict:
    """A finished reference loaded from the results folder, as a task result (its data
    lives in the task graph, so Dask can restore it if the worker holding it dies)."""
    return result


def stuck_tasks(keys, dask_worker=None) -> dict:
    """Of the Dask ``keys``, those this worker holds that will never run, each with
    ``(dependency key, its error)``: they wait for a dependency this worker gave up
    fetching from another one (it did not deserialize here, for instance).

    Dask marks such a dependency ``error`` on this worker alone. The scheduler keeps it in
    memory on the other worker and the task as processing here, so nothing runs it again
    (dask/distributed#4439). Run by ``client.run``, which passes ``dask_worker``."""
    out = {}
    for key in keys:
        ts = dask_worker.state.tasks.get(key)
        if ts is None or ts.state != "waiting":
            continue
        for dep in ts.dependencies:
            if dep.state == "error":
                out[key] = (dep.key, dep.exception_text or "")
                break
    return out


def _cuda_available_local() -> bool:
    """Whether this machine has a CUDA device Dr.Jit can use (asked in a fresh Python, so
    that this process's own variant is not fixed by the question)."""
    code = "import drjit; print(int(bool(drjit.has_backend(drjit.JitBackend.CUDA))))"
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0 and r.stdout.strip().endswith("1")


def resolve_variant(requested: str = "llvm_ad_rgb", client=None) -> tuple[str, str]:
    """The Mitsuba variant a study runs, and why.

    ``"llvm_ad_rgb"``: always (the CPU backend). ``"cuda_ad_rgb"``: when every worker (or,
    without a ``client``, this machine) has a CUDA device, else ``"llvm_ad_rgb"`` with the
    reason. ``"auto"``: ``cuda_ad_rgb`` where available, else ``llvm_ad_rgb``.
    """
    from .description import StudyError

    if requested not in VARIANTS:
        raise StudyError("--variant", "", f"must be one of {', '.join(VARIANTS)} (got {requested!r})")
    if requested == "llvm_ad_rgb":
        return "llvm_ad_rgb", "the CPU backend, as asked"
    if client is not None:
        answers = client.run(_cuda_available_local)
        ok = bool(answers) and all(answers.values())
        where = "on every worker" if ok else f"on {sum(not v for v in answers.values())} of {len(answers)} workers"
    else:
        ok, where = _cuda_available_local(), "on this machine"
    if ok:
        return "cuda_ad_rgb", f"{'as asked' if requested == 'cuda_ad_rgb' else 'auto'}: a CUDA device {where}"
    return "llvm_ad_rgb", f"{requested} asked for, but no CUDA device {where}: the CPU backend instead"


def default_workers() -> int:
    """Worker processes for a LocalCluster on this machine: one per core, at most one per
    2 GiB of available memory, at least one."""
    cores = cpu_count()                 # compare.doctor's: the standard library only, no variant fixed
    try:
        import psutil

        mem = psutil.virtual_memory().available
    except ImportError:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    return max(1, min(cores, int(mem // (2 << 30))))


def worker_plugin(variant: str, threads: int | None):
    from distributed.diagnostics.plugin import WorkerPlugin

    class StudyWorkerPlugin(WorkerPlugin):
        """Sets the study's Mitsuba variant once per worker process (before Dr.Jit is
        imported there) and, on a LocalCluster, shares the cores between workers."""

        name = "shadecmp-study"
        idempotent = False

        def __init__(self, variant, threads):
            self.variant, self.threads = variant, threads

        def setup(self, worker):
            ensure_variant(self.variant)
            if self.threads:
                from localmodel._platform import dr

                dr.set_thread_count(self.threads)

    return StudyWorkerPlugin(variant, threads)


