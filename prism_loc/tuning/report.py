"""`report.html` of a tuning study: one offline page (no script, no network), charts drawn as inline SVG.

Input is plain rows (`TrialRow`), so the page is built and tested without Optuna: the optimisation history (every
trial's value, failures drawn at the top in red, the best so far as a step line), the parameter importances (bars,
with the method that computed them named), and for two objectives the Pareto front.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from prism_loc.tuning.objective import FAILURE_PENALTY

WIDTH, HEIGHT, PAD = 640, 300, 48  # px


@dataclass(frozen=True)
class TrialRow:
    number: int
    state: str  # COMPLETE, PRUNED, FAIL, RUNNING
    values: tuple[float, ...] | None
    params: Mapping[str, Any]
    reason: str = ""
    pareto: bool = False
    worker: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _ok(row: TrialRow) -> bool:
    return row.state == "COMPLETE" and row.values is not None and row.values[0] < FAILURE_PENALTY


def state_label(row: TrialRow) -> str:
    """Optuna's state, but "failed" for a trial Optuna calls COMPLETE because it was scored, whose runs failed
    (scored the penalty), with how many of its runs did when tune recorded it."""
    if row.state != "COMPLETE" or _ok(row):
        return row.state
    failed, runs = row.extra.get("failed_runs"), row.extra.get("runs")
    return f"failed: {failed} of {runs} runs" if isinstance(failed, int) and isinstance(runs, int) else "failed"


def _axes(xs: Sequence[float], ys: Sequence[float]) -> tuple[Any, Any, float, float, float, float]:
    x0, x1 = (min(xs), max(xs)) if xs else (0.0, 1.0)
    y0, y1 = (min(ys), max(ys)) if ys else (0.0, 1.0)
    if x1 - x0 < 1e-12:
        x0, x1 = x0 - 0.5, x1 + 0.5
    if y1 - y0 < 1e-12:
        y0, y1 = y0 - abs(y0) * 0.1 - 1e-6, y1 + abs(y1) * 0.1 + 1e-6
    y1 += (y1 - y0) * 0.08  # room at the top for the failures' row

    def sx(x: float) -> float:
        return PAD + (x - x0) / (x1 - x0) * (WIDTH - 2 * PAD)

    def sy(y: float) -> float:
        return HEIGHT - PAD - (y - y0) / (y1 - y0) * (HEIGHT - 2 * PAD)

    return sx, sy, x0, x1, y0, y1


def _frame(x_label: str, y_label: str, x0: float, x1: float, y0: float, y1: float, body: list[str]) -> str:
    ticks = []
    for i in range(5):
        fy = y0 + (y1 - y0) * i / 4
        py = HEIGHT - PAD - (HEIGHT - 2 * PAD) * i / 4
        ticks.append(f'<text x="{PAD - 4}" y="{py + 4:.1f}" text-anchor="end">{fy:.4g}</text>')
        fx = x0 + (x1 - x0) * i / 4
        px = PAD + (WIDTH - 2 * PAD) * i / 4
        ticks.append(f'<text x="{px:.1f}" y="{HEIGHT - PAD + 16}" text-anchor="middle">{fx:.4g}</text>')
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" font-size="11" '
        f'font-family="sans-serif"><rect x="{PAD}" y="{PAD}" width="{WIDTH - 2 * PAD}" height="{HEIGHT - 2 * PAD}" '
        f'fill="none" stroke="#999"/>{"".join(ticks)}'
        f'<text x="{WIDTH / 2}" y="{HEIGHT - 8}" text-anchor="middle">{_esc(x_label)}</text>'
        f'<text x="12" y="{HEIGHT / 2}" transform="rotate(-90 12 {HEIGHT / 2})" text-anchor="middle">'
        f"{_esc(y_label)}</text>{''.join(body)}</svg>"
    )


def history_svg(rows: Sequence[TrialRow], label: str) -> str:
    """Each trial's first objective against its number; failures in red at the top; best so far as a line."""
    done = sorted((r for r in rows if r.values is not None and r.state == "COMPLETE"), key=lambda r: r.number)
    good = [r for r in done if _ok(r)]
    sx, sy, *box = _axes([r.number for r in rows] or [0], [r.values[0] for r in good])
    body, best, line = [], math.inf, []
    for r in done:
        if _ok(r):
            body.append(
                f'<circle cx="{sx(r.number):.1f}" cy="{sy(r.values[0]):.1f}" r="3" fill="#1f77b4">'
                f"<title>trial {r.number}: {r.values[0]:.5g}</title></circle>"
            )
            if r.values[0] < best:
                best = r.values[0]
        else:
            body.append(
                f'<circle cx="{sx(r.number):.1f}" cy="{PAD + 6}" r="3" fill="#d62728">'
                f"<title>trial {r.number}: failed: {_esc(r.reason)}</title></circle>"
            )
        if math.isfinite(best):
            line.append(f"{sx(r.number):.1f},{sy(best):.1f}")
    if line:
        body.append(f'<polyline points="{" ".join(line)}" fill="none" stroke="#ff7f0e" stroke-width="2"/>')
    return _frame("trial", label, *box, body)


