"""compare.studies: study files, content-hashed tasks, Dask execution, restarts (`shadecmp study`).

Results are compared between runs on every column of results.csv except the measured times
(:data:`compare.studies.TIMING_FIELDS`) and where/when a task ran
(:data:`compare.studies.RUN_FIELDS`): those differ between any two runs of the same task.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from localmodel import lod

from compare.studies import worker
from compare.studies import RUN_FIELDS, TIMING_FIELDS, StudyError, load_study, plan_study, run_study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Two scenes over the seed's sphere at 48×48: a 2×2 grid against the exact tier, and one
# point with a low-spp physical reference (so the model error and the physical tier run).
SMALL = """
name = "small"
modes = ["flat", "gouraud", "phong"]
tessellation = [6, 12]
runs = 2
[reference]
spp = 16

[[scenes]]
scene = "seed-example-2"
label = "sphere"
edit = { "camera.width" = 48, "camera.height" = 48 }
grid = { shininess = [5, 60], spin_angle = "0:180:90" }

[[scenes]]
scene = "seed-example-2"
label = "sphere-physical"
tiers = ["exact", "physical"]
edit = { "camera.width" = 48, "camera.height" = 48 }
"""
SMALL_TASKS = 4 + 4 * 2 * 3 + 2 + 1 + 2 * 2 * 3     # references, evaluations; physical scene: refs, model, evals

# Heavier physical references (about a second each), so that a worker can be killed while
# it renders one.
HEAVY = """
name = "heavy"
modes = ["gouraud", "phong"]
metrics = ["de2000_mean"]
tiers = ["exact", "physical"]
tessellation = [6, 12]
runs = 2
[reference]
spp = 1024

[[scenes]]
scene = "seed-example-2"
edit = { "camera.width" = 128, "camera.height" = 128 }
grid = { spin_angle = [0, 90] }
"""


def write(path, text):
    path.write_text(text)
    return str(path)


def results(folder) -> dict:
    """results.csv as {key: row}, without the fields that differ between runs."""
    with open(os.path.join(folder, "results.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for r in rows:
        out[r["key"] + "/" + r["scene"]] = {k: v for k, v in r.items() if k not in TIMING_FIELDS + RUN_FIELDS}
    return out


def read(path) -> str:
    with open(path) as f:
        return f.read()


def trace_lines(path) -> list[dict]:
    if not os.path.exists(path):
        return []
    out = []
    with open(path) as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except ValueError:       # a line being written by another process right now
                pass
    return out


def started(path) -> list[str]:
    return [e["key"] for e in trace_lines(path) if e["event"] == "start"]


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    return write(tmp_path_factory.mktemp("study") / "small.toml", SMALL)


@pytest.fixture(scope="module")
def serial(tmp_path_factory, small_file):
    """The small study run in this process, without Dask: the baseline."""
    root = tmp_path_factory.mktemp("serial")
    summary = run_study(small_file, root / "out", workers=0, cache_dir=str(root / "cache"),
                        trace=str(root / "trace.jsonl"), progress=False, log=None)
    return summary, str(root / "out"), str(root / "trace.jsonl")


def _local_cluster():
    """A LocalCluster of 2 worker processes with one thread each and a client on it, closed at the end."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       env={"SHADECMP_VARIANT": "llvm_ad_rgb"})
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close(timeout=30)
        cluster.close(timeout=30)


@pytest.fixture(scope="module")
def dask_client():
    """The module's cluster, shared by the studies that leave its workers as they found them."""
    yield from _local_cluster()


@pytest.fixture
def own_dask_client():
    """A cluster for one test whose workers it breaks. (Restarting the shared one instead
    timed out once in CI: two nannies not back within Dask's 120 s.)"""
    yield from _local_cluster()


# ---- The study file ----------------------------------------------------------------------

def test_study_file_grids_ranges_targets_and_defaults(small_file):
    study = load_study(small_file)
    assert study.name == "small" and study.metrics == ("de2000_mean", "rmse") and study.thresholds == (1.0, 2.3)
    sphere, phys = study.scenes
    assert dict(sphere.grid) == {"shininess": (5, 60), "spin_angle": (0.0, 90.0)}     # stop excluded
    assert sphere.targets == {"shininess": "material", "spin_angle": "parameter"}
    assert sphere.tiers == ("exact",) and phys.tiers == ("exact", "physical") and sphere.levels == (6, 12)
    assert sphere.scene.camera.width == 48 and len(sphere.points()) == 4 and phys.points() == [{}]
    assert study.quality == {"seed": 0, "spp": 16}
    plan = plan_study(study)
    assert len(plan) == SMALL_TASKS
    kinds = [t.kind for t in plan.tasks.values()]
    assert kinds == sorted(kinds, key=["reference", "model_error", "evaluate"].index)   # references first


