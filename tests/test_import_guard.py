"""The cores never import the web layer: every module under prism_loc/ imports without viser or app/ (issue 19)."""

import json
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
