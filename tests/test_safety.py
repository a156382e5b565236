"""Safety (issue 19, docs/design.md "Safety"): a scene or study file from someone else never makes
shadecmp write, replace or delete outside its ``-o`` folder (or the reference cache); OS
faults are one line with a documented exit status; killed runs leave no litter behind
the next run; a live concurrent run is never disturbed.

Real faults, no mocks: a full disk is a small tmpfs (as root) or ``ulimit -f`` (EFBIG),
a folder that cannot be made is one under ``/proc``, a killed run is SIGKILL.
"""

from __future__ import annotations

import hashlib
import os
import resource
import signal
import subprocess
import sys
import time

import pytest

from localmodel import _files
from localmodel.errors import FileError, NotOurs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MALICIOUS = ["/srv/data/victim", "../../escaped", "a/b", "x\0y", "n" * 10000, "\u202eevil\u202c.toml",
             "C:\\Windows\\x", "..", ".", "-rf", "\\\\server\\share", "CON"]


def scene_file(folder, name, size=(24, 16)):
    """A small scene file (exact tier only in the tests) whose ``name`` is ``name``."""
    import json

    path = folder / f"scene-{hashlib.sha256(name.encode()).hexdigest()[:8]}.toml"
    path.write_text(f'name = {json.dumps(name)}\n[camera]\nwidth = {size[0]}\nheight = {size[1]}\n'
                    '[[lights]]\nposition = [1.0, 1.0, 2.0, 0.0]\n'
                    '[[objects]]\nshape = "sphere"\nslices = 6\nstacks = 6\ntransform = [{ translate = [0.0, 0.0, -4.0] }]\n'
                    '[objects.material]\nspecular = [0.8, 0.8, 0.8]\nshininess = 30.0\n', encoding="utf-8")
    return path


def shadecmp(*args, cwd=None, env=None, preexec_fn=None, timeout=300):
    full = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "compare", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=full, preexec_fn=preexec_fn, timeout=timeout)


REPORT = ("--tier", "exact", "--tessellation", "4,6", "--modes", "gouraud,phong")


