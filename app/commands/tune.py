"""`tune`: search a backend's parameters against a reference with Optuna, over every log and K seeds.

The search space comes from the parameter spec (`prism_loc.tuning.space`), the objective from evaluate's metrics
(`prism_loc.tuning.objective`: a failed run scores FAILURE_PENALTY, it is not dropped). Optuna's TPE sampler
proposes (its multi-objective form for `--objectives error,update_time`), seeded per trial from `--seed` and the
trial's number: one worker given the same command proposes the same trials, and workers sharing a study (trial
numbers are unique in the storage) propose different ones.

Storage: Optuna's journal file in OUT (`study.log`, a file lock makes it safe for several local processes), or
`--storage postgresql://user@host/db` (any SQLAlchemy URL Optuna takes) for workers on many machines. The study
remembers what it tunes (backend, objectives, space, base parameters): a worker with another configuration is
refused instead of mixing two searches. `--trials 0` runs nothing and writes OUT's files from the study as it is.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from app import arg_types
from app.commands.tune_outputs import compare, write_outputs
from app.extras import require
from app.topic_option import named_topics
from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.io.output_folder import output_folder
from prism_loc.replay.params_files import backend_params
from prism_loc.tuning.objective import METRICS, UPDATE_TIME, aggregate
from prism_loc.tuning.runs import Runs
from prism_loc.tuning.space import Dimension, Infeasible, apply, search_space

HELP = "tune parameters against a reference with Optuna (TPE): best.yaml, trials.csv, report.html"
CONFIG_ATTR = "prism_loc_tune"  # the study's user attribute recording what it tunes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", help="map (Nav2 map.yaml or .pcd); default: the log's /map")
    parser.add_argument("--log", action="append", required=True, help="a log to score on (repeatable)")
    parser.add_argument("--reference", help="reference pose topic (default /ground_truth when the log has it)")
    parser.add_argument("--backend", default="laser2d", help="estimator backend (default laser2d)")
    parser.add_argument("--params", help="base parameter YAML (ours or nav2's); default the backend's defaults")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a base parameter")
    parser.add_argument("--topic", action="append", default=[], metavar="ROLE=TOPIC", help="name a role's topic")
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="sampler seed and first run seed (default 0)")
    parser.add_argument(
        "--space",
        nargs="+",
        required=True,
        metavar="NAME",
        help="parameters (ours or nav2's names), groups, or NAME=LOW:HIGH to narrow a spec range",
    )
    parser.add_argument("--objective", default="position_rmse", choices=METRICS, help="error metric (position_rmse)")
    parser.add_argument(
        "--objectives",
        choices=("error", f"error,{UPDATE_TIME}"),
        default="error",
        help="error alone, or error,update_time (median update time, ms) for a Pareto front",
    )
    parser.add_argument("--trials", type=int, default=20, help="trials this worker runs (default 20; 0: report only)")
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="run the trials in N processes on this machine sharing the study (default 1)",
    )
    parser.add_argument("--timeout", type=arg_types.positive_seconds, help="start no trial after S seconds")
    parser.add_argument("--seeds", type=int, default=1, metavar="K", help="seeds per log and trial (default 1)")
    parser.add_argument("--storage", help="postgresql://... (shared) or a journal file path; default OUT/study.log")
    parser.add_argument("--study", default="tune", help="study name in the storage (default tune)")
    parser.add_argument("--global", dest="global_localization", action="store_true", help="runs localize globally")
    parser.add_argument("--no-evaluate", action="store_true", help="skip evaluate of the best and base sets")
    parser.add_argument("--out", required=True, help="output folder (created)")
    arg_types.add_initial_pose(parser)


def _optuna() -> Any:
    require("tune", "optuna")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def trial_seeded_sampler(optuna: Any, seed: int, multi: bool, first: dict[str, Any]) -> Any:
    """TPE, re-seeded before every trial from (seed, trial number): reproducible on one worker, distinct across
    workers of one study. constant_liar keeps parallel workers from crowding around one running trial.

    Trial 0 proposes `first` (the base set). Keyed on the number the storage hands out atomically, so workers
    starting together cannot both make a base trial, as a check for "no trials yet, enqueue it" lets them."""
    import numpy as np

    class TrialSeeded(optuna.samplers.BaseSampler):
        def __init__(self) -> None:
            self._inner = self._make(0)

        @staticmethod
        def _make(number: int) -> Any:
            derived = int(np.random.SeedSequence([seed, number]).generate_state(1)[0])
            return optuna.samplers.TPESampler(seed=derived, constant_liar=True, multivariate=not multi)

        def before_trial(self, study: Any, trial: Any) -> None:
            self._inner = self._make(trial.number)
            self._inner.before_trial(study, trial)

        def infer_relative_search_space(self, study: Any, trial: Any) -> Any:
            return self._inner.infer_relative_search_space(study, trial)

        def sample_relative(self, study: Any, trial: Any, search_space: Any) -> Any:
            if trial.number == 0:
                return {}
            return self._inner.sample_relative(study, trial, search_space)

        def sample_independent(self, study: Any, trial: Any, name: str, distribution: Any) -> Any:
            if trial.number == 0 and name in first:
                return first[name]
            return self._inner.sample_independent(study, trial, name, distribution)

        def after_trial(self, study: Any, trial: Any, state: Any, values: Any) -> None:
            self._inner.after_trial(study, trial, state, values)

    return TrialSeeded()


def open_storage(optuna: Any, storage: str | None, out: Path) -> tuple[Any, str]:
    if storage is None or "://" not in storage:
        path = Path(storage) if storage else out / "study.log"
        journal = optuna.storages.journal
        return optuna.storages.JournalStorage(journal.JournalFileBackend(str(path))), f"journal file {path}"
    shown = storage.split("@")[-1]  # no password in what is printed
    storage = postgres_driver(storage)
    for attempt in range(5):  # workers starting together race to create the tables
        try:
            return optuna.storages.RDBStorage(storage, engine_kwargs={"pool_pre_ping": True}), shown
        except ImportError as exc:
            raise UserError(f"--storage {shown}: a driver is missing ({exc}); pip install psycopg2-binary") from None
        except Exception as exc:  # noqa: BLE001 - SQLAlchemy's errors: connection refused, a table creation race
            if attempt == 4:
                raise UserError(f"--storage {shown}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
            time.sleep(0.5 + attempt)
    raise AssertionError("unreachable")


def postgres_driver(url: str) -> str:
    """SQLAlchemy 2.1 reads postgresql:// as psycopg (3); with only psycopg2-binary installed, name that driver."""
    scheme, sep, rest = url.partition("://")
    if scheme not in ("postgresql", "postgres"):
        return url
    try:
        import psycopg  # noqa: F401

        return url
    except ImportError:
        return f"postgresql+psycopg2{sep}{rest}"


