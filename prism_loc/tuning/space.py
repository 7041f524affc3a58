"""The search space of `tune`, read from a backend's parameter spec: one `Dimension` per tuned parameter.

`--space sigma_hit z_hit alpha1` names parameters (ours or nav2's names), `--space sensor` a spec group (every
tunable parameter of it), `--space max_particles=200:3000` narrows a range (inside the spec's). Every parameter
not named stays at the base set's value.

Scale: a spec entry may say `log=True/False`; the spec has no such flag today, so the rule is ours: log scale where
low > 0 and high / low >= 100 (sigma_hit 0.005 .. 5 m, lambda_short, max_beams, the particle counts), linear
elsewhere (z_hit 0 .. 1, the alphas 0 .. 10, which include 0). `Dimension.scale_reason` says which applied.

Cross-field rules (min_particles <= max_particles, z_hit + z_rand > 0, ...) live in the backend's dataclass: a
sampled point that breaks one is reported by `apply` as `Infeasible` with the dataclass's own message.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from prism_loc import params as P
from prism_loc.errors import UserError

LOG_RATIO = 100.0  # high / low at and above which a positive range is searched on a log scale
TUNABLE_KINDS = ("float", "int", "bool", "choice")  # "str" (frame ids, topics) is configuration, not a knob


@dataclass(frozen=True)
class Dimension:
    """One tuned parameter: `kind` float / int (low, high, log, step) or bool / choice (`choices`)."""

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None  # linear float / int grids; None on a log scale
    choices: tuple[Any, ...] | None = None
    unit: str = ""
    scale_reason: str = ""

    def describe(self) -> str:
        if self.choices is not None:
            return f"{self.name}: one of {', '.join(str(c) for c in self.choices)}"
        scale = "log" if self.log else "linear"
        return f"{self.name}: {self.low:g} .. {self.high:g} {self.unit}".rstrip() + f", {scale} ({self.scale_reason})"


class Infeasible(Exception):
    """A sampled point that breaks a cross-field rule of the backend's parameters; str() is the rule's message."""


def _scale(info: P.ParamInfo, low: float, high: float) -> tuple[bool, str]:
    flag = getattr(info, "log", None)  # a spec that declares its scale wins over the rule
    if flag is not None:
        return bool(flag), "the spec's log flag"
    if low > 0 and high / low >= LOG_RATIO:
        return True, f"low > 0 and high / low >= {LOG_RATIO:g}"
    return False, "the range includes 0 or spans < 100x" if low <= 0 else f"high / low < {LOG_RATIO:g}"


def dimension(info: P.ParamInfo, low: float | None = None, high: float | None = None) -> Dimension:
    """The dimension of one spec entry over its spec range, or over [low, high] inside it."""
    if info.kind == "bool":
        return Dimension(info.name, "bool", choices=(False, True), scale_reason="categorical")
    if info.kind == "choice":
        return Dimension(info.name, "choice", choices=tuple(info.choices), scale_reason="categorical")
    if info.kind not in ("float", "int"):
        raise UserError(f"--space {info.name}: a {info.kind} parameter cannot be tuned (only numbers, flags, choices)")
    low = float(info.low) if low is None else low
    high = float(info.high) if high is None else high
    if not (info.low <= low < high <= info.high):
        raise UserError(
            f"--space {info.name}={low:g}:{high:g}: expected low < high inside the spec's range "
            f"[{info.low:g}, {info.high:g}] {info.unit}".rstrip()
        )
    log, reason = _scale(info, low, high)
    if info.kind == "int":
        low, high = math.ceil(low), math.floor(high)
        step = None if log else max(1, int(round(info.step or 1)))
        return Dimension(info.name, "int", low, high, log, step, unit=info.unit, scale_reason=reason)
    step = None
    if not log and info.step and (high - low) / info.step >= 2:
        step = float(info.step)  # the slider's resolution: values a user could also set by hand
        high = low + math.floor((high - low) / step + 1e-9) * step
    return Dimension(info.name, "float", low, high, log, step, unit=info.unit, scale_reason=reason)


def _parse_range(text: str, name: str) -> tuple[float, float]:
    low_text, sep, high_text = text.partition(":")
    try:
        low, high = float(low_text), float(high_text)
    except ValueError:
        sep = ""
    if not sep or not (math.isfinite(low) and math.isfinite(high)):
        raise UserError(f"--space {name}={text}: expected NAME=LOW:HIGH with two numbers")
    return low, high


def search_space(params_type: type, names: Iterable[str]) -> tuple[Dimension, ...]:
    """The dimensions `--space` names (parameters, nav2 aliases, groups, `name=LOW:HIGH`), in spec order.

    Unknown names are one UserError naming all of them, each with its closest parameter or group.
    """
    infos = P.spec(params_type)
    by_name = {alias: info for info in infos for alias in info.names}
    groups: dict[str, list[P.ParamInfo]] = {}
    for info in infos:
        groups.setdefault(info.group, []).append(info)
    chosen: dict[str, Dimension] = {}
    unknown = []
    for item in names:
        key, sep, limits = str(item).strip().partition("=")
        if key in by_name:
            info = by_name[key]
            chosen[info.name] = dimension(info, *_parse_range(limits, key)) if sep else dimension(info)
        elif key in groups and not sep:
            for info in groups[key]:
                if info.kind in TUNABLE_KINDS:
                    chosen.setdefault(info.name, dimension(info))
        else:
            unknown.append(key)
    if unknown:
        known = [*by_name, *groups]
        named = []
        for key in unknown:
            close = difflib.get_close_matches(key, known, n=1)
            named.append(key + (f" (did you mean {close[0]}?)" if close else ""))
        raise UserError(
            f"--space: unknown parameter or group {', '.join(named)} for {params_type.__name__}; "
            f"groups: {', '.join(groups)}"
        )
    if not chosen:
        raise UserError("--space: nothing to tune (give parameter names or a group)")
    order = [info.name for info in infos]
    return tuple(sorted(chosen.values(), key=lambda d: order.index(d.name)))


def apply(base: Any, values: Mapping[str, Any]) -> Any:
    """`base` with the sampled `values`; `Infeasible` (the backend's message) when a cross-field rule breaks."""
    try:
        return P.replace(base, source="tune", **values)
    except UserError as exc:
        raise Infeasible(str(exc)) from None


def changed(base: Any, params: Any) -> dict[str, Any]:
    """The fields of `params` that differ from `base` (what a tuned set changes)."""
    return {
        f.name: getattr(params, f.name)
        for f in dataclasses.fields(params)
        if getattr(params, f.name) != getattr(base, f.name)
    }
