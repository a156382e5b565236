"""The exact teapot: hits solved on freeglut's Bézier patches (docs/design.md §4).

Positions and normals are checked against ``bezier_oracle`` (de Casteljau on the input
patches, copies made by moving evaluated points), which shares only the data.
"""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
import reference

import bezier_oracle

LIGHTS = [{"position": [3.0, 2.0, 3.0, 1.0], "specular": [1, 1, 1]},
          {"position": [-3.0, 2.0, 2.0, 0.0], "diffuse": [0.3, 0.3, 0.3], "specular": [0.7, 0.7, 0.7]}]
MATERIAL = {"diffuse": [0.6, 0.3, 0.2], "specular": [0.8, 0.8, 0.8], "shininess": 30.0}


def teapot_scene(grid=8, width=64, height=48, size=1.0, transform=None, **light_model):
    return lm.load_scene({
        "camera": {"eye": [0.1, 1.25, 3.5], "center": [0.1, 0.0, 0.0], "width": width, "height": height,
                   "fovy": 40.0},
        "light_model": light_model, "lights": LIGHTS,
        "objects": [{"shape": "teapot", "grid": grid, "size": size, "material": MATERIAL,
                     "back": {"diffuse": [0.1, 0.2, 0.9], "specular": [0.0, 0.0, 0.0]},   # ambient 0.2
                     "transform": transform or []}],
    })


@pytest.fixture(scope="module")
def hits():
    # A non-trivial modelview (rotation, uniform scale, translation): the solve is in object space.
    scene = teapot_scene(transform=[{"translate": [0.0, -0.1, 0.2]}, {"rotate": [25.0, 0.2, 1.0, 0.1]},
                                    {"scale": [0.9, 0.9, 0.9]}], size=1.1)
    surfs = reference.surfaces(scene)
    return scene, surfs, reference.trace(scene, 1, surfs)


def test_exact_teapot_hits_lie_within_1e_9_of_the_patch(hits):
    scene, _surfs, h = hits
    mv = scene.objects[0].modelview(scene.camera.view)
    inv = np.linalg.inv(mv)
    sel = np.flatnonzero(h.valid)
    assert sel.size > 800 and h.unconverged == 0
    assert (h.patch[sel] >= 0).all() and (h.uv[sel] >= 0).all() and (h.uv[sel] <= 1).all()
    P_obj = h.P[sel] @ inv[:3, :3].T + inv[:3, 3]
    worst = 0.0
    parts = set()
    for k, i in enumerate(sel):
        q, (u, v) = int(h.patch[i]), h.uv[i]
        S, n = bezier_oracle.point(q, u, v, size=1.1)
        worst = max(worst, float(np.linalg.norm(S - P_obj[k])))
        parts.add(q)
        # the analytic normal, in eye space (inverse transpose), outward
        n_eye = np.linalg.inv(mv[:3, :3]).T @ n
        n_eye /= np.linalg.norm(n_eye)
        assert np.abs(h.N[i] - n_eye).max() < 1e-9, (q, u, v)
    assert worst < 1e-9, worst
    assert len(parts) >= 16                       # body, lid, spout and handle patches were hit


def test_exact_teapot_reports_its_proxy_and_residuals(hits):
    scene, surfs, h = hits
    s = surfs[0]
    assert s.kind == "teapot" and s.sagitta_px <= 0.0101 and s.segments[0] >= 8
    before, after = h.residual[0]
    assert before > 1e-7 and after < 1e-13
    ref = reference.render(scene, "exact", cache=False)
    assert ref.mapping["surfaces"][0]["kind"] == "teapot" and ref.mapping["unconverged"] == 0
    assert not ref.notes and ref.defined.all()


def test_exact_teapot_does_not_depend_on_the_grid_but_phong_converges_to_it():
    coarse = reference.render(teapot_scene(grid=4), "exact", cache=False)
    fine = reference.render(teapot_scene(grid=32), "exact", cache=False)
    both = (coarse.coverage > 0) & (fine.coverage > 0)
    assert (coarse.coverage != fine.coverage).sum() <= 2
    np.testing.assert_allclose(coarse.image[both], fine.image[both], rtol=0, atol=1e-12)
    errors = []
    for grid in (4, 8, 16, 32):
        scene = teapot_scene(grid=grid)
        img = lm.render(scene, "phong", precision="float64")
        vis = lm.visibility(scene)
        same = (vis.coverage == 1) & (fine.coverage == 1) & (vis.objects == fine.objects)
        errors.append(float(np.abs(img - fine.image)[same].mean()))
    # Phong's error falls about as 1/grid² (measured 4.4, 3.8, 4.9 per doubling at 96x72)
    assert errors[0] > 3 * errors[1] > 9 * errors[2] > 27 * errors[3], errors