def test_grid_targets_set_parameters_materials_of_lit_objects_and_document_paths(tmp_path):
    study = load_study({"scenes": [{"scene": "seed-example-2", "edit": {"camera": {"width": 32, "height": 24}},
                                    "grid": {"shininess": [7], "spin_angle": [45], "lights[0].diffuse": [[0.1, 0.2, 0.3]],
                                             "ambient": [0.5]}}]})
    sc = study.scenes[0]
    assert (sc.scene.camera.width, sc.scene.camera.height) == (32, 24)       # TOML dotted keys are paths too
    assert sc.targets["lights[0].diffuse"] == "path" and sc.targets["ambient"] == "material"
    task = next(t for t in plan_study(study).tasks.values() if t.kind == "reference")
    scene = worker._build_scene(task.payload["recipe"], None)
    assert scene.parameters["spin_angle"] == 45.0
    assert scene.objects[0].material.shininess == 7.0 and scene.objects[0].material.ambient[:3] == (0.5, 0.5, 0.5)
    assert scene.objects[1].lit is False and scene.objects[1].material.shininess == 0.0   # the marker is untouched
    assert scene.lights[0].diffuse[:3] == (0.1, 0.2, 0.3)


@pytest.mark.parametrize("text, field, rule", [
    ('scenes = ["seed-example-2"]\nmode = ["phong"]', "mode", "did you mean 'modes'"),
    ('scenes = ["seed-example-2"]\nmodes = ["phong", "toon"]', "modes", "unknown 'toon'"),
    ('scenes = ["seed-example-2"]\ntiers = []', "tiers", "non-empty array"),
    ('scenes = ["seed-example-2"]\ntessellation = [2, 8]', "tessellation", "integers >= 3"),
    ('scenes = ["seed-example-2"]\nmetrics = ["psnr"]', "metrics", "must be an error"),
    ('scenes = ["seed-example-2"]\n[reference]\nspp = 16\nstderr = 0.01', "reference", "not both"),
    ('scenes = ["seed-example-2"]\n[reference]\nspp = 1', "reference.spp", "integer >= 2"),
    ('scenes = ["seed-example-2"]\n[grid]\nspin_angle = "0:360:0"', "grid.spin_angle", "start:stop:step"),
    ('scenes = ["seed-example-2"]\n[grid]\nspin_angle = [1, "a"]', "grid.spin_angle", "finite numbers"),
    ('scenes = ["seed-example-2"]\n[grid]\nspin = [1, 2]', "grid.spin", "is not a $parameter of scene"),
    ('[[scenes]]\nscene = "seed-example-3"', "scenes[0].scene", "did you mean 'seed-example-2'"),
    ('[[scenes]]\nscene = "seed-example-2"\nedit = { "objects[5].radius" = 2 }', "scenes[0].edit",
     "index out of range (the scene has 2)"),
    ('[[scenes]]\nscene = "seed-example-2"\nedit = { "camera.widht" = 2 }', "scenes[0].edit",
     "did you mean 'width'"),
    ('[[scenes]]\nscene = "seed-example-2"\nset = { spin_angel = 3 }', "scenes[0]", "did you mean 'spin_angle'"),
    ('scenes = ["seed-example-2", "seed-example-2"]', "scenes[1].label", "is used by another scene"),
    ('[[scenes]]\nscene = "cube.toml"\ntessellation = [8]', "scenes[0].tessellation",
     "scene cube has no lit sphere, torus, teapot or mesh"),
    ('[[scenes]]\nscene = "cube.toml"\ngrid = { shininess = [5, 500] }', "cube at shininess=500",
     "objects[0].material.shininess: must be in [0, 128]"),
    ('tessellation = [8]\n[[scenes]]\nscene = "seed-example-2"\ngrid = { slices = [4, 8] }', "scenes[0].grid.slices",
     "which the tessellation levels set too"),
    ('name = "x"', "scenes", "at least one scene"),
    ('scenes = ["seed-example-2"\n', "", "malformed TOML"),
])
def test_bad_study_says_file_field_and_rule(tmp_path, text, field, rule):
    write(tmp_path / "cube.toml", '[[objects]]\nshape = "cube"\n')      # scene paths: relative to the study
    path = write(tmp_path / "bad.toml", text)
    with pytest.raises(StudyError) as info:
        plan_study(load_study(path))
    e = info.value
    assert e.source == path and e.field == field and rule in str(e), str(e)
    assert "\n" not in str(e) and str(e).startswith(f"{path}: ")


