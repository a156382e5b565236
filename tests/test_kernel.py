"""The traced kernel holds only the terms the scene uses; a sweep reuses one compiled kernel.

Read from Dr.Jit's kernel history (docs/design.md §3, "Leave out what a scene does not need").
"""

from __future__ import annotations

import pytest

import localmodel as lm
from localmodel._platform import dr


def full_scene(**drop):
    light = {"position": [1.0, 2.0, 1.0, 1.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1.0, 1.0, 1.0],
             "attenuation": [1.0, 0.2, 0.05], "spot_cutoff": 40.0, "spot_exponent": 8.0,
             "spot_direction": [-0.2, -0.4, -1.0]}
    material = {"diffuse": [0.7, 0.5, 0.3], "specular": [0.9, 0.9, 0.9], "shininess": 30.0}
    light_model = {"local_viewer": True}
    if drop.get("spot"):
        light.pop("spot_cutoff"), light.pop("spot_exponent")
    if drop.get("specular"):
        material["specular"] = [0.0, 0.0, 0.0]
    if drop.get("attenuation"):
        light["attenuation"] = [1.0, 0.0, 0.0]
    if drop.get("local_viewer"):
        light_model["local_viewer"] = False
    return lm.load_scene({"camera": {"width": 32, "height": 32, "center": [0, 0, -1]},
                          "light_model": light_model, "lights": [light],
                          "objects": [{"shape": "sphere", "slices": 12, "stacks": 8,
                                       "transform": [{"translate": [0, 0, -4]}], "material": material}]})


def shade_kernels(scene, mode="phong", precision="float32"):
    """Kernels launched by one shade(), after visibility and uploads are done."""
    vis = lm.visibility(scene)
    vis.geometry.device(lm.precision_types(precision))
    dr.sync_thread()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clear
        c = lm.shade(scene, vis, mode, precision)
        dr.eval(c)
        dr.sync_thread()
        return [k for k in dr.kernel_history() if k.get("operation_count") is not None]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def op_count(scene, mode="phong"):
    return sum(k["operation_count"] for k in shade_kernels(scene, mode))


@pytest.mark.parametrize("mode", ["phong", "gouraud"])
@pytest.mark.parametrize("term", ["spot", "specular", "attenuation", "local_viewer"])
def test_removing_a_term_lowers_the_operation_count(term, mode):
    full = op_count(full_scene(), mode)
    reduced = op_count(full_scene(**{term: True}), mode)
    assert reduced < full, f"removing {term} did not shrink the {mode} kernel ({reduced} vs {full} ops)"


def test_float64_only_when_asked():
    k32 = shade_kernels(full_scene(), "phong", "float32")
    k64 = shade_kernels(full_scene(), "phong", "float64")
    assert not any("double" in k["ir"].getvalue() for k in k32), "a float32 shade traced float64 arithmetic"
    assert any("double" in k["ir"].getvalue() for k in k64)


def test_light_and_material_sweep_reuses_one_compiled_kernel():
    def variant(x):
        d = full_scene().document
        d["lights"][0]["position"] = [x, 2.0, 1.0, 1.0]
        d["lights"][0]["diffuse"] = [0.8 * x, 0.7, 0.6]
        d["objects"][0]["material"]["shininess"] = 10.0 + 20 * x
        return lm.load_scene(d)

    first = shade_kernels(variant(0.5))
    second = shade_kernels(variant(1.5))
    assert [k["hash"] for k in first] == [k["hash"] for k in second]
    assert all(k["cache_hit"] for k in second), "the second frame of the sweep compiled a new kernel"
    # and the test can tell: a change of structure (a spotlight removed) is a different kernel
    other = shade_kernels(full_scene(spot=True))
    assert [k["hash"] for k in other] != [k["hash"] for k in first]


def test_spin_angle_sweep_reuses_the_kernels_of_a_whole_frame():
    def frame_hashes(angle):
        scene = lm.load_scene("seed-example-2", spin_angle=angle, slices=24, stacks=24)
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        try:
            dr.kernel_history()
            img = lm.render(scene, "gouraud")
            dr.sync_thread()
            return img, [(k["hash"], k["cache_hit"]) for k in dr.kernel_history()
                         if k.get("operation_count") is not None]
        finally:
            dr.set_flag(dr.JitFlag.KernelHistory, False)

    img0, first = frame_hashes(0.0)
    img1, second = frame_hashes(45.0)
    assert (img0 != img1).any()
    assert [h for h, _ in first] == [h for h, _ in second]
    assert all(hit for _, hit in second)
