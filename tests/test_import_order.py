"""Any import order works (docs/design.md §6): ``import drjit``, ``import mitsuba`` (with
or without ``mi.set_variant``) and then localmodel, reference or compare render correctly
on a machine whose system LLVM is too old for Dr.Jit 1.5; where that cannot work, importing
localmodel raises one ImportError that says how to fix it, and never aborts.

Each order runs in a fresh interpreter. Dr.Jit opens its libLLVM when drjit is first
imported, so what matters is shadecmp's start-up hook (``shadecmp-llvm.pth`` in
site-packages, setup.py), which sets ``DRJIT_LIBLLVM_PATH`` before any import.
"""

from __future__ import annotations

import glob
import os
import site
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import localmodel as lm
from localmodel import _llvm

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SYSTEM_OLD_LLVM = sorted(p for p in glob.glob("/usr/lib/*/libLLVM-1[56].so*") + glob.glob("/usr/lib/llvm-1[56]/lib/libLLVM*.so*")
                         if os.path.isfile(p))
"""A system libLLVM that Dr.Jit 1.5 accepts (>= 15) but cannot use (< 17): Debian 12's LLVM 15."""

RENDER = textwrap.dedent("""
    import sys
    import numpy as np
    import localmodel as lm
    scene = lm.load_scene("seed-example-2", slices=16, stacks=16)
    doc = scene.document
    doc["camera"]["width"], doc["camera"]["height"] = 40, 30
    np.save(sys.argv[1], lm.render(scene.edited(doc), mode="phong"))
""")

ORDERS = {
    "localmodel first": "",
    "drjit first": "import drjit",
    "mitsuba first": "import mitsuba",
    "mitsuba with its variant first": "import mitsuba as mi; mi.set_variant('llvm_ad_rgb')",
    "drjit and mitsuba, then reference": "import drjit, mitsuba; import reference",
    "mitsuba, then compare": "import mitsuba; import compare.analysis",
}


def clean_env(**extra) -> dict:
    """This process's environment without DRJIT_LIBLLVM_PATH (set here by the hook) and
    PYTHONPATH (a checkout put first), so that each subprocess starts as a user's
    interpreter would."""
    env = {k: v for k, v in os.environ.items() if k not in (_llvm.ENV, "PYTHONPATH")}
    env.update(extra)
    return env


def expected_image() -> np.ndarray:
    scene = lm.load_scene("seed-example-2", slices=16, stacks=16)
    doc = scene.document
    doc["camera"]["width"], doc["camera"]["height"] = 40, 30
    return lm.render(scene.edited(doc), mode="phong")


def hook_path() -> str | None:
    for d in [*site.getsitepackages(), site.getusersitepackages()]:
        if os.path.isfile(os.path.join(d, _llvm.HOOK)):
            return os.path.join(d, _llvm.HOOK)
    return None


def test_the_start_up_hook_is_installed_beside_the_package():
    assert hook_path(), (f"{_llvm.HOOK} is not in site-packages ({site.getsitepackages()}): this environment was "
                         "installed before the hook existed; reinstall with pip install -e .")


