"""Running a study's plan: in this process, or on Dask distributed (:func:`run_study`)."""

from __future__ import annotations

import os
import sys
import time
import urllib.request
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from localmodel._files import claim_folder, safe_name

from ..report import write_study
from ..timing import cpu_count
from . import results
from .description import Study, StudyError, load_study
from .plan import Plan, Task, plan_study
from .store import ResultStore
from . import worker
from .worker import default_workers, ensure_variant, execute, resolve_variant, worker_plugin

__all__ = ["Outcome", "run_study", "served_dashboard"]

STUCK_CHECK_S = 5.0
"""Seconds without a finished task after which a study on Dask asks its workers for tasks
that will never run (:func:`worker.stuck_tasks`), and again after as many more."""

@dataclass
class Outcome:
    records: dict = field(default_factory=dict)      # key → stored record
    reused: set = field(default_factory=set)
    computed: set = field(default_factory=set)
    failures: dict = field(default_factory=dict)     # key → [attempt errors]
    failed: dict = field(default_factory=dict)       # key → final error
    lost_workers: list = field(default_factory=list)
    interrupted: bool = False
    dashboard: str | None = None
    executor: str = ""
    workers: int = 0


def served_dashboard(client, timeout: float = 3.0) -> tuple[str | None, str]:
    """The address of the cluster's dashboard if its scheduler serves one (else None), and a
    note for the line that prints it ("" or why the page is only Dask's placeholder).

    A Dask scheduler always runs its HTTP server (``/health``, metrics) and reports its port
    as the ``dashboard`` service, also when it was started without a dashboard
    (``dashboard_address=None``, ``dask scheduler --no-dashboard``): the port alone says
    nothing. The page at the link does: 404 (or no answer within ``timeout`` seconds) without
    a dashboard, 200 with one, and with Dask's placeholder page (it asks for bokeh) when the
    scheduler lacks bokeh."""
    if not client.scheduler_info().get("services", {}).get("dashboard"):
        return None, ""
    try:
        link = client.dashboard_link
    except (KeyError, ValueError):      # a distributed.dashboard.link template it cannot fill
        return None, ""
    if not link or not link.startswith(("http://", "https://")):
        return None, ""
    try:
        with urllib.request.urlopen(link, timeout=timeout) as page:
            body = page.read(4096)
    except (OSError, ValueError):       # HTTPError (404: no dashboard), refused, timed out
        return None, ""
    if b"Dask needs bokeh" in body:
        return link, " (Dask's placeholder page: the scheduler needs bokeh for its dashboard)"
    return link, ""


def _check(task: Task, result: dict, versions: dict) -> str | None:
    """Why a worker's result cannot be stored under ``task.key`` (None: it can)."""
    theirs = {**result["versions"]}
    ours = {k: v for k, v in versions.items()}
    diff = [f"{k} {theirs.get(k)} (key: {ours[k]})" for k in ours if theirs.get(k) != ours[k]]
    if diff:
        return (f"worker {result['run'].get('worker') or result['run'].get('host')} runs other versions than the "
                f"study's key: {', '.join(diff)}")
    return None


def _error_text(exc) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) < 2000 else text[:2000] + "…"


