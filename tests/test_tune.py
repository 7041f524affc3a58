"""`tune` (issue 12): the search space from the spec, the objective with failures, Optuna's storages shared by
worker processes (the journal file, and a real PostgreSQL started here), reproducibility, and a bad base recovered.

The world is a 15 s simulate2d drive (0.5 s per replay), generated once per session.
"""

from __future__ import annotations

import csv
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from sim_fixtures import make_sim_world

from app.commands.tune import postgres_driver
from app.entry import main
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.replay.params_files import load_params_file
from prism_loc.tuning.objective import FAILURE_PENALTY, RunScore, aggregate, metric_value, run_score
from prism_loc.tuning.report import TrialRow, render
from prism_loc.tuning.runs import Runs
from prism_loc.tuning.space import Infeasible, apply, search_space

ROOT = Path(__file__).resolve().parents[1]
# Debian's server binaries, of whichever major version apt installed (.ci/install_postgres.sh)
PG_BIN = max(Path("/usr/lib/postgresql").glob("*/bin"), default=Path("/usr/lib/postgresql/15/bin"),
             key=lambda p: int(p.parent.name) if p.parent.name.isdigit() else 0)  # fmt: skip


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_sim_world(tmp_path_factory, duration=15.0)


def tune_args(world, out: Path, *extra: str) -> list[str]:
    return [
        "tune", "--map", str(world.map_yaml), "--log", str(world.log_path), "--reference", "/ground_truth",
        "--out", str(out), *extra,
    ]  # fmt: skip


def spawn(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(ROOT / "launch.py"), *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(proc: subprocess.Popen) -> str:
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-2000:]
    return stdout


