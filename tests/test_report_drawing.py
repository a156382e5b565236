"""A page's figures drawn in worker processes (compare.report.drawing): the same files as
drawn in this process, byte for byte, an error in a worker raised here, and no worker left
when draw returns (nothing may run beside a later timed section)."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

from compare.report import drawing


def jobs():
    rng = np.random.default_rng(3)
    rows = [{"mode": m, "level": n, "de2000_mean": float(e), "kernel_ms": float(t), "kernel_ms_ci": [t * 0.9, t * 1.1]}
            for m in ("flat", "gouraud", "phong") for n, e, t in zip((8, 16, 32), rng.uniform(0.5, 9, 3),
                                                                       rng.uniform(0.1, 3, 3))]
    figures = [{"file": f"fig-{k}.png", "plot": "error_vs_tessellation",
                "args": {"rows": rows, "metric": "de2000_mean", "title": f"figure {k}", "xlabel": "level"}}
               for k in range(4)]
    maps = [{"file": f"maps/map-{k}.png", "map": f"m{k}", "title": f"map {k}", "bar": "ΔE00", "vmin": 0.0,
             "vmax": None, "symmetric": False, "cmap": None} for k in range(4)]
    arrays = {f"m{k}": rng.uniform(0, 5, (30, 40)) for k in range(4)}
    return figures, maps, arrays


def test_workers_draw_the_same_files_as_this_process(tmp_path):
    figures, maps, arrays = jobs()
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    drawing.draw(str(tmp_path / "one"), figures, maps, arrays, processes=1)
    drawing.draw(str(tmp_path / "two"), figures, maps, arrays, processes=2)
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*.png"))
    assert len(files) == 8
    for f in files:
        assert (tmp_path / "one" / f).read_bytes() == (tmp_path / "two" / f).read_bytes(), f
    assert multiprocessing.active_children() == []                 # the pool is gone when draw returns


def test_a_figure_that_fails_in_a_worker_raises_here(tmp_path):
    figures, maps, arrays = jobs()
    arrays["m2"] = np.zeros(7)                                     # not an (H, W) map
    with pytest.raises(ValueError, match=r"expected an \(H, W\) map"):
        drawing.draw(str(tmp_path), figures, maps, arrays, processes=2)


def test_the_number_of_workers_follows_the_environment(monkeypatch):
    monkeypatch.setenv(drawing.ENV, "1")
    assert drawing.workers() == 1
    monkeypatch.setenv(drawing.ENV, "3")
    assert drawing.workers() == (3 if "forkserver" in multiprocessing.get_all_start_methods() else 1)


def test_a_file_error_in_a_worker_reaches_this_process_whole(tmp_path):
    """A full disk in a worker is the same one-line FileError here (it pickles whole)."""
    import pickle

    from localmodel.errors import FileError, NotOurs, SceneError

    for e in (FileError("out/x.png", "write", "No space left on device"), NotOurs("out", "-o"),
              SceneError("s.toml", "camera.width", "must be > 0")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and back.__dict__ == e.__dict__
    figures, maps, arrays = jobs()
    (tmp_path / "maps").write_text("a file where the maps' folder would be")
    with pytest.raises(OSError):
        drawing.draw(str(tmp_path), figures, maps, arrays, processes=2)


def _preloaded(conn) -> None:
    """In a worker forked from the server: what it held before this function imported anything."""
    import sys

    conn.send(sorted(m for m in drawing.PRELOAD + ("matplotlib",) if m in sys.modules))
    conn.close()


def _cpu_ticks(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])                        # utime + stime


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(), reason="no forkserver here")
def test_once_ready_the_drawing_server_has_imported_its_preload_and_sits_idle(monkeypatch):
    """What ``shadecmp report`` relies on before it times anything: after ready(), the
    server's imports are done (a worker forked from it already holds matplotlib and the
    plots), no worker is left, and the server uses no CPU."""
    import multiprocessing.forkserver as forkserver
    import os
    import time

    monkeypatch.setenv(drawing.ENV, "2")
    drawing.start()
    drawing.ready()
    assert multiprocessing.active_children() == []
    server = forkserver._forkserver._forkserver_pid
    if os.path.exists(f"/proc/{server}/stat"):
        before = _cpu_ticks(server)
        time.sleep(0.5)
        assert _cpu_ticks(server) == before
    here, there = multiprocessing.Pipe()
    worker = multiprocessing.get_context("forkserver").Process(target=_preloaded, args=(there,))
    worker.start()
    held = here.recv()
    worker.join()
    assert held == sorted(drawing.PRELOAD + ("matplotlib",))