def test_a_grid_point_that_breaks_a_scene_rule_fails_before_anything_runs(tmp_path):
    path = write(tmp_path / "s.toml", '[[scenes]]\nscene = "seed-example-2"\ngrid = { shininess = [5, 500] }')
    with pytest.raises(StudyError, match=r"seed-example-2 at shininess=500: .*shininess: must be in \[0, 128\]"):
        run_study(path, tmp_path / "out", workers=0, progress=False, log=None)
    assert not os.path.exists(tmp_path / "out" / "tasks") or not os.listdir(tmp_path / "out" / "tasks")


def test_task_keys_cover_every_setting_and_only_those(tmp_path):
    def keys(text, variant="llvm_ad_rgb"):
        plan = plan_study(load_study(write(tmp_path / "k.toml", text)), variant)
        return {(t.kind, t.entries[0]["tier"], t.entries[0].get("mode"), t.entries[0].get("level")): t.key
                for t in plan.tasks.values()}

    base = ('tiers = ["exact", "physical"]\ntessellation = [6]\nmodes = ["phong"]\n[reference]\nspp = 16\n'
            '[[scenes]]\nscene = "seed-example-2"\nedit = { "camera.width" = 32, "camera.height" = 32 }\n')
    k0 = keys(base)
    assert keys(base) == k0                                         # deterministic
    spp = keys(base.replace("spp = 16", "spp = 32"))
    assert spp[("reference", "exact", None, None)] == k0[("reference", "exact", None, None)]   # exact has no spp
    assert spp[("reference", "physical", None, None)] != k0[("reference", "physical", None, None)]
    assert spp[("evaluate", "physical", "phong", 6)] != k0[("evaluate", "physical", "phong", 6)]
    assert spp[("evaluate", "exact", "phong", 6)] == k0[("evaluate", "exact", "phong", 6)]
    lvl = keys(base.replace("[6]", "[7]"))
    assert lvl[("reference", "exact", None, None)] == k0[("reference", "exact", None, None)]   # one per level
    assert lvl[("evaluate", "exact", "phong", 7)] != k0[("evaluate", "exact", "phong", 6)]
    assert keys(base, "cuda_ad_rgb")[("reference", "exact", None, None)] != k0[("reference", "exact", None, None)]
    # another mesh simplifier could draw other levels: its name and version are in every key
    with pytest.MonkeyPatch.context() as mp:
        others = [s for s in lod.available_simplifiers() if s != lod.simplifier()]
        if others:
            mp.setenv("SHADECMP_SIMPLIFIER", others[0])
            assert keys(base)[("evaluate", "exact", "phong", 6)] != k0[("evaluate", "exact", "phong", 6)]
    assert keys(base.replace('modes = ["phong"]', 'modes = ["phong"]\nruns = 3'))[("evaluate", "exact", "phong", 6)] \
        != k0[("evaluate", "exact", "phong", 6)]
    assert keys(base.replace("width\" = 32", "width\" = 33"))[("reference", "exact", None, None)] \
        != k0[("reference", "exact", None, None)]
    # the same content read from another place keeps its keys: the file's location is not content
    other = tmp_path / "elsewhere"
    other.mkdir()
    moved = plan_study(load_study(write(other / "k.toml", base)))
    assert {t.key for t in moved.tasks.values()} == set(k0.values())


# ---- Execution ---------------------------------------------------------------------------