def base_values(base: Any, dims: tuple[Dimension, ...]) -> dict[str, Any]:
    return {d.name: getattr(base, d.name) for d in dims}


def suggest(trial: Any, dims: tuple[Dimension, ...]) -> dict[str, Any]:
    values = {}
    for d in dims:
        if d.choices is not None:
            values[d.name] = trial.suggest_categorical(d.name, list(d.choices))
        elif d.kind == "int":
            values[d.name] = trial.suggest_int(d.name, int(d.low), int(d.high), log=d.log, step=d.step or 1)
        else:
            values[d.name] = trial.suggest_float(d.name, d.low, d.high, log=d.log, step=d.step)
    return values


def open_study(optuna: Any, storage: Any, name: str, config: dict[str, Any], sampler: Any) -> Any:
    directions = ["minimize"] * len(config["objectives"])
    try:
        study = optuna.create_study(
            storage=storage, study_name=name, directions=directions, sampler=sampler, load_if_exists=True
        )
    except ValueError as exc:  # an existing study with other directions
        raise UserError(f"--study {name}: {exc}") from None
    recorded = study.user_attrs.get(CONFIG_ATTR)
    if recorded is None:
        study.set_user_attr(CONFIG_ATTR, config)
    elif recorded != config:
        differ = sorted(k for k in {*recorded, *config} if recorded.get(k) != config.get(k))
        raise UserError(
            f"--study {name}: the study in this storage tunes another configuration ({', '.join(differ)} differ); "
            "give another --study or the same options"
        )
    return study


def prepare(args: argparse.Namespace) -> tuple[Any, Any, Any, Runs, list[int], list[str], str]:
    """(optuna, study, dims, runs, seeds, objectives, where the study is) of the command's options, the logs opened
    and checked."""
    spec = backend_spec(args.backend)
    base = backend_params(args.backend, args.params, args.set)
    dims = search_space(spec.Params, args.space)
    objectives = [args.objective] + ([UPDATE_TIME] if args.objectives != "error" else [])
    pose = arg_types.initial_pose_values(args.initial_pose, False)
    if pose is not None and args.global_localization:
        raise UserError("--initial-pose and --global: give a pose or search for one, not both")
    optuna = _optuna()
    out = output_folder(args.out)
    topics = named_topics(args.topic)
    if args.reference:  # else found as evaluate and compare find it (/ground_truth); Runs refuses a log without
        topics["reference"] = args.reference
    runs = Runs(args.log, args.map, args.backend, base, topics, args.global_localization, pose)
    runs.open_all()
    seeds = [min(args.seed + k, arg_types.MAX_SEED) for k in range(args.seeds)]
    config = {
        "backend": args.backend,
        "objectives": objectives,
        "space": [d.describe() for d in dims],
        "base": P.to_mapping(base),
        "seeds": args.seeds,
        "logs": [Path(log).name for log in args.log],
    }
    storage, where = open_storage(optuna, args.storage, out)
    sampler = trial_seeded_sampler(optuna, args.seed, len(objectives) > 1, base_values(base, dims))
    study = open_study(optuna, storage, args.study, config, sampler)
    return optuna, study, dims, runs, seeds, objectives, where


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1 or args.trials < 0 or args.workers < 1:
        raise UserError("--seeds: expected >= 1, --trials >= 0 and --workers >= 1")
    optuna, study, dims, runs, seeds, objectives, where = prepare(args)
    out, base = Path(args.out), runs.base
    print(f"study {args.study} in {where}: {len(study.trials)} trials so far", file=sys.stderr)
    for d in dims:
        print(f"  {d.describe()}", file=sys.stderr)
    if args.workers > 1:
        interrupted = in_processes(args)
    else:
        interrupted = optimise(optuna, study, args, dims, base, runs, seeds, objectives)
    best = write_outputs(optuna, study, out, args, dims, base, objectives)
    if best is not None and not args.no_evaluate:
        print(compare(args, out))
    return 130 if interrupted else 0