def snapshot(folder) -> dict:
    """Every file under ``folder``: relative path → SHA-256 of its bytes."""
    out = {}
    for base, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(base, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def one_line(r):
    lines = r.stderr.strip().splitlines()
    return len(lines) == 1 and "Traceback" not in r.stderr


# ---- Names from data are names ----------------------------------------------------------

@pytest.mark.parametrize("text", MALICIOUS)
def test_a_name_from_data_is_one_safe_component(text):
    name = _files.safe_name(text)
    assert name and len(name) <= _files.MAX_NAME
    assert os.sep not in name and "/" not in name and "\\" not in name and "\0" not in name and ":" not in name
    assert name not in (".", "..") and not name.startswith((".", "-")) and not os.path.isabs(name)
    assert all(c.isalnum() or c in "._-" for c in name)
    assert name.split(".")[0].lower() not in ("con", "nul", "prn", "aux")


def test_names_that_map_to_one_folder_get_distinct_folders():
    names = _files.unique_names(["a/b", "a b", "a:b", "a/b", "plain"])
    assert len(set(names)) == len(names) and names[-1] == "plain"
    assert names[0] != names[3] and names[3] == names[0] + "-2"          # the same name twice
    assert _files.unique_names(["a b", "a/b"]) == list(reversed(_files.unique_names(["a/b", "a b"])))  # stable


def test_a_scene_named_like_a_folder_of_the_users_leaves_it_untouched(tmp_path):
    victim = tmp_path / "srv" / "data" / "victim"
    victim.mkdir(parents=True)
    (victim / "keep.txt").write_text("precious")
    before = snapshot(tmp_path / "srv")
    for name in (str(victim), "../../escaped", os.path.relpath(victim, tmp_path / "out")):
        r = shadecmp("report", scene_file(tmp_path, name), "-o", tmp_path / "out", *REPORT)
        assert r.returncode == 0, r.stderr
        page = r.stdout.strip().splitlines()[-1]
        assert os.path.realpath(page).startswith(str(tmp_path / "out") + os.sep) and os.path.exists(page)
    assert snapshot(tmp_path / "srv") == before
    assert not (tmp_path / "escaped").exists() and not (tmp_path.parent / "escaped").exists()


def test_every_file_a_report_writes_is_under_its_output_folder_or_the_cache(tmp_path):
    """Run with HOME, the caches and the current folder inside a sandbox; list what appeared.
    Besides -o and shadecmp's reference cache, only the libraries' own caches may appear."""
    sandbox, home = tmp_path / "sandbox", tmp_path / "sandbox" / "home"
    home.mkdir(parents=True)
    scenes = [scene_file(tmp_path, n) for n in ("/srv/data/victim", "../../escaped", "a/b", "x\0y", "n" * 10000,
                                                "\u202eevil", "C:\\x")]
    before = set(snapshot(sandbox))
    env = {"HOME": str(home), "SHADECMP_CACHE": str(sandbox / "cache"), "XDG_CACHE_HOME": str(home / ".cache"),
           "MPLCONFIGDIR": str(home / ".config" / "matplotlib"), "TMPDIR": str(sandbox / "tmp")}
    (sandbox / "tmp").mkdir()
    r = shadecmp("report", *scenes, "-o", "out", *REPORT, cwd=sandbox, env=env)
    assert r.returncode == 0, r.stderr
    allowed = ("out" + os.sep, "cache" + os.sep, os.path.join("home", ".drjit") + os.sep,
               os.path.join("home", ".cache") + os.sep, os.path.join("home", ".config", "matplotlib") + os.sep)
    new = set(snapshot(sandbox)) - before
    assert new and all(p.startswith(allowed) for p in new), sorted(p for p in new if not p.startswith(allowed))
    assert not any(p.startswith(os.path.join("home", ".cache", "shadecmp")) for p in new)   # SHADECMP_CACHE is used
    reports = sorted(p.split(os.sep)[1] for p in new if p.startswith("out" + os.sep) and p.endswith("index.html")
                     and p.count(os.sep) == 2)
    assert len(reports) == len(scenes)                       # one folder each, none shared
    assert not list((sandbox / "tmp").iterdir())


# ---- shadecmp replaces only what it made ---------------------------------------------------

def test_a_folder_shadecmp_did_not_make_survives_byte_for_byte(tmp_path):
    scene = scene_file(tmp_path, "mine")
    theirs = tmp_path / "out" / "mine"
    theirs.mkdir(parents=True)
    (theirs / "thesis.tex").write_bytes(os.urandom(2048))
    (theirs / "sub").mkdir()
    (theirs / "sub" / "data.bin").write_bytes(b"\0" * 100)
    before = snapshot(theirs)
    t0 = time.perf_counter()
    r = shadecmp("report", scene, "-o", tmp_path / "out", *REPORT)
    assert r.returncode == 4 and one_line(r), r.stderr
    assert "exists and was not made by shadecmp; choose another -o or remove it" in r.stderr
    assert snapshot(theirs) == before
    assert sorted(os.listdir(tmp_path / "out")) == ["mine"]   # refused before anything was computed or written
    assert time.perf_counter() - t0 < 120


def test_a_study_folder_of_the_users_is_never_written(tmp_path):
    theirs = tmp_path / "victim2"
    theirs.mkdir()
    (theirs / "keep.txt").write_text("precious")
    study = tmp_path / "s.toml"
    study.write_text(f'name = "{theirs}"\nmodes = ["phong"]\nruns = 1\n[[scenes]]\nscene = "{scene_file(tmp_path, "s")}"\n')
    r = shadecmp("study", study, "--workers", "0", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr                        # the name is a name: reports/<safe name>
    assert sorted(os.listdir(theirs)) == ["keep.txt"]
    made = tmp_path / "reports" / _files.safe_name(str(theirs))
    assert (made / "index.html").exists() and (made / "results.csv").exists()
    r = shadecmp("study", study, "--workers", "0", "--no-progress", "-o", theirs, cwd=tmp_path)
    assert r.returncode == 4 and one_line(r) and "was not made by shadecmp" in r.stderr
    assert sorted(os.listdir(theirs)) == ["keep.txt"]


def test_the_index_page_never_replaces_an_index_of_the_users(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "index.html").write_text("my page")
    r = shadecmp("report", scene_file(tmp_path, "a"), scene_file(tmp_path, "b"), "-o", tmp_path / "out", *REPORT)
    assert r.returncode == 4 and one_line(r) and "index.html exists and was not made by shadecmp" in r.stderr
    assert (tmp_path / "out" / "index.html").read_text() == "my page" and os.listdir(tmp_path / "out") == ["index.html"]


def test_a_reference_cache_of_other_files_is_not_used_and_survives(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "notes.txt").write_text("mine")
    r = shadecmp("reference", scene_file(tmp_path, "c"), "-o", tmp_path / "e.exr", env={"SHADECMP_CACHE": str(cache)})
    assert r.returncode == 0 and (tmp_path / "e.exr").exists(), r.stderr
    assert "not using the reference cache" in r.stderr and r.stderr.count("not using the reference cache") == 1
    assert os.listdir(cache) == ["notes.txt"]


# ---- OS faults are one line --------------------------------------------------------------

def test_an_output_folder_that_cannot_be_made_is_one_line(tmp_path):
    r = shadecmp("report", scene_file(tmp_path, "p"), "-o", "/proc/x", *REPORT)
    assert r.returncode == 4 and one_line(r), r.stderr
    assert r.stderr.startswith("shadecmp: error: cannot ") and "/proc/x" in r.stderr


def test_an_unwritable_cache_warns_once_and_renders_without_it(tmp_path):
    r = shadecmp("reference", scene_file(tmp_path, "q"), "-o", tmp_path / "q.exr",
                 env={"SHADECMP_CACHE": "/proc/nocache"})
    assert r.returncode == 0 and (tmp_path / "q.exr").exists(), r.stderr
    warnings = [line for line in r.stderr.splitlines() if "reference cache" in line]
    assert len(warnings) == 1 and "/proc/nocache" in warnings[0] and "Traceback" not in r.stderr


def _limit_file_size(limit):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def full_disk(tmp_path, size_kb):
    """A folder on a full file system: a tmpfs of ``size_kb`` (root), else None."""
    folder = tmp_path / "small"
    folder.mkdir()
    if os.geteuid() != 0:
        return None
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(folder)], capture_output=True)
    return folder if r.returncode == 0 else None