def test_serial_run_writes_results_sidecar_report_and_task_files(serial):
    summary, out, trace = serial
    assert summary["tasks"] == {"total": SMALL_TASKS, "computed": SMALL_TASKS, "reused": 0, "failed": 0,
                                "retried": 0}
    assert len(set(started(trace))) == len(started(trace)) == SMALL_TASKS      # each task ran once
    rows = results(out)
    assert len(rows) == 4 * 2 * 3 + 1 + 2 * 2 * 3
    assert all(r["status"] == "done" for r in rows.values())
    # every evaluation against the exact tier, recomputed here: the scene at its grid point and
    # level, localmodel.render, the exact reference, the compared pixels (fully covered in
    # both, one object) and ΔE00 and RMSE by hand
    evaluations = [r for r in rows.values() if r["kind"] == "evaluate" and r["scene"] == "sphere"]
    assert len(evaluations) == 4 * 2 * 3
    for r in evaluations:
        assert (r["scene_name"], r["tier"]) == ("seed-example-2", "exact")
        expected = independent_errors(float(r["param:shininess"]), float(r["param:spin_angle"]), int(r["level"]),
                                      r["mode"])
        assert int(r["pixels"]) == expected["pixels"]
        assert float(r["de2000_mean"]) == pytest.approx(expected["de2000_mean"], rel=1e-6), r["key"]
        assert float(r["rmse"]) == pytest.approx(expected["rmse"], rel=1e-6), r["key"]
    model = [r for r in rows.values() if r["kind"] == "model_error"]
    assert len(model) == 1 and float(model[0]["rmse"]) > 0.1         # the seed's light: no 1/d² in OpenGL
    meta = json.loads(read(os.path.join(out, "results.json")))
    assert meta["variant"]["used"] == "llvm_ad_rgb" and meta["versions"]["variant"] == "llvm_ad_rgb"
    assert meta["versions"]["mitsuba"] and meta["versions"]["dask"] and meta["study"]["scenes"][0]["grid"]
    assert len(meta["references"]) == 6 and {r["tier"] for r in meta["references"]} == {"exact", "physical"}
    files = os.listdir(os.path.join(out, "tasks"))
    assert len([f for f in files if f.endswith(".json")]) == SMALL_TASKS
    assert len([f for f in files if f.endswith(".entry")]) == 6 and not [f for f in files if f.startswith(".tmp")]
    page = read(os.path.join(out, "index.html"))
    for text in ("Pareto front", "against shininess", "against spin_angle", "against tessellation",
                 "model error", "llvm_ad_rgb"):
        assert text in page, text
    assert os.path.exists(os.path.join(out, "time-sphere-0.png"))


def independent_errors(shininess, spin_angle, level, mode):
    """ΔE00 mean, RMSE and the compared pixel count of one evaluation of the SMALL study's
    first scene, computed without compare.metrics or compare.study."""
    import numpy as np

    import localmodel as lm
    import reference
    from colour_by_hand import de2000_by_hand

    scene = lm.load_scene("seed-example-2", spin_angle=spin_angle, slices=level, stacks=level)
    doc = scene.document
    doc["camera"]["width"] = doc["camera"]["height"] = 48
    doc["objects"][0]["material"]["shininess"] = shininess                     # the lit sphere; 1 is the marker
    scene = scene.edited(doc)
    image = lm.render(scene, mode)
    ref = reference.render(scene, "exact")
    vis = lm.visibility(scene)
    mask = ((vis.coverage == 1) & (ref.coverage == 1) & (vis.objects == ref.objects) & (vis.objects >= 0)
            & np.isfinite(ref.image).all(axis=2))
    d = image[mask] - ref.image[mask]
    return {"pixels": int(mask.sum()), "rmse": float(np.sqrt(np.mean(d * d))),
            "de2000_mean": float(np.mean(de2000_by_hand(image[mask], ref.image[mask])))}


def test_the_dashboard_address_is_printed_only_when_the_scheduler_serves_one(serial, small_file, tmp_path):
    # a scheduler without a dashboard still reports its HTTP server's port as "dashboard";
    # with every task finished before, the study needs no worker: only the set-up runs
    distributed = pytest.importorskip("distributed")
    import importlib.util
    import urllib.request

    from compare.studies.execute import served_dashboard

    _, serial_out, _ = serial
    # Without a dashboard, in a fresh interpreter: once any scheduler of a process has served
    # Dask's dashboard, its pages are registered for the process, and every later scheduler
    # there answers /status too (Dask's own state, which a test run in random order shares).
    out = tmp_path / "out0"
    shutil.copytree(serial_out, out)
    probe = textwrap.dedent(f"""
        import json, urllib.error, urllib.request
        import distributed
        from compare.studies.execute import run_study
        cluster = distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                                           dashboard_address=None)
        try:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{{cluster.scheduler.http_server.port}}/status", timeout=5)
                code = 200
            except urllib.error.HTTPError as e:
                code = e.code
            lines = []
            summary = run_study({str(small_file)!r}, {str(out)!r}, scheduler=cluster.scheduler_address,
                                cache_dir=False, progress=False, report=False, log=lines.append)
            print(json.dumps({{"code": code, "reused": summary["tasks"]["reused"], "dashboard": summary["dashboard"],
                              "shown": [x for x in lines if x.startswith("Dask dashboard")]}}))
        finally:
            cluster.close()
    """)
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    fresh = json.loads(p.stdout.strip().splitlines()[-1])
    assert fresh["code"] == 404                                    # the port answers, /status does not
    assert fresh["reused"] == SMALL_TASKS and fresh["shown"] == [] and fresh["dashboard"] is None
    cluster = distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                                       dashboard_address="127.0.0.1:0")
    try:
        port = cluster.scheduler.http_server.port
        out = tmp_path / "out1"
        shutil.copytree(serial_out, out)
        lines = []
        summary = run_study(small_file, out, scheduler=cluster.scheduler_address, cache_dir=False,
                            progress=False, report=False, log=lines.append)
        assert summary["tasks"]["reused"] == SMALL_TASKS
        shown = [line for line in lines if line.startswith("Dask dashboard")]
        link = f"http://127.0.0.1:{port}/status"
        assert urllib.request.urlopen(link, timeout=5).status == 200
        placeholder = importlib.util.find_spec("bokeh") is None     # Dask's page asking for bokeh
        assert shown == [f"Dask dashboard: {link}"
                         + (" (Dask's placeholder page: the scheduler needs bokeh for its dashboard)"
                            if placeholder else "")]
        assert summary["dashboard"] == link
        with distributed.Client(cluster.scheduler_address) as client:
            assert served_dashboard(client)[0] == link
    finally:
        cluster.close()