@pytest.mark.parametrize("order", list(ORDERS), ids=list(ORDERS))
def test_every_import_order_renders_the_same_image(order, tmp_path):
    out = tmp_path / "image.npy"
    r = subprocess.run([sys.executable, "-c", ORDERS[order] + "\n" + RENDER, str(out)], env=clean_env(),
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{order}: exit {r.returncode} (−6 or 134: an abort)\n{r.stderr[-3000:]}"
    np.testing.assert_allclose(np.load(out), expected_image(), rtol=0, atol=1e-6)


def test_the_hook_sets_the_variable_to_the_bundled_libllvm_and_never_over_the_users(tmp_path):
    show = "import os; print(os.environ.get('DRJIT_LIBLLVM_PATH'))"
    r = subprocess.run([sys.executable, "-c", show], env=clean_env(), cwd=tmp_path, capture_output=True, text=True)
    assert r.stdout.strip() == _llvm.bundled_libllvm() and os.path.isfile(r.stdout.strip())
    r = subprocess.run([sys.executable, "-c", show], env=clean_env(DRJIT_LIBLLVM_PATH="/the/users/own/libLLVM.so"),
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.stdout.strip() == "/the/users/own/libLLVM.so"


def test_the_bundled_libllvm_is_recent_enough():
    lib = _llvm.bundled_libllvm()
    assert lib is not None, "karellen-llvm-core's libLLVM not found"
    import drjit

    version = drjit.detail.llvm_version()
    assert version[0] >= _llvm.MIN_VERSION
    assert os.path.realpath(_llvm.loaded_libllvm(version)) == os.path.realpath(lib)     # Mesa may map its own too


# ---- Where it cannot work: one sentence, never an abort -------------------------------------

needs_old_llvm = pytest.mark.skipif(not SYSTEM_OLD_LLVM, reason="no system libLLVM 15 or 16 on this machine")


@needs_old_llvm
def test_an_old_llvm_really_aborts_dr_jit_so_the_check_is_not_idle(tmp_path):
    """The crash the check prevents: Dr.Jit's own minimum() on LLVM 15 kills the interpreter."""
    code = ("import drjit as dr\nfrom drjit.llvm import Float\n"
            "print(dr.minimum(Float([1.0, 2.0]), Float(1.5) + Float([0.0, 0.0])))")
    r = subprocess.run([sys.executable, "-c", code], env=clean_env(DRJIT_LIBLLVM_PATH=SYSTEM_OLD_LLVM[0]),
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode in (-6, 134), (r.returncode, r.stderr[-2000:])
    assert "Cannot select" in r.stderr


@needs_old_llvm
def test_a_users_old_llvm_gives_an_import_error_that_says_how_to_fix_it(tmp_path):
    for first in ("", "import drjit\n", "import mitsuba as mi; mi.set_variant('llvm_ad_rgb')\n"):
        r = subprocess.run([sys.executable, "-c", first + RENDER, str(tmp_path / "x.npy")],
                           env=clean_env(DRJIT_LIBLLVM_PATH=SYSTEM_OLD_LLVM[0]), cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 1, (first, r.returncode, r.stderr[-2000:])
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith("ImportError: Dr.Jit loaded LLVM 15") or last.startswith("ImportError: Dr.Jit loaded LLVM 1")
        assert f"as DRJIT_LIBLLVM_PATH={SYSTEM_OLD_LLVM[0]} says" in last
        assert f"set DRJIT_LIBLLVM_PATH={_llvm.bundled_libllvm()} (or unset it)" in last


def without_the_hook():
    """``python -S`` with site-packages and the source tree on PYTHONPATH: the packages import,
    but no .pth file runs (as after an install that left the hook out)."""
    paths = [p for p in site.getsitepackages() if os.path.isdir(p)] + [REPO]
    return clean_env(PYTHONPATH=os.pathsep.join(paths))


@needs_old_llvm
def test_without_the_hook_localmodel_first_still_works_and_drjit_first_is_refused_in_one_sentence(tmp_path):
    env = without_the_hook()
    out = tmp_path / "a.npy"
    r = subprocess.run([sys.executable, "-S", "-c", RENDER, str(out)], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    np.testing.assert_allclose(np.load(out), expected_image(), rtol=0, atol=1e-6)

    r = subprocess.run([sys.executable, "-S", "-c", "import drjit\n" + RENDER, str(out)], env=env, cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
    last = r.stderr.strip().splitlines()[-1]
    assert "because drjit (or mitsuba) was imported before localmodel without shadecmp's start-up hook" in last
    assert f"start Python with DRJIT_LIBLLVM_PATH={_llvm.bundled_libllvm()}" in last and _llvm.HOOK in last
    assert last.count(". ") == 0 and last.endswith("site-packages.")        # one sentence


def test_a_variant_chosen_before_is_kept_when_supported_and_refused_in_one_sentence_otherwise(tmp_path):
    keep = "import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); import localmodel; localmodel.render; print(mi.variant())"
    r = subprocess.run([sys.executable, "-c", keep], env=clean_env(), cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "llvm_ad_rgb", r.stderr[-2000:]
    for other in ("scalar_rgb", "llvm_ad_spectral"):
        code = f"import mitsuba as mi; mi.set_variant('{other}'); import localmodel; localmodel.render"
        r = subprocess.run([sys.executable, "-c", code], env=clean_env(), cwd=tmp_path, capture_output=True, text=True)
        assert r.returncode == 1
        last = r.stderr.strip().splitlines()[-1]
        assert last == (f"ImportError: localmodel runs in Mitsuba's llvm_ad_rgb or cuda_ad_rgb variant, but mitsuba's "
                        f"variant is '{other}', selected before localmodel's renderer was loaded: call "
                        "mi.set_variant('llvm_ad_rgb') before using localmodel (or load its renderer first: import "
                        "localmodel.shading), and use mi.variant_context(...) for code of your own that needs another "
                        "variant.")


# ---- Fresh environments: pip install . and pip install -e . ---------------------------------

def fresh_venv(folder, editable: bool) -> str:
    """A new virtualenv with shadecmp installed from this tree (``pip install [-e] .``, no
    dependencies), seeing this environment's dependencies through a path file."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = os.path.join(folder, "bin", "python")
    purelib = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    with open(os.path.join(purelib, "_shadecmp_test_deps.pth"), "w") as f:   # dependencies only: no hook runs there
        f.write("\n".join(p for p in site.getsitepackages() if os.path.isdir(p)) + "\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
                        *(["-e"] if editable else []), REPO], capture_output=True, text=True, env=clean_env())
    assert r.returncode == 0, r.stderr[-3000:]
    assert os.path.isfile(os.path.join(purelib, _llvm.HOOK)), os.listdir(purelib)
    return python


@pytest.mark.slow
@pytest.mark.parametrize("editable", [False, True], ids=["pip install .", "pip install -e ."])
def test_in_a_fresh_environment_every_import_order_works(editable, tmp_path):
    python = fresh_venv(tmp_path / "venv", editable)
    where = subprocess.run([python, "-c", "import localmodel; print(localmodel.__file__)"], env=clean_env(),
                           cwd=tmp_path, capture_output=True, text=True)
    assert where.returncode == 0, where.stderr[-2000:]
    assert where.stdout.startswith(REPO) == editable, where.stdout     # the tree itself, or an installed copy
    for order, first in ORDERS.items():
        out = tmp_path / "image.npy"
        r = subprocess.run([python, "-c", first + "\n" + RENDER, str(out)], env=clean_env(), cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{order}: exit {r.returncode}\n{r.stderr[-3000:]}"
        np.testing.assert_allclose(np.load(out), expected_image(), rtol=0, atol=1e-6)
