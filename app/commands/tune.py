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
import csv
import io
import math
import os
import socket
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from tqdm import tqdm

from app import arg_types
from app.extras import require
from app.topic_option import named_topics
from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.io.output_folder import output_folder
from prism_loc.replay.params_files import backend_params
from prism_loc.tuning.objective import FAILURE_PENALTY, METRICS, UPDATE_TIME, aggregate
from prism_loc.tuning.report import TrialRow, correlation_importance, render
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


def trial_seeded_sampler(optuna: Any, seed: int, multi: bool) -> Any:
    """TPE, re-seeded before every trial from (seed, trial number): reproducible on one worker, distinct across
    workers of one study. constant_liar keeps parallel workers from crowding around one running trial."""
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
            return self._inner.sample_relative(study, trial, search_space)

        def sample_independent(self, study: Any, trial: Any, name: str, distribution: Any) -> Any:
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
    study = open_study(
        optuna, storage, args.study, config, trial_seeded_sampler(optuna, args.seed, len(objectives) > 1)
    )
    return optuna, study, dims, runs, seeds, objectives, where


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1 or args.trials < 0 or args.workers < 1:
        raise UserError("--seeds: expected >= 1, --trials >= 0 and --workers >= 1")
    optuna, study, dims, runs, seeds, objectives, where = prepare(args)
    out, base = Path(args.out), runs.base
    if not study.trials and args.trials > 0:
        # trial 0 is the base set itself: the best is never worse than where the user started
        study.enqueue_trial({d.name: getattr(base, d.name) for d in dims}, user_attrs={"base": True})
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


def pick_best(study: Any) -> Any:
    """The study's best trial; with two objectives the Pareto trial of lowest error (then lowest update time)."""
    try:
        trials = study.best_trials if len(study.directions) > 1 else [study.best_trial]
    except ValueError:
        return None
    working = [t for t in trials if t.values[0] < FAILURE_PENALTY]
    return min(working, key=lambda t: (tuple(t.values), t.number)) if working else None


def importances(optuna: Any, study: Any, rows: list[TrialRow]) -> tuple[dict[str, float], str]:
    """Optuna's fANOVA when scikit-learn is there, else its PED-ANOVA (no extra dependency), else |Spearman|."""
    working = [r for r in rows if r.state == "COMPLETE" and r.values is not None]
    try:
        import sklearn  # noqa: F401

        evaluator, method = optuna.importance.FanovaImportanceEvaluator(seed=0), "Optuna's fANOVA (random forest)"
    except ImportError:
        evaluator, method = optuna.importance.PedAnovaImportanceEvaluator(), "Optuna's PED-ANOVA (top-quantile)"
    try:
        with warnings.catch_warnings():  # PED-ANOVA warns that it ranks low values as good: that is our goal
            warnings.simplefilter("ignore")
            result = optuna.importance.get_param_importances(study, evaluator=evaluator, target=lambda t: t.values[0])
        if result and sum(result.values()) > 0:
            return dict(result), method + ", first objective"
    except Exception:  # noqa: BLE001 - too few trials, a single distinct value: the fallback says so
        pass
    fallback = correlation_importance([r.params for r in working], [r.values[0] for r in working])
    return fallback, "|Spearman rank correlation| of each parameter with the first objective (normalised)"