def read_trials(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- the search space and the objective, without Optuna -------------------------------------------------------


def test_space_from_spec_scales_and_groups():
    dims = {d.name: d for d in search_space(Laser2dParams, ["sigma_hit", "z_hit", "alpha1", "min_particles"])}
    # sigma_hit 0.005 .. 5 m: positive and 1000x, so log (the spec has no log flag: the rule decides, and says so)
    assert dims["sigma_hit"].log and "high / low >= 100" in dims["sigma_hit"].scale_reason
    assert (dims["sigma_hit"].low, dims["sigma_hit"].high) == (0.005, 5.0)
    assert not dims["z_hit"].log and dims["z_hit"].step == 0.01  # 0 .. 1 includes 0: linear, the slider's step
    assert "rot_noise_from_rot" in dims and not dims["rot_noise_from_rot"].log  # alpha1 is nav2's name
    assert dims["min_particles"].kind == "int" and dims["min_particles"].log
    group = {d.name for d in search_space(Laser2dParams, ["motion"])}
    assert group == {f"{k}_noise_from_{f}" for k, f in [("rot", "rot"), ("rot", "trans"), ("trans", "trans"),
                                                         ("trans", "rot"), ("strafe", "trans")]} | {"robot_model_type"}  # fmt: skip
    narrowed = search_space(Laser2dParams, ["max_particles=200:3000"])[0]
    assert (narrowed.low, narrowed.high) == (200, 3000)
    with pytest.raises(UserError, match=r"outside|inside the spec's range"):
        search_space(Laser2dParams, ["z_hit=0:2"])
    with pytest.raises(UserError, match="base_frame_id: a str parameter cannot be tuned"):
        search_space(Laser2dParams, ["base_frame_id"])


def test_bad_space_names_are_one_line_with_did_you_mean(world, tmp_path, capsys):
    with pytest.raises(UserError) as error:
        search_space(Laser2dParams, ["sigma_hitt", "sensr", "z_hit"])
    message = str(error.value)
    assert "sigma_hitt (did you mean sigma_hit?)" in message and "sensr (did you mean sensor?)" in message
    assert "\n" not in message
    code = main(tune_args(world, tmp_path / "bad", "--space", "sigma_hitt"))
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "did you mean sigma_hit?" in err


def test_cross_field_rule_is_infeasible_with_its_reason():
    with pytest.raises(Infeasible, match=r"min_particles \(3000\) must not exceed max_particles \(2000\)"):
        apply(Laser2dParams(), {"min_particles": 3000})
    assert apply(Laser2dParams(), {"sigma_hit": 0.1}).sigma_hit == 0.1


def test_failed_runs_score_the_penalty_not_dropped():
    ok = {"updates": 10, "reference": {"samples": 5}, "converged_at": 1.0, "position_error_m": {"all": {"rmse": 0.1}}}
    lost = {**ok, "converged_at": None}
    wrong = {**ok, "relocalization": {"commit_stamp": 3.0, "commit_check": {"right": False, "position_error_m": 4.0}}}
    objectives = ["position_rmse"]
    assert run_score(ok, objectives) == RunScore((0.1,))
    assert "did not converge" in run_score(lost, objectives).failure
    assert "wrong global commit (4.00 m off)" == run_score(wrong, objectives).failure
    assert "no filter update" in run_score({"updates": 0}, objectives).failure
    # mean over runs, a failure counted as the penalty: (0.1 + 1000) / 2
    assert aggregate([run_score(ok, objectives), run_score(lost, objectives)]) == ((0.1 + FAILURE_PENALTY) / 2,)
    assert metric_value({"yaw_error_rad": {"after_settle": {"max": 0.2}}}, "yaw_max_settled") == 0.2


def test_report_is_offline_with_the_pareto_front():
    rows = [
        TrialRow(0, "COMPLETE", (0.05, 1.2), {"sigma_hit": 0.1}, pareto=True),
        TrialRow(1, "COMPLETE", (0.03, 2.0), {"sigma_hit": 0.2}, pareto=True),
        TrialRow(2, "COMPLETE", (0.06, 2.5), {"sigma_hit": 0.3}),
        TrialRow(3, "COMPLETE", (FAILURE_PENALTY, FAILURE_PENALTY), {"sigma_hit": 4.0}, reason="did not converge"),
        TrialRow(4, "PRUNED", None, {"min_particles": 9}, reason="infeasible: min_particles ..."),
    ]
    page = render("t", rows, ["position_rmse", "update_time"], {"sigma_hit": 1.0}, "method", rows[1])
    assert "Pareto front" in page and "did not converge" in page and "infeasible" in page
    assert "<script" not in page and "src=" not in page and "http://" not in page.replace("http://www.w3.org", "")


# --- Optuna -----------------------------------------------------------------------------------------------------


@pytest.mark.slow  # two full studies; the workers' and storages' tests keep tune in the default suite
def test_seeded_run_is_reproducible_and_two_objectives_give_a_front(world, tmp_path):
    pytest.importorskip("optuna")
    space = ["--space", "sigma_hit", "z_hit", "--trials", "4", "--seed", "7", "--no-evaluate"]
    for name in ("a", "b"):
        assert main(tune_args(world, tmp_path / name, *space)) == 0
    a, b = read_trials(tmp_path / "a" / "trials.csv"), read_trials(tmp_path / "b" / "trials.csv")
    assert [(r["sigma_hit"], r["z_hit"], r["position_rmse"]) for r in a] == [
        (r["sigma_hit"], r["z_hit"], r["position_rmse"]) for r in b
    ]
    assert len(a) == 4
    two = ["--space", "sigma_hit", "--trials", "4", "--objectives", "error,update_time", "--no-evaluate"]
    assert main(tune_args(world, tmp_path / "pareto", *two)) == 0
    rows = read_trials(tmp_path / "pareto" / "trials.csv")
    assert "update_time" in rows[0] and any(r["best_or_pareto"] == "1" for r in rows)
    page = (tmp_path / "pareto" / "report.html").read_text()
    assert "Pareto front" in page and "<script" not in page


@pytest.mark.slow  # two full studies; the workers' and storages' tests keep tune in the default suite
def test_bad_base_is_recovered(world, tmp_path, capsys):
    """sigma_hit = 5.0 m (the spec's top, 25x the default: every beam looks likely): measured position rmse 0.079 m
    on this world against 0.015 m with the defaults (an update at every scan; 0.160 / 0.017 m with nav2's gate) (0.42 / 0.023 m on the world before simulate2d's clutter).
    Tuning sigma_hit alone for 8 trials (trial 0 is the bad base) measured rmse 0.0175 m; the bound asks
    for 60 % of the gap back."""
    pytest.importorskip("optuna")
    out = tmp_path / "recover"
    args = tune_args(world, out, "--space", "sigma_hit", "--set", "sigma_hit=5.0", "--trials", "8", "--seed", "0")
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "position rmse" in printed and "base" in printed  # evaluate of base and best, side by side
    runs = Runs([str(world.log_path)], str(world.map_yaml), "laser2d", Laser2dParams(), {"reference": "/ground_truth"})
    bad = metric_value(runs.metrics(runs.logs[0], P.replace(Laser2dParams(), sigma_hit=5.0), 0), "position_rmse")
    default = metric_value(runs.metrics(runs.logs[0], Laser2dParams(), 0), "position_rmse")
    best_params = load_params_file("laser2d", out / "best.yaml")  # best.yaml loads as evaluate loads it
    best = metric_value(runs.metrics(runs.logs[0], best_params, 0), "position_rmse")
    assert bad > 3 * default and default < 0.04, (bad, default)  # measured 0.079 vs 0.015 (issue 18's defaults)
    assert bad - best >= 0.6 * (bad - default), (bad, default, best)
    print(f"bad {bad:.4f} default {default:.4f} best {best:.4f}")
    assert (out / "report.html").is_file() and (out / "evaluate" / "best").is_dir()


def test_journal_storage_two_local_processes(world, tmp_path):
    optuna = pytest.importorskip("optuna")
    out = tmp_path / "shared"
    args = tune_args(world, out, "--space", "sigma_hit", "--trials", "3", "--no-evaluate")
    workers = [spawn(args), spawn(args)]
    for proc in workers:
        finish(proc)
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(out / "study.log")))
    study = optuna.load_study(study_name="tune", storage=storage)
    numbers = [t.number for t in study.trials]
    assert sorted(numbers) == list(range(6))
    assert len({t.user_attrs["worker"] for t in study.trials}) == 2
    assert len({t.params["sigma_hit"] for t in study.trials}) == 6  # per-trial seeds: no duplicated proposals
    # both workers start on an empty study: one base trial (number 0, the default), not one per worker
    assert [t.number for t in study.trials if t.user_attrs.get("base")] == [0]
    assert study.trials[0].params["sigma_hit"] == Laser2dParams().sigma_hit


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    pytest.importorskip("psycopg2", reason="psycopg2-binary (the test extra) is needed for --storage postgresql")
    if not (PG_BIN / "initdb").is_file():
        pytest.skip(f"PostgreSQL not installed ({PG_BIN}/initdb missing; .ci/install_postgres.sh installs it)")
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses root: run the cluster as Debian's postgres user
        if shutil.which("runuser") is None:
            pytest.skip("running as root without runuser: cannot start PostgreSQL as another user")
        try:
            import pwd

            pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no postgres user to run PostgreSQL as")
        as_user = ["runuser", "-u", "postgres", "--"]
    folder = Path(tempfile.mkdtemp(prefix="prism_pg_"))
    data = folder / "data"
    if as_user:
        shutil.chown(folder, "postgres", "postgres")
    port = _free_port()
    subprocess.run([*as_user, str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8"],
                   check=True, capture_output=True)  # fmt: skip
    options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c fsync=off"
    start = [*as_user, str(PG_BIN / "pg_ctl"), "-D", str(data), "-o", options, "-l", str(folder / "log"), "-w"]
    subprocess.run([*start, "start"], check=True, capture_output=True)
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*as_user, str(PG_BIN / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
                       capture_output=True)  # fmt: skip
        shutil.rmtree(folder, ignore_errors=True)


def test_postgres_two_workers_share_one_study(world, tmp_path, postgres_url):
    optuna = pytest.importorskip("optuna")
    common = ["--space", "sigma_hit", "z_hit", "--storage", postgres_url, "--study", "pg", "--no-evaluate"]
    workers = [spawn(tune_args(world, tmp_path / f"w{i}", *common, "--trials", "3")) for i in range(2)]
    started = time.monotonic()
    for proc in workers:
        finish(proc)
    assert time.monotonic() - started < 120
    study = optuna.load_study(study_name="pg", storage=postgres_driver(postgres_url))
    trials = study.trials
    assert len(trials) == 6 and len({t.number for t in trials}) == 6
    assert len({t.user_attrs["worker"] for t in trials}) == 2  # both workers contributed
    # --trials 0: no new trial, the folder's files from the study as it stands
    assert main(tune_args(world, tmp_path / "report", *common, "--trials", "0")) == 0
    best = load_params_file("laser2d", tmp_path / "report" / "best.yaml")
    for name, value in study.best_trial.params.items():
        assert getattr(best, name) == value
    assert len(read_trials(tmp_path / "report" / "trials.csv")) == 6


def test_workers_give_the_same_trials_and_best_as_one(world, tmp_path):
    """--workers 2: two processes share the journal; 4 trials (the base + 3 of TPE's 10 random startup trials, each
    drawn from --seed and its number) are the same trials one worker runs, so the same best.yaml, byte for byte."""
    pytest.importorskip("optuna")
    space = ["--space", "sigma_hit", "z_hit", "--trials", "4", "--seed", "3", "--no-evaluate"]
    assert main(tune_args(world, tmp_path / "one", *space)) == 0
    assert main(tune_args(world, tmp_path / "two", *space, "--workers", "2")) == 0
    one, two = read_trials(tmp_path / "one" / "trials.csv"), read_trials(tmp_path / "two" / "trials.csv")
    columns = ("number", "sigma_hit", "z_hit", "position_rmse")
    assert len(one) == 4 and [[r[c] for c in columns] for r in one] == [[r[c] for c in columns] for r in two]
    assert len({r["worker"] for r in two}) == 2 and os.getpid() not in {int(r["worker"].split(":")[1]) for r in two}
    assert (tmp_path / "one" / "best.yaml").read_bytes() == (tmp_path / "two" / "best.yaml").read_bytes()
