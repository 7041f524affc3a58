"""prism_loc.mcl is shared by the MCL backends, so it must not import any of them (issue 9)."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import prism_loc.mcl

BACKEND_PACKAGES = ("prism_loc.laser2d", "prism_loc.ndt3d", "prism_loc.fusion3d")


def test_mcl_and_each_of_its_modules_import_no_backend():
    modules = ["prism_loc.mcl"] + [f"prism_loc.mcl.{m.name}" for m in pkgutil.iter_modules(prism_loc.mcl.__path__)]
    assert {"prism_loc.mcl.motion", "prism_loc.mcl.resample", "prism_loc.mcl.recovery", "prism_loc.mcl.filter"} <= set(
        modules
    )
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out)
    assert set(modules) <= set(loaded)  # the imports really ran
    leaked = [m for m in loaded if any(m == b or m.startswith(b + ".") for b in BACKEND_PACKAGES)]
    assert leaked == []
