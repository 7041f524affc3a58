"""evo (MichaelGrupp/evo) reads evaluate's reference.tum and trajectory.tum as they are: `evo_ape tum reference.tum
trajectory.tum`, with no alignment (evo's default: neither -a nor -s), reports the position RMSE metrics.json has.

Why they agree to well under 1 mm: evo pairs each trajectory stamp with the reference stamp nearest to it (within
its default 0.01 s) while metrics.json interpolates the reference there; in the generated world every scan stamp
(10 Hz) is also a /ground_truth stamp (30 Hz, the same clock), so both compare the same pairs. The drive is planar
(z = 0 on both sides), so evo's 3D translation error is the planar position error.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from sim_fixtures import make_sim_world
from test_evaluate import _run  # the command parsed and run as on the command line

from prism_loc.evaluation.tum import read_tum

pytest.importorskip("evo", reason="evo is not installed (pip install evo; it is in the test extra)")


def _evo_ape() -> list[str]:
    """The evo_ape console script pip installed beside this interpreter, else its entry point run by it."""
    script = Path(sys.executable).with_name("evo_ape")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from evo.cli.entry_points import ape; sys.exit(ape())"]


def test_evo_ape_rmse_is_the_metrics_position_rmse(tmp_path_factory, tmp_path) -> None:
    world = make_sim_world(tmp_path_factory)
    out = tmp_path_factory.mktemp("eval_evo")
    metrics = _run(world, out)
    reference, trajectory = read_tum(out / "reference.tum"), read_tum(out / "trajectory.tum")
    assert np.isin(trajectory.stamps, reference.stamps).all()  # the same pairs either way (module docstring)
    results = tmp_path / "ape.zip"
    # evo writes its settings under ~/.evo on first use: a home of the test's own keeps the user's untouched
    env = {**os.environ, "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    command = [*_evo_ape(), "tum", "reference.tum", "trajectory.tum", "--save_results", str(results)]
    run = subprocess.run(command, cwd=out, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "(not aligned)" in run.stdout
    with zipfile.ZipFile(results) as archive:
        stats = json.loads(archive.read("stats.json"))
        errors = np.load(archive.open("error_array.npy"))
    assert len(errors) == metrics["poses"] == metrics["position_error_m"]["all"]["count"]
    assert stats["rmse"] == pytest.approx(metrics["position_error_m"]["all"]["rmse"], abs=1e-3)
    assert stats["rmse"] == pytest.approx(metrics["translation_error_m"]["all"]["rmse"], abs=1e-3)
    assert stats["max"] == pytest.approx(metrics["position_error_m"]["all"]["max"], abs=1e-3)