class _Bar:
    def __init__(self, total, initial, desc, enabled):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="task", dynamic_ncols=True)

    def update(self, n=1, **post):
        if self.bar is not None:
            if post:
                self.bar.set_postfix(post, refresh=False)
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _serial(plan: Plan, todo: list, store: ResultStore, out: Outcome, given: dict, retries: int, cache_dir,
            trace, bar: _Bar) -> None:
    """Every task in this process, in plan order (no Dask)."""
    loaded = dict(given)       # key → result of a finished reference
    remaining = {}             # reference key → tasks still to run that use it
    for t in todo:
        for d in t.deps:
            remaining[d] = remaining.get(d, 0) + 1

    def release(task):
        for d in task.deps:
            remaining[d] -= 1
            if remaining[d] == 0:
                loaded.pop(d, None)

    for task in todo:
        if any(d in out.failed for d in task.deps):
            out.failed[task.key] = f"not run: its reference {next(d for d in task.deps if d in out.failed)[:12]} failed"
            release(task)
            bar.update(1, failed=len(out.failed))
            continue
        deps = []
        for d in task.deps:
            if d not in loaded:
                loaded[d] = store.load_reference(plan.tasks[d])
            deps.append(loaded[d])
        for attempt in range(1, retries + 2):
            try:
                res = execute(task.payload, *deps, cache_dir=cache_dir, trace=trace)
                why = _check(task, res, plan.versions)
                if why:
                    raise RuntimeError(why)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001  (reported, then retried)
                out.failures.setdefault(task.key, []).append(_error_text(e))
                if attempt == retries + 1:
                    out.failed[task.key] = _error_text(e)
                continue
            out.records[task.key] = store.save(task, res, attempt)
            out.computed.add(task.key)
            if task.kind == "reference" and remaining.get(task.key):
                loaded[task.key] = res
            break
        release(task)
        bar.update(1, **({"failed": len(out.failed)} if out.failed else {}))



def _stuck(client, dkeys: list) -> dict:
    """Dask key → ``(worker address, dependency key, error)`` for each of ``dkeys`` that
    its worker will never run (:func:`worker.stuck_tasks`); {} when the workers cannot be
    asked now (they are asked again at the next check)."""
    if not dkeys:
        return {}
    try:
        answers = client.run(worker.stuck_tasks, dkeys)
    except Exception:  # noqa: BLE001  (a worker gone or busy: the next check asks again)
        return {}
    return {key: (address, dep, error) for address, stuck in answers.items() for key, (dep, error) in stuck.items()}


def _completed(ac, on_quiet: Callable[[], None]):
    """The futures of ``ac`` as they complete; ``on_quiet()`` is called each time none has
    completed for :data:`STUCK_CHECK_S` seconds."""
    quiet_since = time.monotonic()
    while not ac.is_empty():
        if ac.has_ready():
            yield next(ac)
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= STUCK_CHECK_S:
            on_quiet()
            quiet_since = time.monotonic()
        else:
            time.sleep(0.02)


