"""The cores never import the web layer: every module under prism_loc/ imports without viser or app/ (issue 19)."""

import json
import os
import pkgutil
import subprocess
import sys

import prism_loc


def test_every_core_module_imports_without_viser_or_the_app():
    modules = sorted(m.name for m in pkgutil.walk_packages(prism_loc.__path__, "prism_loc."))
    # the replay package (issue 19's house) is found where docs/architecture.md says it is
    assert {"prism_loc.replay.session", "prism_loc.replay.inputs", "prism_loc.replay.topics"} <= set(modules)
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(json.loads(done.stdout))
    assert set(modules) <= loaded  # the imports really ran
    assert not {name for name in loaded if name == "viser" or name.startswith(("viser.", "app.")) or name == "app"}


def test_importing_the_cores_makes_openmp_threads_wait_passively_unless_the_user_said_otherwise():
    # Spinning OpenMP threads cost laser2d's sensor kernel 5x its CPU on a busy machine (prism_loc/__init__.py).
    code = "import os, prism_loc.laser2d; print(os.environ['OMP_WAIT_POLICY'])"
    base = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    for env, expected in ((base, "passive"), ({**base, "OMP_WAIT_POLICY": "active"}, "active")):
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
        assert done.stdout.strip() == expected
