"""compare.analysis (the research API and compare_scene), compare.report and `shadecmp report`
(docs/design.md §5)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

import localmodel as lm
import reference
from cli_in_process import run_main
from compare import analysis as study
from compare.analysis import ComparisonSettings, compare_scene
from compare.comparison import SceneComparison
from compare.report import write_index, write_scene


def report_scene(scene, out, settings):
    """compare_scene, then write_scene: what `shadecmp report` does for one scene."""
    comparison = compare_scene(scene, settings, progress=False)
    write_scene(comparison, out)
    return comparison


def ball_scene(level=12, size=64, shininess=60.0):
    return lm.load_scene({
        "parameters": {"n": float(level), "spin": 0.0},
        "camera": {"width": size, "height": size, "fovy": 30.0},
        "lights": [{"position": [1.0, 1.0, 2.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}],
        "objects": [
            {"shape": "sphere", "radius": 1.0, "slices": "$n", "stacks": "$n",
             "transform": [{"translate": [0, 0, -4.0]}, {"rotate": ["$spin", 0, 1, 0]}],
             "material": {"diffuse": [0.6, 0.5, 0.4], "specular": [0.8, 0.8, 0.8], "shininess": shininess}},
            {"shape": "sphere", "radius": 0.05, "slices": 6, "stacks": 6, "lit": False,
             "transform": [{"translate": [0.8, 0.8, -3.0]}]},
        ],
    })


def test_with_tessellation_refines_lit_shapes_through_their_parameters_and_keeps_markers():
    scene = ball_scene(12)
    fine = study.with_tessellation(scene, 40)
    assert fine.parameters["n"] == 40
    assert dict(fine.objects[0].params)["slices"] == 40 and dict(fine.objects[1].params)["slices"] == 6
    assert study.tessellated_objects(scene) == [0]
    levels = study.default_levels(scene)
    assert levels[0] == 4 and levels[-1] == 400 and 12 in levels and levels == sorted(levels)
    assert len(study.default_levels(scene, quick=True)) < len(levels)


@pytest.mark.parametrize("text, expected", [
    ("spin_angle=0:360:90", ("spin_angle", [0.0, 90.0, 180.0, 270.0])),
    ("x=1,2.5,4", ("x", [1.0, 2.5, 4.0])),
    ("x=1:0:-0.5", ("x", [1.0, 0.5])),
])
def test_parse_sweep(text, expected):
    assert study.parse_sweep(text) == expected


@pytest.mark.parametrize("bad", ["spin", "=1:2:1", "x=1:2", "x=1:2:0", "x=a,b", "x=2:1:1", "x=0:1e9:1"])
def test_parse_sweep_refuses_bad_text(bad):
    with pytest.raises(ValueError, match="--sweep"):
        study.parse_sweep(bad)


def test_pareto_front_and_equal_quality_on_hand_made_rows():
    rows = [{"mode": "flat", "level": 8, "triangles": 1, "kernel_ms": 1.0, "de2000_mean": 5.0},
            {"mode": "flat", "level": 64, "triangles": 2, "kernel_ms": 3.0, "de2000_mean": 2.0},
            {"mode": "gouraud", "level": 8, "triangles": 1, "kernel_ms": 1.5, "de2000_mean": 3.0},
            {"mode": "gouraud", "level": 64, "triangles": 2, "kernel_ms": 2.5, "de2000_mean": 0.8},
            {"mode": "phong", "level": 8, "triangles": 1, "kernel_ms": 2.0, "de2000_mean": 0.9},
            {"mode": "phong", "level": 64, "triangles": 2, "kernel_ms": 4.0, "de2000_mean": 0.1}]
    front = study.pareto_front(rows)
    assert [(r["mode"], r["level"]) for r in front] == [("flat", 8), ("gouraud", 8), ("phong", 8),
                                                        ("gouraud", 64), ("phong", 64)]
    eq = {(e["mode"], e["threshold"]): e for e in study.equal_quality(rows)}
    assert eq["flat", 1.0]["level"] is None and eq["flat", 2.3]["level"] == 64
    assert eq["gouraud", 1.0]["level"] == 64 and eq["phong", 1.0]["level"] == 8
    assert eq["phong", 1.0]["kernel_ms"] == 2.0


def test_crossover_interpolates_log_log():
    curve = [{"seconds": 1.0, "rmse_debiased": 0.1}, {"seconds": 100.0, "rmse_debiased": 0.001}]
    rows = [{"mode": "gouraud", "rmse": 0.01, "noise_rmse": None, "frame_ms": 10.0},
            {"mode": "phong", "rmse": 1e-4, "noise_rmse": None, "frame_ms": 20.0}]
    c = study.crossover(curve, rows)
    assert math.isclose(c[0]["crossover_s"], 10.0, rel_tol=1e-12)      # halfway in log-log
    assert math.isclose(c[0]["time_ratio"], 1000.0, rel_tol=1e-12)
    assert c[1]["crossover_s"] is None                                 # never reached
    # The reference's noise is taken out of the error it inflates.
    assert math.isclose(study.debiased_rmse(0.05, 0.03), 0.04)


def test_modes_against_exact_gouraud_misses_the_highlight_and_both_converge():
    scene = ball_scene(12)
    exact = reference.render(scene, "exact", cache=False)
    hl = study.highlight_mask(scene, exact)
    assert 10 < hl.sum() < 0.2 * (exact.coverage > 0).sum()
    rows = study.tessellation_sweep(scene, [6, 12, 48], reference=exact, regions={"highlight": hl}, runs=1)
    by = {(r["mode"], r["level"]): r for r in rows}
    assert by["gouraud", 12]["highlight_de2000_mean"] > 2 * by["phong", 12]["highlight_de2000_mean"]
    for mode in lm.MODES:
        errs = [by[mode, n]["de2000_mean"] for n in (6, 12, 48)]
        assert errs[0] > errs[1] > errs[2], (mode, errs)
    assert all(r["triangles"] == 2 * r["level"] * (r["level"] - 1) + 60 for r in rows)  # + the 6×6 marker
    assert all(r["shade_ms"] > 0 and r["frame_ms"] > r["shade_ms"] for r in rows)
    json.dumps(rows)                                                   # plain data


def test_parameter_sweep_uses_a_reference_per_value():
    scene = ball_scene(16, size=32)
    rows = study.parameter_sweep(scene, "spin", [0.0, 45.0], ["phong"], runs=1)
    assert [r["value"] for r in rows] == [0.0, 45.0] and all(r["parameter"] == "spin" for r in rows)
    with pytest.raises(lm.SceneError, match="not a parameter"):
        study.parameter_sweep(scene, "nope", [1.0])


def test_model_error_is_zero_where_physics_and_opengl_agree():
    # A Lambertian sphere, one directional light, no ambient: exact = physical.
    scene = lm.load_scene({"camera": {"width": 48, "height": 48, "fovy": 30.0}, "light_model": {"ambient": [0, 0, 0]},
                           "lights": [{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [1, 1, 1]}],
                           "objects": [{"shape": "sphere", "transform": [{"translate": [0, 0, -4]}],
                                        "material": {"specular": [0, 0, 0]}}]})
    m = study.model_error(reference.render(scene, "exact", cache=False),
                          reference.render(scene, "physical", cache=False, progress=False))
    assert m["rmse"] < 1e-5 and not m["significant"]


def test_report_writes_a_whole_folder_and_an_interrupted_one_leaves_the_old(tmp_path, monkeypatch):
    scene = ball_scene(12, size=48)
    settings = ComparisonSettings(tiers=("exact",), levels=[6, 12], command="test")
    out = tmp_path / "ball"
    comparison = report_scene(scene, str(out), settings)
    index = out / "index.html"
    assert index.exists() and (out / "results.json").exists()
    data = json.loads((out / "results.json").read_text())
    assert {r["mode"] for r in data["modes"]} == set(lm.MODES) and len(data["sweep"]) == 6
    assert "Phong" in " ".join(build_summary(comparison))
    before = index.read_text()

    from compare.report import html

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(html, "write_report", boom)
    with pytest.raises(KeyboardInterrupt):
        report_scene(scene, str(out), settings)
    assert index.read_text() == before                         # the old report is intact
    assert [p.name for p in tmp_path.iterdir()] == ["ball"]    # no partial folder left


def test_report_with_physics_splits_the_error_and_times_the_path_tracer(tmp_path):
    scene = ball_scene(12, size=32)
    settings = ComparisonSettings(tiers=("exact", "physical"), levels=[12], max_spp=64, command="t")
    report_scene(scene, str(tmp_path / "r"), settings)
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert data["model_error"]["rmse"] > 0.01                  # 1/d², normalised lobe: physics differs
    assert [t["mode"] for t in data["totals"]] == list(lm.MODES)
    assert [c["mode"] for c in data["crossover"]] == list(lm.MODES)
    assert data["references"][1]["tier"] == "physical"


@pytest.mark.slow
def test_several_scenes_get_an_index(tmp_path):
    a, b = ball_scene(8, size=24), ball_scene(10, size=24)
    b = b.edited({**b.document, "name": "other"})
    settings = ComparisonSettings(tiers=("exact",), levels=[8])
    comparisons = [report_scene(s, str(tmp_path / s.name), settings) for s in (a, b)]
    page = write_index(str(tmp_path), comparisons, ["scene", "other"])
    assert page.endswith("index.html") and os.path.exists(page)
    assert (tmp_path / "scene" / "index.html").exists() and (tmp_path / "other" / "index.html").exists()
    assert 'href="other/index.html"' in open(page).read()


def test_a_comparison_round_trips_through_results_json(tmp_path):
    scene = ball_scene(8, size=24)
    comparison = compare_scene(scene, ComparisonSettings(tiers=("exact",), levels=[6, 8], sweeps=[("spin", [0, 30])],
                                                         command="round trip"), progress=False)
    comparison.save(tmp_path)
    back = SceneComparison.load(tmp_path)
    assert back.to_json() == comparison.to_json()
    assert back.settings == comparison.settings and back.sweep == json.loads(json.dumps(comparison.sweep))
    assert back.images == {} and comparison.images["exact"].shape == (24, 24, 3)
    # what the page says is built from the object alone: the same sentences from the copy read back
    assert build_summary(back) == build_summary(comparison)


def test_the_summary_says_in_one_line_why_opengls_time_is_missing(tmp_path):
    import dataclasses

    comparison = compare_scene(ball_scene(8, size=24), ComparisonSettings(tiers=("exact",), levels=[8]), progress=False)
    plain = [{k: v for k, v in r.items() if not k.startswith("opengl")} for r in comparison.modes]
    why = "no OpenGL time: No module named 'OpenGL' (pip install \"shadecmp[gl]\")"
    without = dataclasses.replace(comparison, modes=plain, environment={**comparison.environment, "opengl": why})
    lines = [t for t in build_summary(without) if "OpenGL" in t]
    assert lines == ["OpenGL's own time is left out: No module named 'OpenGL' (pip install \"shadecmp[gl]\")."]
    off = dataclasses.replace(without, settings=dataclasses.replace(comparison.settings, opengl=False))
    assert [t for t in build_summary(off) if "OpenGL" in t] == ["OpenGL's own time was not measured (--no-opengl)."]


def build_summary(comparison):
    from compare.report.build import summary

    return summary(comparison)


@pytest.mark.parametrize("args, message", [
    (["--tier", "exakt"], "unknown 'exakt'"),
    (["--modes", "phong,toon"], "unknown 'toon'"),
    (["--tessellation", "8,x"], "'x' is not a valid value"),
    (["--tessellation", "2"], ">= 3"),
    (["--sweep", "spin_angle=0:360"], "--sweep"),
    (["--sweep", "nope=0:1:1"], "has no parameter 'nope'"),
    (["nonexistent-scene"], "nonexistent-scene"),
])
def test_cli_report_refuses_bad_arguments_in_one_line(args, message):
    from compare.cli import main      # in this process (tests/cli_in_process.py); test_cli.py runs the process

    argv = ["report", "seed-example-2", *args] if args[0] != "nonexistent-scene" else ["report", *args]
    r = run_main(main, argv)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


@pytest.mark.slow
def test_the_documented_example_script_runs(tmp_path):
    script = os.path.join(os.path.dirname(__file__), "..", "examples", "gouraud_vs_phong.py")
    r = subprocess.run([sys.executable, script, str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Pareto front" in r.stdout and (tmp_path / "highlight.png").exists()
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert lines[0].startswith("mode,level") and len(lines) == 1 + 3 * 7