@pytest.mark.slow
def test_local_cluster_with_2_workers_gives_the_serial_results(serial, small_file, tmp_path, capsys):
    _, serial_out, _ = serial
    trace = str(tmp_path / "trace.jsonl")
    summary = run_study(small_file, tmp_path / "out", workers=2, cache_dir=str(tmp_path / "cache"), trace=trace,
                        progress=True, dashboard_address=":0")
    captured = capsys.readouterr()
    assert "Dask dashboard: http://" in captured.out                          # printed when a cluster is used
    assert f"{SMALL_TASKS}/{SMALL_TASKS}" in captured.err                     # one bar: tasks done / total
    assert summary["tasks"]["computed"] == SMALL_TASKS and summary["tasks"]["failed"] == 0
    assert "LocalCluster, 2 worker processes" in summary["executor"]
    pids = {e["pid"] for e in trace_lines(trace)}
    assert len(pids) == 2 and os.getpid() not in pids                      # both workers ran tasks, not this one
    assert results(tmp_path / "out") == results(serial_out)                  # identical, timing aside


@pytest.mark.slow
def test_a_worker_killed_mid_study_is_replaced_and_the_study_completes_identically(dask_client, tmp_path):
    path = write(tmp_path / "heavy.toml", HEAVY)
    base = run_study(path, tmp_path / "serial", workers=0, cache_dir=False, progress=False, log=None, report=False)
    trace = str(tmp_path / "trace.jsonl")
    killed = {}

    def killer():
        # wait until a physical reference has been running on a worker for 0.1 s, then kill that process
        # (128² rays × 1024 paths: about a second on a warm worker, so that it is seen running)
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            lines = trace_lines(trace)
            ended = {(e["key"], e["pid"]) for e in lines if e["event"] == "end"}
            for e in lines:
                if (e["event"] == "start" and e["kind"] == "reference" and e["tier"] == "physical"
                        and (e["key"], e["pid"]) not in ended and time.time() - e["time"] > 0.1):
                    os.kill(e["pid"], signal.SIGKILL)
                    killed.update(key=e["key"], pid=e["pid"])
                    return
            time.sleep(0.05)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    summary = run_study(path, tmp_path / "dask", client=dask_client, cache_dir=False, trace=trace, progress=False,
                        log=None)
    thread.join(timeout=5)
    assert killed, "no physical reference was seen running"
    runs = [e for e in trace_lines(trace) if e["key"] == killed["key"]]
    assert [e["event"] for e in runs].count("start") >= 2                    # it ran again...
    assert any(e["event"] == "end" and e["pid"] != killed["pid"] for e in runs)   # ...elsewhere, to the end
    assert summary["tasks"]["failed"] == 0 and summary["tasks"]["computed"] == base["tasks"]["total"]
    lost = summary["lost_workers"]
    assert len(lost) == 1 and killed["key"] in lost[0]["processing"]        # and the report says so
    assert summary["tasks"]["retried"] >= 1
    assert "Lost workers" in read(tmp_path / "dask" / "index.html")
    assert results(tmp_path / "dask") == results(tmp_path / "serial")


def _refuse_references(times: int) -> None:
    """On a worker: the next ``times`` References that reach it fail to unpickle (an
    ImportError, as when its import of reference failed), then they are read again."""
    from reference import Reference

    left = [times]

    def refuse(self, state):
        left[0] -= 1
        if left[0] <= 0:
            del Reference.__setstate__
        raise ImportError("this worker cannot read a Reference (the test's doing)")

    Reference.__setstate__ = refuse


