"""`tune`'s outputs, written from the study as it stands: best.yaml (the best trial's parameters), trials.csv,
report.html (history, importances, the Pareto front), and evaluate of the base and best sets side by side.

Split from app/commands/tune.py, which runs the search; `--trials 0` writes only these."""

import argparse
import csv
import io
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.tuning.objective import FAILURE_PENALTY
from prism_loc.tuning.report import TrialRow, correlation_importance, render
from prism_loc.tuning.space import apply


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