def _dask(plan: Plan, todo: list, store: ResultStore, out: Outcome, given: dict, retries: int, cache_dir, trace,
          bar: _Bar, client) -> None:
    """Every task on a Dask cluster: references first, each evaluation submitted when its
    references are there; results gathered as they complete and stored by the client. An
    attempt that its worker will never run (a reference that could not reach it) is given
    up and reported after :data:`STUCK_CHECK_S` quiet seconds: a study finishes or fails,
    it does not wait for ever."""
    from distributed import as_completed

    token = os.urandom(4).hex()
    t_start = time.time()
    remaining = {}            # reference key → number of unfinished tasks that use it
    for t in todo:
        for d in t.deps:
            remaining[d] = remaining.get(d, 0) + 1
    ref_futures = {}          # reference key → future holding its result
    dask_keys = {}            # Dask key → our key
    attempts = {}
    ac = as_completed()

    def submit(task):
        attempts[task.key] = attempts.get(task.key, 0) + 1
        dkey = f"{task.kind}-{task.key[:16]}-{token}-{attempts[task.key]}"
        dask_keys[dkey] = task.key
        fut = client.submit(execute, task.payload, *[ref_futures[d] for d in task.deps], cache_dir=cache_dir,
                            trace=trace, key=dkey, pure=False, retries=0)
        futures[fut.key] = (fut, task)
        ac.add(fut)

    futures = {}
    # references already finished in an earlier run, needed again
    for key, res in given.items():
        if remaining.get(key):
            fut = client.submit(worker.given, res, key=f"given-{key[:16]}-{token}", pure=False)
            ref_futures[key] = fut
    waiting = {}              # our key → task waiting for references
    for t in todo:
        if t.kind == "reference" or all(d in ref_futures for d in t.deps):
            submit(t)
        else:
            waiting[t.key] = t

    def finish(task):
        for d in task.deps:
            remaining[d] -= 1
            if remaining[d] == 0:
                ref_futures.pop(d, None)         # nothing else needs it: release it on the cluster

    def fail_dependents(ref_key):
        for k, t in list(waiting.items()):
            if ref_key in t.deps:
                del waiting[k]
                out.failed[k] = f"not run: its reference {ref_key[:12]} failed"
                finish(t)
                bar.update(1, failed=len(out.failed))

    def failed_attempt(task, err):
        out.failures.setdefault(task.key, []).append(err)
        if attempts[task.key] <= retries:
            submit(task)               # a new attempt, reported
        else:
            out.failed[task.key] = err
            finish(task)
            bar.update(1, failed=len(out.failed))
            if task.kind == "reference":
                fail_dependents(task.key)

    def give_up_stuck():
        """Cancel the attempts that will never run (their worker gave up fetching one of
        their references) and count each as a failed attempt: a new one if retries are
        left, else the task fails. Dask itself would leave them waiting for ever."""
        for dkey, (address, dep, error) in _stuck(client, list(futures)).items():
            fut, task = futures.pop(dkey)
            fut.cancel()                   # comes back from `ac` cancelled, and is skipped
            ref = dask_keys.get(dep, str(dep))
            failed_attempt(task, f"worker {address} could not fetch its reference {ref[:12]} from another worker "
                                 f"({error or 'no error text'}); Dask would have left the task waiting, so this "
                                 f"attempt was given up")

    for fut in _completed(ac, give_up_stuck):
        entry = futures.pop(fut.key, None)
        if entry is None:                  # an attempt given up by give_up_stuck
            continue
        task = entry[1]
        ok = False
        if fut.status == "finished":
            try:
                res = fut.result()
                why = _check(task, res, plan.versions)
                if why:
                    raise RuntimeError(why)
                out.records[task.key] = store.save(task, res, attempts[task.key])
                out.computed.add(task.key)
                ok = True
            except Exception as e:  # noqa: BLE001  (stored as a failed attempt)
                err = _error_text(e)
        else:
            try:
                exc = fut.exception()
            except Exception as e:  # noqa: BLE001  (a cancelled future)
                exc = e
            err = _error_text(exc)
        if ok:
            if task.kind == "reference":
                ref_futures[task.key] = fut
                for k, t in list(waiting.items()):
                    if all(d in ref_futures for d in t.deps):
                        del waiting[k]
                        submit(t)
                if not remaining.get(task.key):
                    ref_futures.pop(task.key, None)
            finish(task)
            bar.update(1, **({"failed": len(out.failed)} if out.failed else {}))
        else:
            failed_attempt(task, err)
        del fut, entry
    for k, t in waiting.items():              # cannot happen unless a dependency never ran
        out.failed[k] = "not run: its references were not available"
    ref_futures.clear()
    futures.clear()

    # workers that left while the study ran, and what they held
    try:
        events = client.get_events("all")
    except Exception:  # noqa: BLE001  (events are a report, not a requirement)
        events = ()
    for stamp, msg in events:
        if isinstance(msg, dict) and msg.get("action") == "remove-worker" and stamp >= t_start \
                and not msg.get("expected", False):
            def ours(keys):
                return sorted({dask_keys[k] for k in keys if k in dask_keys})

            out.lost_workers.append({"worker": msg.get("worker"), "time": stamp,
                                     "processing": ours(msg.get("processing-tasks", ())),
                                     "lost_results": ours(msg.get("lost-computed-tasks", ()))})