def in_processes(args: argparse.Namespace) -> bool:
    """`args.trials` split over `args.workers` processes, each a worker of the study as a second `tune` command on
    the same --out would be (spawned: a fresh interpreter, no state shared but the storage); True when interrupted.

    Trial numbers come from the storage and each trial's proposal from (--seed, its number), so the trials TPE
    draws before it models (its first n_startup_trials, 10) are the same as one worker's, whoever runs them."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    shares = [args.trials // args.workers + (k < args.trials % args.workers) for k in range(args.workers)]
    processes = [context.Process(target=_worker, args=(args, share)) for share in shares if share]
    for process in processes:
        process.start()
    try:
        for process in processes:
            process.join()
    except KeyboardInterrupt:  # Ctrl-C reaches the workers too (one process group): they mark their trials failed
        for process in processes:
            process.join()
        return True
    failed = [p.exitcode for p in processes if p.exitcode not in (0, 130)]
    if failed:
        raise UserError(f"--workers {args.workers}: {len(failed)} worker process(es) failed (exit codes {failed})")
    return any(p.exitcode == 130 for p in processes)


def _worker(args: argparse.Namespace, trials: int) -> None:
    """One worker process of `in_processes`: `trials` trials of the study, then exit (130 when interrupted)."""
    args = argparse.Namespace(**{**vars(args), "trials": trials})
    optuna, study, dims, runs, seeds, objectives, _ = prepare(args)
    if optimise(optuna, study, args, dims, runs.base, runs, seeds, objectives):
        sys.exit(130)


def optimise(optuna: Any, study: Any, args: argparse.Namespace, dims, base, runs, seeds, objectives) -> bool:
    """This worker's trials; True when Ctrl-C stopped it (the running trial is told FAIL, the others are kept)."""
    state = optuna.trial.TrialState
    worker = f"{socket.gethostname()}:{os.getpid()}"
    started = time.monotonic()
    trial = None
    with tqdm(total=args.trials, desc="tune", file=sys.stderr, unit="trial") as bar:
        try:
            for _ in range(args.trials):
                if args.timeout is not None and time.monotonic() - started >= args.timeout:
                    print(f"--timeout {args.timeout:g} s reached: no new trial", file=sys.stderr)
                    break
                trial = study.ask()
                trial.set_user_attr("worker", worker)
                if trial.number == 0:  # the base set itself: the best is never worse than where the user started
                    trial.set_user_attr("base", True)
                values = suggest(trial, dims)
                try:
                    params = apply(base, values)
                except Infeasible as exc:
                    trial.set_user_attr("reason", f"infeasible: {exc}")
                    study.tell(trial, state=state.PRUNED)
                else:
                    scores = runs.score(params, seeds, objectives)
                    failures = [(log, seed, s.failure) for log, seed, s in scores if s.failure]
                    trial.set_user_attr("failed_runs", len(failures))
                    trial.set_user_attr("runs", len(scores))
                    reason = "; ".join(f"{log} seed {seed}: {why}" for log, seed, why in failures[:3])
                    trial.set_user_attr("reason", reason)
                    study.tell(trial, list(aggregate([s for _, _, s in scores])))
                trial = None
                bar.update(1)
                bar.set_postfix_str(best_text(study), refresh=True)
        except KeyboardInterrupt:
            if trial is not None:
                trial.set_user_attr("reason", "interrupted (Ctrl-C)")
                study.tell(trial, state=state.FAIL)
            print("\ninterrupted: the finished trials are kept", file=sys.stderr)
            return True
    return False


def best_text(study: Any) -> str:
    try:
        if len(study.directions) > 1:
            return f"Pareto front: {len(study.best_trials)} trials"
        return f"best {study.best_value:.4g}"
    except ValueError:
        return "no finished trial yet"