@pytest.mark.slow
@pytest.mark.parametrize("refused", [1, 100])
def test_a_task_whose_reference_cannot_reach_its_worker_is_given_up_not_waited_for(own_dask_client, tmp_path,
                                                                                 monkeypatch, refused):
    """Worker b cannot unpickle the reference worker a rendered: once (a later attempt
    runs), or always (the evaluation fails). Dask would leave the evaluation waiting on b
    for ever (dask/distributed#4439); the study gives each such attempt up and reports it.
    (After a failed read Dask puts the connection back without its reply, so the fetch
    after it may fail too: the once-refused case may take two of its three attempts.)"""
    import dask

    from compare.studies import execute as study_execute

    dask_client = own_dask_client   # fresh workers, none left half-read for a later test: the cluster ends here

    monkeypatch.setattr(study_execute, "STUCK_CHECK_S", 0.5)
    path = write(tmp_path / "one.toml", 'modes = ["phong"]\ntessellation = [6]\nruns = 1\n[[scenes]]\n'
                                        'scene = "seed-example-2"\nedit = { "camera.width" = 24, "camera.height" = 24 }\n')
    a, b = sorted(dask_client.scheduler_info()["workers"])

    def place(key):
        return [a] if str(key).startswith(("reference", "given")) else [b]

    dask_client.run(_refuse_references, refused, workers=[b])
    with dask.annotate(workers=place, allow_other_workers=False):
        summary = run_study(path, tmp_path / "out", client=dask_client, retries=2, cache_dir=False, progress=False,
                            log=None)
    (ev,) = [f for f in summary["failures"] if f["task"].startswith("evaluate")]
    assert "cannot read a Reference" in ev["errors"][0], ev
    assert all(f"worker {b} could not fetch its reference" in e and "given up" in e for e in ev["errors"]), ev
    if refused == 1:
        assert summary["tasks"] == {"total": 2, "computed": 2, "reused": 0, "failed": 0, "retried": 1}
        assert 1 <= len(ev["errors"]) <= 2 and not ev["final"]
    else:
        assert summary["tasks"] == {"total": 2, "computed": 1, "reused": 0, "failed": 1, "retried": 0}
        assert len(ev["errors"]) == 3 and ev["final"]
        assert "Failures" in read(tmp_path / "out" / "index.html")


@pytest.mark.slow
def test_a_task_that_keeps_failing_is_retried_reported_and_run_again_next_time(dask_client, tmp_path):
    # A mesh the study was planned with, gone before the workers read it: the reference task raises.
    mesh = tmp_path / "tri.obj"
    mesh.write_text("v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n")
    write(tmp_path / "tri.toml", '[camera]\nwidth = 24\nheight = 16\neye = [0.0, 0.0, 3.0]\n'
                                 '[[lights]]\nposition = [0.0, 0.0, 1.0, 0.0]\n'
                                 '[[objects]]\nshape = "mesh"\npath = "tri.obj"\nreference = "tri.obj"\n')
    path = write(tmp_path / "one.toml", 'modes = ["phong"]\nruns = 1\n[[scenes]]\nscene = "tri.toml"\n')
    study = load_study(path)
    mesh.rename(tmp_path / "elsewhere.obj")
    trace = str(tmp_path / "trace.jsonl")
    summary = run_study(study, tmp_path / "out", client=dask_client, retries=2, cache_dir=str(tmp_path / "cache"),
                        trace=trace, progress=False, log=None)
    assert summary["tasks"] == {"total": 2, "computed": 0, "reused": 0, "failed": 2, "retried": 0}
    ref = next(f for f in summary["failures"] if f["task"].startswith("reference"))
    assert len(ref["errors"]) == 3 and ref["final"] and "tri.obj" in ref["errors"][-1]
    assert started(trace).count(ref["key"]) == 3                             # 1 + 2 retries, on the workers
    ev = next(f for f in summary["failures"] if f["task"].startswith("evaluate"))
    assert "not run: its reference" in ev["error"]
    rows = results(tmp_path / "out")
    assert [r["status"] for r in rows.values()] == ["failed"]
    assert "Failures" in read(tmp_path / "out" / "index.html")
    # fixed: the next run computes exactly what failed
    (tmp_path / "elsewhere.obj").rename(mesh)
    again = run_study(path, tmp_path / "out", client=dask_client, cache_dir=str(tmp_path / "cache"), progress=False,
                      log=None)
    assert again["tasks"]["computed"] == 2 and again["tasks"]["failed"] == 0, again["tasks"]