def _atomic_write(path: Path, text: str) -> None:
    """Write then rename: a second worker writing the same folder never leaves a torn file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_outputs(optuna: Any, study: Any, out: Path, args, dims, base, objectives) -> Any:
    trials = study.get_trials(deepcopy=False)
    best = pick_best(study)
    pareto = {t.number for t in study.best_trials} if len(objectives) > 1 and best is not None else set()
    rows = [
        TrialRow(
            number=t.number,
            state=t.state.name,
            values=None if t.values is None else tuple(t.values),
            params=dict(t.params),
            reason=str(t.user_attrs.get("reason", "")),
            pareto=t.number in pareto or (best is not None and t.number == best.number and not pareto),
            worker=str(t.user_attrs.get("worker", "")),
            extra={
                "failed_runs": t.user_attrs.get("failed_runs", ""),
                "runs": t.user_attrs.get("runs", ""),
                "duration_s": _duration(t),
            },
        )
        for t in trials
    ]
    _atomic_write(out / "trials.csv", trials_csv(rows, dims, objectives))
    scores, method = importances(optuna, study, rows)
    best_row = next((r for r in rows if best is not None and r.number == best.number), None)
    notes = [
        f"backend {args.backend}; logs {', '.join(args.log)}; {args.seeds} seed(s) per log from {args.seed}",
        "space: " + "; ".join(d.describe() for d in dims),
        f"objectives: {', '.join(objectives)} (mean over runs; a failed run scores {FAILURE_PENALTY:g})",
    ]
    page = render(f"tune: study {args.study}", rows, objectives, scores, method, best_row, notes)
    _atomic_write(out / "report.html", page)
    if best is None:
        print(f"no working trial yet: best.yaml not written; wrote {out}/trials.csv, report.html", file=sys.stderr)
        return None
    tuned = apply(base, best.params)
    text = io.StringIO()
    P.dump_yaml(tuned, out / f".best.{os.getpid()}.yaml", backend=args.backend)
    os.replace(out / f".best.{os.getpid()}.yaml", out / "best.yaml")
    values = ", ".join(f"{name} {v:.5g}" for name, v in zip(objectives, best.values, strict=True))
    print(f"best: trial {best.number} of {len(trials)}: {values}", file=text)
    for name, value in best.params.items():
        print(f"  {name} = {value!r}", file=text)
    print(f"importances ({method}): " + ", ".join(f"{k} {v:.2f}" for k, v in scores.items()), file=text)
    print(f"wrote {out}/best.yaml, trials.csv, report.html", file=text)
    print(text.getvalue().rstrip())
    return best


def _duration(t: Any) -> float | str:
    if t.datetime_start is None or t.datetime_complete is None:
        return ""
    return round((t.datetime_complete - t.datetime_start).total_seconds(), 3)


def trials_csv(rows: list[TrialRow], dims, objectives) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["number", "state", *objectives, *(d.name for d in dims), "best_or_pareto", "failed_runs",
                     "reason", "duration_s", "worker"])  # fmt: skip
    for r in rows:
        values = list(r.values) if r.values is not None else [""] * len(objectives)
        params = [r.params.get(d.name, "") for d in dims]
        writer.writerow([r.number, r.state, *values, *params, int(r.pareto), r.extra.get("failed_runs", ""),
                         r.reason, r.extra.get("duration_s", ""), r.worker])  # fmt: skip
    return buffer.getvalue()


COMPARED = (
    ("position rmse (m)", "position_error_m", "rmse"),
    ("position mean (m)", "position_error_m", "mean"),
    ("position max (m)", "position_error_m", "max"),
    ("yaw rmse (rad)", "yaw_error_rad", "rmse"),
)


def compare(args: argparse.Namespace, out: Path) -> str:
    """evaluate of the base set and of best.yaml on each log (files under OUT/evaluate/), side by side."""
    from app.commands.evaluate import evaluate

    lines = [f"{'evaluate':<22}{'base':>12}{'best':>12}"]
    for i, log in enumerate(args.log):
        results = {}
        for label, params, sets in (("base", args.params, args.set), ("best", str(out / "best.yaml"), [])):
            namespace = argparse.Namespace(
                map=args.map, log=log, backend=args.backend, params=params, set=list(sets),
                reference=args.reference, topic=list(args.topic), seed=args.seed,
                global_localization=args.global_localization, initial_pose=args.initial_pose,
                out=str(out / "evaluate" / label / f"{i}_{Path(log).stem}"),
            )  # fmt: skip
            try:
                results[label] = evaluate(namespace)
            except UserError as exc:
                results[label] = {"error": str(exc)}
        lines.append(f"{Path(log).name}:")
        for name, key, stat in COMPARED:
            cells = [_stat(results[label], key, stat) for label in ("base", "best")]
            lines.append(f"  {name:<20}" + "".join(f"{c:>12}" for c in cells))
        cells = [_converge(results[label]) for label in ("base", "best")]
        lines.append(f"  {'time to converge (s)':<20}" + "".join(f"{c:>12}" for c in cells))
        cells = [_ms(results[label]) for label in ("base", "best")]
        lines.append(f"  {'update median (ms)':<20}" + "".join(f"{c:>12}" for c in cells))
    lines.append(f"(evaluate's files in {out}/evaluate/base and {out}/evaluate/best)")
    return "\n".join(lines)


def _stat(metrics: dict[str, Any], key: str, stat: str) -> str:
    if "error" in metrics:
        return "error"
    value = ((metrics.get(key) or {}).get("all") or {}).get(stat)
    return "n/a" if value is None else f"{value:.4f}"


def _converge(metrics: dict[str, Any]) -> str:
    value = metrics.get("time_to_converge_s")
    return "never" if value is None else f"{value:.1f}"


def _ms(metrics: dict[str, Any]) -> str:
    value = (metrics.get("update_ms") or {}).get("median")
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.2f}"