def importance_svg(importances: Mapping[str, float]) -> str:
    """Horizontal bars, largest first."""
    items = sorted(importances.items(), key=lambda kv: -kv[1])
    top = max([v for _, v in items] + [1e-12])
    rows = []
    for i, (name, value) in enumerate(items):
        y = 8 + i * 22
        w = value / top * (WIDTH - 260)
        rows.append(
            f'<text x="200" y="{y + 13}" text-anchor="end">{_esc(name)}</text>'
            f'<rect x="206" y="{y}" width="{w:.1f}" height="16" fill="#2ca02c"/>'
            f'<text x="{210 + w:.1f}" y="{y + 13}">{value:.3f}</text>'
        )
    height = 16 + 22 * len(items)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}" font-size="11" '
        f'font-family="sans-serif">{"".join(rows)}</svg>'
    )


def pareto_svg(rows: Sequence[TrialRow], labels: Sequence[str]) -> str:
    """Objective 2 against objective 1 of the working trials; the Pareto front joined and in red."""
    good = [r for r in rows if _ok(r) and len(r.values) > 1 and r.values[1] < FAILURE_PENALTY]
    sx, sy, *box = _axes([r.values[0] for r in good], [r.values[1] for r in good])
    body = []
    for r in good:
        colour = "#d62728" if r.pareto else "#1f77b4"
        body.append(
            f'<circle cx="{sx(r.values[0]):.1f}" cy="{sy(r.values[1]):.1f}" r="{4 if r.pareto else 3}" '
            f'fill="{colour}"><title>trial {r.number}: {r.values[0]:.5g}, {r.values[1]:.5g}</title></circle>'
        )
    front = sorted((r for r in good if r.pareto), key=lambda r: r.values[0])
    if len(front) > 1:
        points = " ".join(f"{sx(r.values[0]):.1f},{sy(r.values[1]):.1f}" for r in front)
        body.append(f'<polyline points="{points}" fill="none" stroke="#d62728"/>')
    return _frame(labels[0], labels[1], *box, body)


def render(
    title: str,
    rows: Sequence[TrialRow],
    objective_labels: Sequence[str],
    importances: Mapping[str, float],
    importance_method: str,
    best: TrialRow | None,
    notes: Sequence[str] = (),
) -> str:
    """The whole page as a string."""
    failures = [r for r in rows if r.state in ("COMPLETE", "PRUNED", "FAIL") and not _ok(r)]
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{_esc(title)}</title><style>body{{font-family:sans-serif;max-width:760px;margin:2em auto}}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}</style>",
        f"</head><body><h1>{_esc(title)}</h1>",
        *(f"<p>{_esc(n)}</p>" for n in notes),
        f"<p>{len(rows)} trials, {len(failures)} failed or pruned (scored {FAILURE_PENALTY:g} per failed run).</p>",
    ]
    if best is not None:
        values = ", ".join(f"{_esc(label)} {v:.5g}" for label, v in zip(objective_labels, best.values, strict=False))
        cells = "".join(f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in best.params.items())
        parts.append(f"<h2>Best: trial {best.number}</h2><p>{values}</p><table>{cells}</table>")
    parts += ["<h2>Optimisation history</h2>", history_svg(rows, objective_labels[0])]
    parts.append(f"<h2>Parameter importances</h2><p>{_esc(importance_method)}</p>")
    parts.append(importance_svg(importances) if importances else "<p>not enough working trials</p>")
    if len(objective_labels) > 1:
        parts += ["<h2>Pareto front</h2>", pareto_svg(rows, objective_labels)]
    if failures:
        items = "".join(f"<li>trial {r.number} ({state_label(r)}): {_esc(r.reason)}</li>" for r in failures[:50])
        parts.append(f"<h2>Failures</h2><ul>{items}</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


def correlation_importance(params: Sequence[Mapping[str, Any]], values: Sequence[float]) -> dict[str, float]:
    """|Spearman rank correlation| of each parameter with the value, normalised to sum 1 (a choice or flag ranked
    by its order of appearance): the fallback when Optuna's importance evaluators cannot run."""
    import numpy as np

    def ranks(x: Sequence[float]) -> Any:
        order = np.argsort(np.argsort(np.asarray(x, dtype=float), kind="stable"), kind="stable")
        return order.astype(float)

    if len(values) < 3:
        return {}
    names = sorted({k for p in params for k in p})
    result = {}
    rv = ranks(values)
    for name in names:
        column = [p.get(name) for p in params]
        if any(v is None for v in column):
            continue
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in column):
            seen: dict[Any, int] = {}
            column = [seen.setdefault(v, len(seen)) for v in column]
        rx = ranks(column)
        if np.std(rx) == 0 or np.std(rv) == 0:
            result[name] = 0.0
            continue
        result[name] = abs(float(np.corrcoef(rx, rv)[0, 1]))
    total = sum(result.values())
    return {k: v / total for k, v in result.items()} if total > 0 else result