def run_study(study: Study | str | os.PathLike | Mapping, out: str | os.PathLike | None = None, *,
              workers: int | None = None, scheduler: str | None = None, client=None, variant: str = "llvm_ad_rgb",
              retries: int = 2, cache_dir: str | bool | None = None, trace: str | None = None,
              progress: bool | None = None, report: bool = True, command: str | None = None,
              dashboard_address: str | None = ":8787", log: Callable[[str], None] | None = print) -> dict:
    """Run a study and write its report and results table.

    Parameters
    ----------
    study
        A :class:`Study` or what :func:`load_study` takes.
    out
        The output folder (default ``reports/<study name>``): ``index.html``,
        ``results.csv``, ``results.json`` and ``tasks/`` (the finished tasks a restart reuses).
    workers
        Without ``scheduler`` or ``client``: the size of the ``LocalCluster`` started here
        (processes with one thread each; default :func:`default_workers`), or 0 to run in
        this process without Dask.
    scheduler
        The address of a running Dask scheduler (``"tcp://host:8786"``).
    client
        A ``distributed.Client`` to use as it is (it stays open).
    variant
        ``"llvm_ad_rgb"``, ``"cuda_ad_rgb"`` (when a CUDA device is available, else
        llvm with a note) or ``"auto"`` (:func:`resolve_variant`).
    retries
        How many times a task that raised is submitted again (each failure is reported).
        A task whose worker died is rescheduled by Dask itself.
    cache_dir
        The reference cache the workers use (None: their ``$SHADECMP_CACHE`` default; False:
        none). Give a folder every worker sees to share it.
    trace
        A file every worker can append to: one JSON line per task start and end.
    progress
        One progress bar for the study (default: when stderr is a terminal).

    Returns
    -------
    dict
        ``out``, ``page`` (the report or None), ``tasks`` (``total``, ``computed``,
        ``reused``, ``failed``, ``retried``), ``failures``, ``lost_workers``, ``variant``,
        ``rows`` (the results table as dicts) and ``seconds``.
    """
    t0 = time.perf_counter()
    log = log or (lambda s: None)
    if not isinstance(study, Study):
        study = load_study(study)
    if retries < 0:
        raise StudyError("--retries", "", f"must be >= 0 (got {retries})")
    if workers is not None and workers < 0:
        raise StudyError("--workers", "", f"must be >= 0 (got {workers})")
    if scheduler and client is not None:
        raise StudyError("--scheduler", "", "give a scheduler address or a client, not both")
    if workers is not None and (scheduler or client is not None):
        raise StudyError("--workers", "", "sizes a LocalCluster started here; with --scheduler the cluster "
                                          "has its own workers")
    out_dir = os.fspath(out) if out is not None else os.path.join("reports", safe_name(study.name, "study"))
    claim_folder(out_dir, "study")       # before anything runs: a folder of the user's is never written
    if progress is None:
        progress = sys.stderr.isatty()
    if trace:
        trace = os.path.abspath(trace)
    if isinstance(cache_dir, (str, os.PathLike)):
        cache_dir = os.path.abspath(os.fspath(cache_dir))

    outcome = Outcome()
    cluster = own_client = None
    try:
        # ---- Executor and variant ----
        serial = client is None and not scheduler and workers == 0
        if serial:
            used, why = resolve_variant(variant)
            try:
                ensure_variant(used)
            except RuntimeError as e:
                raise StudyError("--variant", "", f"{e} (or run with --workers >= 1)") from None
            outcome.executor, outcome.workers = "this process (no Dask)", 1
        else:
            import distributed

            if client is None and not scheduler:
                n = workers or default_workers()
                used, why = resolve_variant(variant)
                cores = cpu_count()
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   env={"SHADECMP_VARIANT": used},
                                                   dashboard_address=dashboard_address)
                own_client = client = distributed.Client(cluster)
                threads = max(1, cores // n)
                outcome.executor = f"Dask LocalCluster, {n} worker processes × 1 thread (Dr.Jit {threads} thread" \
                                   f"{'s' if threads > 1 else ''} each)"
            else:
                if scheduler:
                    try:
                        own_client = client = distributed.Client(scheduler, timeout="30s")
                    except (OSError, TimeoutError) as e:
                        raise StudyError("--scheduler", "", f"cannot connect to {scheduler} ({e})") from None
                used, why = resolve_variant(variant, client)
                threads = None
                outcome.executor = f"Dask cluster at {client.scheduler.address}"
            try:
                res = client.register_plugin(worker_plugin(used, threads))
            except Exception as e:  # noqa: BLE001  (a worker that cannot run the variant)
                raise StudyError("--variant", "", f"the workers cannot run {used}: {_error_text(e)}") from None
            bad = {w: r for w, r in (res or {}).items() if isinstance(r, dict) and r.get("status") != "OK"}
            if bad:
                w, r = next(iter(bad.items()))
                raise StudyError("--variant", "", f"worker {w} cannot run {used}: {r.get('exception') or r}")
            outcome.workers = len(client.scheduler_info().get("workers", {}))
            outcome.dashboard, note = served_dashboard(client)
            if outcome.dashboard:
                log(f"Dask dashboard: {outcome.dashboard}{note}")
        plan = plan_study(study, used)          # every scene validated before anything runs

        # ---- What is finished already ----
        store = ResultStore(os.path.join(out_dir, "tasks"))
        finished = {}
        for task in plan.tasks.values():
            rec = store.load(task)
            if rec is not None:
                finished[task.key] = rec
        given = {}            # finished references that unfinished tasks need: loaded, not recomputed
        for task in plan.tasks.values():
            if task.key not in finished:
                for d in task.deps:
                    if d in finished and d not in given:
                        res = store.load_reference(plan.tasks[d])
                        if res is None:
                            del finished[d]          # its arrays are damaged: render it again
                        else:
                            given[d] = res
        todo = [t for t in plan.tasks.values() if t.key not in finished]
        outcome.records.update(finished)
        outcome.reused.update(finished)
        log(f"{study.name}: {len(plan)} tasks, {len(outcome.reused)} finished before, {len(todo)} to run; "
            f"{outcome.executor}; variant {used} ({why})")

        # ---- Run ----
        bar = _Bar(len(plan), len(outcome.reused), study.name, progress)
        try:
            if serial:
                _serial(plan, todo, store, outcome, given, retries, cache_dir, trace, bar)
            else:
                _dask(plan, todo, store, outcome, given, retries, cache_dir, trace, bar, client)
        except KeyboardInterrupt:
            outcome.interrupted = True
            raise
        finally:
            bar.close()
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
        if outcome.interrupted:
            log(f"{study.name}: interrupted with {len(outcome.records)} tasks finished; run it again to continue")

    rows = results.rows(plan, outcome)
    retried = {k for k, v in outcome.failures.items() if k not in outcome.failed}
    for lw in outcome.lost_workers:
        retried |= set(lw["processing"]) | set(lw["lost_results"])
    summary = {"out": out_dir, "page": None, "variant": {"requested": variant, "used": used, "why": why},
               "executor": outcome.executor, "dashboard": outcome.dashboard,
               "tasks": {"total": len(plan), "computed": len(outcome.computed), "reused": len(outcome.reused),
                         "failed": len(outcome.failed), "retried": len(retried)},
               "failures": [{"key": k, "task": plan.tasks[k].title, "errors": v, "final": k in outcome.failed,
                             "error": outcome.failed.get(k)} for k, v in outcome.failures.items()]
                           + [{"key": k, "task": plan.tasks[k].title, "errors": [], "final": True, "error": v}
                              for k, v in outcome.failed.items() if k not in outcome.failures],
               "lost_workers": outcome.lost_workers, "rows": rows, "seconds": time.perf_counter() - t0}
    results.write_results(out_dir, plan, outcome, rows, summary, command)
    if report:
        summary["page"] = write_study(results.study_comparison(plan, outcome, rows, summary, command), out_dir)
    summary["seconds"] = time.perf_counter() - t0
    log(f"{summary['page'] or out_dir}: {summary['tasks']['computed']} computed, {summary['tasks']['reused']} reused, "
        f"{summary['tasks']['failed']} failed, {summary['tasks']['retried']} retried, {summary['seconds']:.1f} s")
    return summary