def test_exact_teapot_faces_like_freeglut_under_two_sided_lighting():
    # freeglut's teapot winds clockwise outside: with two-sided lighting GL lights the
    # outside with the back material and -n, and so does the exact tier.
    scene = teapot_scene(grid=24, two_side=True)
    ref = reference.render(scene, "exact", cache=False)
    img = lm.render(scene, "phong", precision="float64")
    vis = lm.visibility(scene)
    same = (vis.coverage == 1) & (ref.coverage == 1)
    assert np.abs(img - ref.image)[same].mean() < 0.01
    # The outside is lit with -n, facing away from both lights: the back material's ambient
    # times the global ambient (0.2 · 0.2) alone, where one-sided lighting lights it.
    dark = lambda r: (np.abs(r.image[same] - 0.04).max(axis=1) < 1e-9).mean()  # noqa: E731
    assert dark(ref) > 0.6
    assert dark(reference.render(teapot_scene(grid=24), "exact", cache=False)) < 0.05


def test_physical_teapot_is_path_traced_on_its_proxy():
    scene = teapot_scene(width=32, height=24)
    ref = reference.render(scene, "physical", spp=4, cache=False)
    assert ref.integrator == "path" and "non-convex" in ref.mapping["why"]
    assert ref.mapping["tessellation"][0]["sagitta_px"] <= 0.0101
    assert np.isfinite(ref.image).all() and ref.image[ref.coverage > 0].mean() > 0.02


def test_a_hit_that_leaves_its_patch_is_solved_on_the_neighbour():
    # Points just past the rim/body seam (body patch 4 at u = 1e-4; the rim's row u = 1 is the
    # body's row u = 0), with rays started from a proxy triangle of the *rim*: Newton on the rim
    # lands on its polynomial extension (u > 1), which is not the surface; the hit must be
    # found again on the body.
    from reference import exact

    scene = lm.load_scene({"camera": {"width": 32, "height": 32}, "lights": [{}],
                           "objects": [{"shape": "teapot", "transform": [{"translate": [0.0, 0.0, -5.0]}]}]})
    s = reference.surfaces(scene)[0]
    n = s.segments[0]
    v = np.linspace(0.05, 0.95, 7)
    targets, normals = zip(*(bezier_oracle.point(4, 1e-4, vv) for vv in v))
    targets = np.array(targets) + [0.0, 0.0, -5.0]                 # eye space
    d = -np.array(normals)
    o = targets - 0.5 * d
    j = np.floor(v * (n - 1)).astype(int)
    prim = 2 * ((n - 2) * (n - 1) + j)                              # rim patch 0, last row of squares
    t, patch, u, vv, _n, ok, _b, _a = exact._teapot(s, o, d, np.full(len(v), 0.5), prim)
    assert ok.all() and (patch == 4).all()
    np.testing.assert_allclose(u, 1e-4, atol=1e-9)
    np.testing.assert_allclose(vv, v, atol=1e-9)
    np.testing.assert_allclose(o + t[:, None] * d, targets, atol=1e-9)


def test_part_masks_name_the_spout_and_the_handle(hits):
    scene, _surfs, h = hits
    masks = reference.part_masks(scene, hits=h)
    assert set(masks) == {"rim", "body", "lid", "bottom", "handle", "spout"}
    W = scene.camera.width
    cols = {k: np.nonzero(m)[1] for k, m in masks.items() if m.any()}
    # the spout points to +x (right of the image), the handle to -x (left)
    assert cols["spout"].mean() > 0.6 * W and cols["handle"].mean() < 0.4 * W
    total = sum(m.astype(int) for m in masks.values())
    assert total.max() == 1 and (total.astype(bool) <= (h.valid.reshape(total.shape))).all()