def test_an_unwritable_reference_cache_warns_and_the_study_goes_on(serial, tmp_path):
    path = write(tmp_path / "one.toml", 'modes = ["phong"]\ntessellation = [6]\nruns = 1\n[[scenes]]\n'
                                        'scene = "seed-example-2"\nedit = { "camera.width" = 32, "camera.height" = 32 }\n')
    not_a_folder = tmp_path / "cache-is-a-file"
    not_a_folder.write_text("")
    with pytest.warns(UserWarning, match="not using the reference cache"):
        summary = run_study(path, tmp_path / "out", workers=0, cache_dir=str(not_a_folder), progress=False, log=None)
    assert summary["tasks"]["computed"] == 2 and summary["tasks"]["failed"] == 0
    assert not_a_folder.read_text() == ""


@pytest.mark.slow
def test_an_interrupted_study_restarted_recomputes_nothing_it_finished(serial, small_file, tmp_path):
    _, serial_out, _ = serial
    out, cache = str(tmp_path / "out"), str(tmp_path / "cache")
    first = str(tmp_path / "first.jsonl")
    proc = subprocess.Popen([sys.executable, "-m", "compare", "study", small_file, "-o", out, "--workers", "0",
                             "--cache", cache, "--trace", first, "--no-progress"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and sum(e["event"] == "end" for e in trace_lines(first)) < 12:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)                     # no clean-up of any kind
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    tasks_dir = os.path.join(out, "tasks")
    finished = {f[:-5] for f in os.listdir(tasks_dir) if f.endswith(".json") and not f.startswith(".")}
    assert 0 < len(finished) < SMALL_TASKS
    plan = plan_study(load_study(small_file))
    assert finished <= set(plan.tasks)

    second = str(tmp_path / "second.jsonl")
    summary = run_study(small_file, out, workers=0, cache_dir=cache, trace=second, progress=False, log=None,
                        report=False)
    assert not finished & set(started(second))                               # nothing finished ran again
    assert sorted(started(second)) == sorted(set(plan.tasks) - finished)     # and all the rest did, once
    assert summary["tasks"]["reused"] == len(finished) and summary["tasks"]["computed"] == SMALL_TASKS - len(finished)
    assert results(out) == results(serial_out)

    third = str(tmp_path / "third.jsonl")
    summary = run_study(small_file, out, workers=0, cache_dir=cache, trace=third, progress=False, log=None,
                        report=False)
    assert started(third) == [] and summary["tasks"]["reused"] == SMALL_TASKS


def test_changed_settings_recompute_what_they_touch_and_never_mix(serial, tmp_path):
    _, serial_out, _ = serial
    out = tmp_path / "out"
    shutil.copytree(serial_out, out)
    path = write(tmp_path / "changed.toml", SMALL.replace("spp = 16", "spp = 32"))
    trace = str(tmp_path / "trace.jsonl")
    summary = run_study(path, out, workers=0, cache_dir=str(tmp_path / "cache"), trace=trace, progress=False,
                        log=None, report=False)
    ran = trace_lines(trace)
    # the physical reference, the model error and the 6 evaluations against physical; nothing exact
    assert sorted((e["kind"], e["tier"]) for e in ran if e["event"] == "start") == \
        [("evaluate", "physical")] * 6 + [("model_error", "physical"), ("reference", "physical")]
    assert summary["tasks"]["reused"] == SMALL_TASKS - 8
    new, old = results(out), results(serial_out)
    plan = plan_study(load_study(path))
    assert {k.split("/")[0] for k in new} <= set(plan.tasks)                   # only this study's settings
    assert {k for k in new if new[k]["tier"] == "exact" and new[k]["kind"] == "evaluate"} == \
        {k for k in old if old[k]["tier"] == "exact" and old[k]["kind"] == "evaluate"}
    assert not {k for k in new if new[k]["tier"] == "physical"} & set(old)
    meta = json.loads(read(out / "results.json"))
    assert meta["study"]["reference"]["spp"] == 32


def test_a_damaged_task_file_is_run_again(serial, small_file, tmp_path):
    _, serial_out, _ = serial
    out = tmp_path / "out"
    shutil.copytree(serial_out, out)
    plan = plan_study(load_study(small_file))
    ref = next(t for t in plan.tasks.values() if t.kind == "reference" and t.entries[0]["tier"] == "physical")
    ev = next(t for t in plan.tasks.values() if t.kind == "evaluate" and t.deps == (ref.key,))
    with open(out / "tasks" / f"{ev.key}.json", "r+b") as f:                 # truncated
        f.truncate(100)
    npz = out / "tasks" / f"{ref.key}.entry"
    middle = os.path.getsize(npz) // 2
    with open(npz, "r+b") as f:                                              # a flipped byte in its arrays
        f.seek(middle)
        b = f.read(1)
        f.seek(middle)
        f.write(bytes([b[0] ^ 0xFF]))
    edited = next(t for t in plan.tasks.values() if t.kind == "evaluate" and t.key != ev.key)
    rec = json.loads(read(out / "tasks" / f"{edited.key}.json"))            # whole, but of other settings
    rec["spec"]["runs"] = 99
    (out / "tasks" / f"{edited.key}.json").write_text(json.dumps(rec))
    trace = str(tmp_path / "trace.jsonl")
    with pytest.warns(UserWarning, match="corrupt"):
        run_study(small_file, out, workers=0, cache_dir=str(tmp_path / "cache"), trace=trace, progress=False,
                  log=None, report=False)
    assert set(started(trace)) == {ref.key, ev.key, edited.key}
    assert results(out) == results(serial_out)


@pytest.mark.slow
def test_timings_of_two_machines_are_never_on_one_axis(serial, small_file, tmp_path):
    _, serial_out, _ = serial
    out = tmp_path / "out"
    shutil.copytree(serial_out, out)
    # half of the evaluations as if they had run on another machine in an earlier run
    plan = plan_study(load_study(small_file))
    evals = [t for t in plan.tasks.values() if t.kind == "evaluate" and t.entries[0]["scene"] == "sphere"]
    for t in evals[::2]:
        p = out / "tasks" / f"{t.key}.json"
        rec = json.loads(p.read_text())
        rec["run"]["host"] = "other-machine"
        p.write_text(json.dumps(rec))
    summary = run_study(small_file, out, workers=0, progress=False, log=None)
    assert summary["tasks"]["computed"] == 0
    page = read(out / "index.html")
    assert "2 machine/variant combinations" in page and "not comparable" in page
    assert os.path.exists(out / "time-sphere-0.png") and os.path.exists(out / "time-sphere-1.png")
    hosts = {m["host"] for m in json.loads(read(out / "results.json"))["machines"]}
    assert len(hosts) == 2 and "other-machine" in hosts


# ---- Variant and command line -------------------------------------------------------------

def test_variant_falls_back_to_llvm_without_a_cuda_device_and_says_so():
    from localmodel._platform import dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("this machine has a CUDA device")
    assert worker.resolve_variant("llvm_ad_rgb")[0] == "llvm_ad_rgb"
    used, why = worker.resolve_variant("cuda_ad_rgb")
    assert used == "llvm_ad_rgb" and "no CUDA device" in why and "cuda_ad_rgb asked for" in why
    assert worker.resolve_variant("auto")[0] == "llvm_ad_rgb"
    with pytest.raises(StudyError, match="--variant"):
        worker.resolve_variant("metal")


def test_a_process_running_another_variant_refuses_the_study():
    import localmodel  # noqa: F401  (this process: llvm_ad_rgb)

    with pytest.raises(RuntimeError, match="SHADECMP_VARIANT=cuda_ad_rgb"):
        worker.ensure_variant("cuda_ad_rgb")       # this process runs llvm_ad_rgb already


def test_the_study_command_is_wired_into_shadecmp_and_bad_input_exits_2(tmp_path):
    from compare.cli import COMMANDS, _command_line, build_parser, cmd_study

    argv = ["study", "s.toml", "-o", "out", "--scheduler", "tcp://h:8786", "--variant", "cuda_ad_rgb"]
    args = build_parser().parse_args(argv)
    assert COMMANDS[args.command] is cmd_study and args.scheduler == "tcp://h:8786" and args.variant == "cuda_ad_rgb"
    assert _command_line(argv) == "shadecmp study s.toml -o out --scheduler tcp://h:8786 --variant cuda_ad_rgb"

    bad = write(tmp_path / "bad.toml", 'scenes = ["seed-example-2"]\nmodes = ["toon"]\n')
    r = subprocess.run([sys.executable, "-m", "compare", "study", bad, "-o", str(tmp_path / "o"), "--workers", "0"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120,
                       check=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"shadecmp: error: {bad}: modes: unknown 'toon' (choose from flat, gouraud, phong)"
    good = write(tmp_path / "good.toml", 'scenes = ["seed-example-2"]\n')
    r = subprocess.run([sys.executable, "-m", "compare", "study", good, "--workers", "1", "--scheduler", "tcp://x:1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120,
                       check=False)
    assert r.returncode == 2 and r.stderr.startswith("shadecmp: error: --workers: ") and "Traceback" not in r.stderr


def test_example_study_is_valid():
    study = load_study(os.path.join(ROOT, "examples", "study.toml"))
    plan = plan_study(study)
    assert [s.label for s in study.scenes] == ["sphere", "sphere-physical"]
    assert len(plan) == 212      # the physical scene's exact tasks are the first scene's at shininess 25: shared
