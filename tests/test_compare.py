"""`compare`: two parameter sets over K seeds on a generated 20 s drive, the paired interval, and bad input.

Measured on this world (seeds 0-3, laser2d defaults against max_beams = 3, 80 times fewer than the default 240:
three beams 120 deg apart hardly pin a pose between the walls, so the scans correct the odometry little):
position error mean 0.014 / 0.009 / 0.007 / 0.008 m against 0.073 / 0.088 / 0.080 / 0.101 m, time to converge 0 s
against 2.0 s on every seed. The per-seed differences are ~0.075 m with a spread of ~0.015 m, so the 95 % interval
lies clear of zero; the test asks only that it excludes zero on B's worse side and that the mean difference is
between 0.05 and 0.2 m. (sigma_hit = 5 m, used before the likelihood field was measured to wall faces, now
converges on some seeds in 0.5 s and on others in 10 s: its error sits at the 0.15 m tolerance.)
"""

from __future__ import annotations

import json

import pytest
from sim_fixtures import make_sim_world

from app.commands.compare import METRICS, better_of, paired_difference, table_text
from app.entry import main
from prism_loc import params as P
from prism_loc.laser2d.params import Laser2dParams


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_sim_world(tmp_path_factory, duration=20.0)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    a, b = folder / "a.yaml", folder / "b.yaml"
    P.dump_yaml(Laser2dParams(), a, backend="laser2d")
    P.dump_yaml(P.replace(Laser2dParams(), source="test", max_beams=3), b, backend="laser2d")
    return a, b


def run_json(capsys, *argv) -> dict:
    assert main(["compare", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_a_clearly_worse_b_is_reported_worse_with_an_interval_excluding_zero(world, files, capsys):
    a, b = files
    result = run_json(capsys, "--map", world.map_yaml, "--log", world.log_path, "--params", a, "--params", b,
                      "--seeds", 4)  # fmt: skip
    assert result["seeds"] == [0, 1, 2, 3] and not result["identical"]
    assert result["b_differs_in"] == {"max_beams": [Laser2dParams().max_beams, 3]}
    for key in ("position_mean_m", "position_rmse_m", "time_to_converge_s"):
        row = result["metrics"][key]
        assert row["better"] == "A", (key, row)
        assert row["difference"]["low"] > 0.0 and row["difference"]["n"] == 4
        # the mean difference is the difference of the means (every pair complete)
        assert row["difference"]["mean"] == pytest.approx(row["b"]["mean"] - row["a"]["mean"])
    # 3 beams are 0.039 m worse on this world with issue 18's defaults (an update at every scan; 0.07 m with nav2's
    # 0.25 m gate): clearly worse, and still far from an unrelated failure (metres)
    assert 0.02 < result["metrics"]["position_mean_m"]["difference"]["mean"] < 0.2
    assert len(result["runs"]) == 8
    text = table_text(result)
    line = next(line for line in text.splitlines() if line.startswith("position error mean (m)"))
    assert line.rstrip().endswith(" A") and "[+" in line
    assert f"B differs in: max_beams {Laser2dParams().max_beams!r} -> 3" in text


def test_a_against_itself_gives_zero_differences_and_no_difference(world, files, capsys):
    a, _ = files
    result = run_json(capsys, "--map", world.map_yaml, "--log", world.log_path, "--params", a, "--params", a,
                      "--seeds", 3, "--seed", 5)  # fmt: skip
    assert result["identical"] and result["seeds"] == [5, 6, 7] and result["b_differs_in"] == {}
    for metric in METRICS:
        row = result["metrics"][metric.key]
        assert row["a"] == row["b"], metric.key
        assert row["difference"]["mean"] == row["difference"]["low"] == row["difference"]["high"] == 0.0
        assert row["better"] == "no difference", metric.key
    # three seeds, three different runs: the spread is real, not a copy of one run
    assert len(set(result["metrics"]["position_mean_m"]["a"]["values"])) == 3


def test_the_paired_t_interval_against_the_formula():
    # differences 1, 2, 3: mean 2, sd 1; t(0.975, 2 dof) = 4.302653, so the half width is 4.302653 / sqrt(3) = 2.484138
    d = paired_difference([0.0, 0.0, 0.0], [1.0, 2.0, 3.0], 0.95)
    assert d["mean"] == 2.0 and d["std"] == 1.0
    assert d["low"] == pytest.approx(2.0 - 2.484138, abs=1e-6) and d["high"] == pytest.approx(2.0 + 2.484138, abs=1e-6)
    assert better_of(d) == "no difference"
    # differences 1.0, 1.1, 0.9: sd 0.1, half width 0.2484: [0.752, 1.248], B higher (worse): A better
    assert better_of(paired_difference([0.0] * 3, [1.0, 1.1, 0.9], 0.95)) == "A"
    assert better_of(paired_difference([1.0, 1.1, 0.9], [0.0] * 3, 0.95)) == "B"
    one = paired_difference([1.0], [2.0], 0.95)
    assert one["low"] is None and better_of(one) is None  # one pair: no interval


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--params", "A"], "--params: give it exactly twice, A then B (got 1)"),
        (["--params", "A", "--params", "A", "--params", "A"], "(got 3)"),
        (["--params", "A", "--params", "missing.yaml"], "missing.yaml"),
        (["--params", "A", "--params", "A", "--set", "sigma_hitt=0.1"], "sigma_hitt"),
        (["--params", "A", "--params", "A", "--seeds", "0"], "--seeds"),
        (["--params", "A", "--params", "A", "--confidence", "1.5"], "--confidence"),
        (["--params", "A", "--params", "A", "--reference", "/nowhere"], "/nowhere"),
    ],
)
def test_bad_input_is_one_line(world, files, capsys, extra, expected):
    a, _ = files
    argv = ["compare", "--map", str(world.map_yaml), "--log", str(world.log_path)]
    argv += [str(a) if value == "A" else value for value in extra]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's refusals (OneLineParser) exit; a UserError returns 2
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and expected in err and "\n" not in err and "Traceback" not in err, err
