"""shadecmp's start-up hook: ``shadecmp-llvm.pth`` in site-packages (everything else is in
pyproject.toml).

Dr.Jit opens its libLLVM when ``drjit`` is first imported, so ``DRJIT_LIBLLVM_PATH`` must
be set before that, whatever the user imports first (``import mitsuba`` too). A ``.pth``
file in site-packages whose line starts with ``import`` is run by Python's :mod:`site` at
every start-up; this one loads ``localmodel/_llvm.py`` by its path (without importing
localmodel, which imports Dr.Jit) and calls ``configure()``, which sets the variable to the
libLLVM of ``karellen-llvm-core`` unless it is set already. It never fails start-up: an
error leaves the variable alone, and ``import localmodel`` then says what to do.

Installed by both kinds of install:

- ``pip install .``: :class:`BuildPy` puts the file at the root of ``build_lib``, which is
  the root of the wheel, which is site-packages.
- ``pip install -e .``: setuptools' editable wheel (PEP 660) keeps only the packages'
  mapping, so :class:`EditableWheel` adds the file (and its RECORD line) to the wheel it built.
"""

from __future__ import annotations

import base64
import hashlib
import os
import zipfile

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.editable_wheel import editable_wheel

PTH_NAME = "shadecmp-llvm.pth"
PTH = (
    "# shadecmp: point DRJIT_LIBLLVM_PATH at karellen-llvm-core's libLLVM before anything imports drjit "
    "(localmodel/_llvm.py; never over a value already set)\n"
    "import os, sys; exec(\"try:\\n import importlib.util as u\\n if 'DRJIT_LIBLLVM_PATH' not in os.environ:\\n"
    "  s = u.find_spec('localmodel')\\n"
    "  p = os.path.join(list(s.submodule_search_locations)[0], '_llvm.py')\\n"
    "  m = u.module_from_spec(u.spec_from_file_location('_shadecmp_llvm_hook', p))\\n"
    "  m.__spec__.loader.exec_module(m)\\n  m.configure()\\nexcept Exception:\\n pass\\n\")\n"
)


class BuildPy(build_py):
    """build_py that also writes the start-up hook at the root of ``build_lib``."""

    def run(self):
        super().run()
        if not self.editable_mode:
            target = os.path.join(self.build_lib, PTH_NAME)
            with open(target, "w", encoding="utf-8") as f:
                f.write(PTH)

    def get_outputs(self, include_bytecode=True):
        outputs = super().get_outputs(include_bytecode)
        return outputs if self.editable_mode else [*outputs, os.path.join(self.build_lib, PTH_NAME)]


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}\n"


class EditableWheel(editable_wheel):
    """editable_wheel that adds the start-up hook (and its RECORD line) to the wheel."""

    def run(self):
        super().run()
        data = PTH.encode("utf-8")
        for name in os.listdir(self.dist_dir):
            if not (name.endswith(".whl") and ".editable-" in name):
                continue
            path = os.path.join(self.dist_dir, name)
            with zipfile.ZipFile(path) as old:
                entries = [(i, old.read(i.filename)) for i in old.infolist()]
            if any(i.filename == PTH_NAME for i, _ in entries):
                continue
            tmp = path + ".tmp"
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as new:
                new.writestr(PTH_NAME, data)
                for info, content in entries:
                    if info.filename.endswith(".dist-info/RECORD"):
                        content += _record_line(PTH_NAME, data).encode()
                    new.writestr(info, content)
            os.replace(tmp, path)


setup(cmdclass={"build_py": BuildPy, "editable_wheel": EditableWheel})