def test_a_full_disk_is_one_line_leaves_nothing_partial_and_keeps_the_old_report(tmp_path):
    scene = scene_file(tmp_path, "full", size=(64, 48))
    disk = full_disk(tmp_path, 8192)
    try:
        out = disk if disk is not None else tmp_path / "out"
        r = shadecmp("report", scene, "-o", out, *REPORT)
        assert r.returncode == 0, r.stderr
        old = snapshot(out / "full")
        if disk is not None:      # fill it, leaving a few kB
            free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
            with open(disk / "filler", "wb") as f:
                f.write(b"\0" * max(0, free - 32 * 1024))
            r = shadecmp("report", scene, "-o", out, *REPORT)
        else:                     # no tmpfs: EFBIG from a file-size limit instead
            r = shadecmp("report", scene, "-o", out, *REPORT, preexec_fn=_limit_file_size(16 * 1024))
        assert r.returncode == 4 and one_line(r), r.stderr
        assert r.stderr.startswith("shadecmp: error: cannot write ")
        assert ("No space left on device" if disk is not None else "File too large") in r.stderr
        assert snapshot(out / "full") == old                  # the old report is intact
        assert sorted(p for p in os.listdir(out) if p not in ("filler", ".shadecmp")) == ["full"]   # nothing partial
    finally:
        if disk is not None:
            subprocess.run(["umount", str(disk)], check=False)


# ---- Killed and concurrent runs -----------------------------------------------------------

def test_a_killed_report_leaves_a_partial_the_next_run_removes(tmp_path):
    scene = scene_file(tmp_path, "killed", size=(96, 64))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "compare", "report", str(scene), "-o", str(out), "--tier",
                             "exact", "--tessellation", "4,6,8,10,12,16,20,24,32"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not any(".partial-" in p for p in (os.listdir(out) if out.exists() else [])):
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)                      # while it writes the partial folder
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    litter = [p for p in os.listdir(out) if ".partial-" in p]
    assert litter, os.listdir(out)                           # what a SIGKILL leaves
    r = shadecmp("report", scene, "-o", out, *REPORT)
    assert r.returncode == 0, r.stderr
    assert sorted(p for p in os.listdir(out) if p != ".shadecmp") == ["killed"]


def test_three_concurrent_reports_into_one_folder_all_succeed_and_leave_one_whole_report(tmp_path):
    scene = scene_file(tmp_path, "together")
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-m", "compare", "report", str(scene), "-o", str(out), *REPORT],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    results = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
    assert all(code == 0 for _, _, code in results), [err for _, err, _ in results]
    assert sorted(p for p in os.listdir(out) if p != ".shadecmp") == ["together"]
    assert {"index.html", "results.json", ".shadecmp"} <= set(os.listdir(out / "together"))


def test_a_live_partial_is_never_removed(tmp_path):
    dst = tmp_path / "r"
    live = _files.build_folder(dst, "report")
    path = live.open()
    (open(os.path.join(path, "x"), "w")).close()
    assert _files.clean_stale(tmp_path) == []                 # its lock is held: left alone
    with _files.build_folder(dst, "report") as other:         # another run beside it
        open(os.path.join(other, "y"), "w").close()
    assert os.path.exists(os.path.join(path, "x"))
    live.commit()
    assert sorted(os.listdir(dst)) == [".shadecmp", "x"] and sorted(os.listdir(tmp_path)) == ["r"]


def test_every_file_takes_the_users_umask(tmp_path):
    old = os.umask(0o027)
    try:
        _files.atomic_write(tmp_path / "a.txt", "x")
        with _files.build_folder(tmp_path / "f", "report") as t:
            _files.atomic_write(os.path.join(t, "b.txt"), b"y")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "f" / "b.txt").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "f").stat().st_mode & 0o777 == 0o750


def test_file_errors_name_the_path_the_operation_and_the_reason(tmp_path):
    with pytest.raises(FileError, match=r"^cannot create folder /proc/x: No such file or directory"):
        _files.ensure_folder("/proc/x/y")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "f").write_text("")
    with pytest.raises(NotOurs, match="theirs exists and was not made by shadecmp"):
        _files.check_replaceable(tmp_path / "theirs")
    _files.check_replaceable(tmp_path / "missing")            # nothing there: fine
    (tmp_path / "empty").mkdir()
    _files.check_replaceable(tmp_path / "empty")              # nothing to lose: fine
