"""One declaration per parameter: default, range, step, unit, doc, group and the nav2 alias.

A backend declares its parameters as a frozen dataclass whose fields are made with `param()`. That one
declaration drives everything else: `from_mapping` / `load_yaml` (unknown keys and out-of-range values
are errors that name them), `dump_yaml`, `with_overrides` (the CLI's `--set key=value`) and the GUI,
which builds one control per `ParamInfo` returned by `spec()`.

Where nav2 has the parameter, its name is the alias (`nav2="alpha1"`), so a pasted nav2 params file
(`amcl: ros__parameters: ...`) and `--set alpha1=0.3` both work. Nested nav2 keys are joined with dots
(`initial_pose: {x: 1.0}` is `initial_pose.x`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from prism_loc.errors import UserError
from prism_loc.yaml_safe import load_yaml_file, load_yaml_value, shown

_META_KEY = "prism_param"
MAX_NAMED_KEYS = 10  # unknown keys named in one error message; the rest are counted


@dataclass(frozen=True)
class ParamInfo:
    """What the loaders and the GUI need to know about one parameter."""

    name: str
    default: Any
    kind: str  # "float", "int", "bool", "choice" or "str"
    doc: str
    group: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    step: float | None = None
    nav2: str | None = None
    choices: tuple[str, ...] | None = None
    # Other spellings accepted for a choice, e.g. nav2's plugin names: {"nav2_amcl::OmniMotionModel": "omnidirectional"}.
    choice_aliases: Mapping[str, str] | None = None
    # nav2's default where ours differs on purpose (the doc says why); None: same as `default` (or no nav2 name).
    nav2_default: Any = None

    @property
    def names(self) -> tuple[str, ...]:
        return (self.name,) if self.nav2 is None else (self.name, self.nav2)

    @property
    def differs_from_nav2(self) -> bool:
        return self.nav2_default is not None and self.nav2_default != self.default


def param(
    default: Any,
    *,
    doc: str,
    group: str,
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    step: float | None = None,
    nav2: str | None = None,
    choices: tuple[str, ...] | None = None,
    choice_aliases: Mapping[str, str] | None = None,
    nav2_default: Any = None,
) -> Any:
    """A dataclass field carrying its `ParamInfo` (the name is filled in by `spec`).

    `nav2_default` is given only where our default deliberately differs from nav2's; `nav2_defaults()`
    builds the configuration a nav2_amcl user would get.
    """
    if nav2_default is not None and nav2 is None:
        raise TypeError("nav2_default needs the nav2 name")
    if choices is not None:
        kind = "choice"
    elif isinstance(default, bool):
        kind = "bool"
    elif isinstance(default, int):
        kind = "int"
    elif isinstance(default, float):
        kind = "float"
    elif isinstance(default, str):
        kind = "str"
    else:
        raise TypeError(f"unsupported parameter default {default!r}")
    if kind in ("int", "float") and (low is None or high is None or step is None):
        raise TypeError("numeric parameters need low, high and step")
    info = dict(
        default=default,
        kind=kind,
        doc=doc,
        group=group,
        unit=unit,
        low=low,
        high=high,
        step=step,
        nav2=nav2,
        choices=choices,
        choice_aliases=choice_aliases,
        nav2_default=nav2_default,
    )
    return field(default=default, metadata={_META_KEY: info})


def spec(params_type: type | Any) -> tuple[ParamInfo, ...]:
    """The parameters of a spec dataclass (class or instance), in declaration order."""
    cls = params_type if isinstance(params_type, type) else type(params_type)
    infos = []
    for f in dataclasses.fields(cls):
        meta = f.metadata.get(_META_KEY)
        if meta is None:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with param()")
        infos.append(ParamInfo(name=f.name, **meta))
    return tuple(infos)


def nav2_defaults(params_type: type) -> Any:
    """An instance with nav2's default wherever ours differs: nav2_amcl's behaviour, for comparison."""
    return params_type(**{info.name: info.nav2_default for info in spec(params_type) if info.differs_from_nav2})


def _alias_table(params_type: type) -> dict[str, ParamInfo]:
    table: dict[str, ParamInfo] = {}
    for info in spec(params_type):
        for name in info.names:
            table[name] = info
    return table


def coerce_value(info: ParamInfo, value: Any, source: str, key: str | None = None) -> Any:
    """Convert `value` to the parameter's type and check its range; errors name `source` and the key.

    `key` is the name the user wrote: a nav2 alias is named as written, with our name beside it
    ("alpha1 (rot_noise_from_rot)"), so a nav2 user finds the line of their file.
    """
    label = info.name if key is None or key == info.name else f"{key} ({info.name})"
    where = f"{source}: {label}" if source else label
    if info.kind == "bool":
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):  # `--set flag=1` parses as an int; "1" is accepted above
            return bool(value)
        raise UserError(f"{where}: expected true or false, got {shown(value)}")
    if info.kind == "choice":
        value = str(value)
        if info.choice_aliases and value in info.choice_aliases:
            value = info.choice_aliases[value]
        if value not in info.choices:
            raise UserError(f"{where}: expected one of {', '.join(info.choices)}, got {shown(value)}")
        return value
    if info.kind == "str":
        if not isinstance(value, str):
            raise UserError(f"{where}: expected a string, got {shown(value)}")
        return value
    try:
        if isinstance(value, bool):
            raise ValueError
        number = float(value)
        if info.kind == "int" and not number.is_integer():
            raise ValueError
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer of 400 digits
        raise UserError(
            f"{where}: expected {'an integer' if info.kind == 'int' else 'a number'}, got {shown(value)}"
        ) from None
    # Range first, int() after: 1e300 for an int parameter is reported as 1e300, not as 301 digits.
    if not math.isfinite(number) or not (info.low <= number <= info.high):
        raise UserError(f"{where}: {shown(value)} is outside [{info.low}, {info.high}] {info.unit}".rstrip())
    return int(number) if info.kind == "int" else number


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def from_mapping(
    params_type: type, mapping: Mapping[str, Any], source: str = "", ignored: frozenset[str] = frozenset()
) -> Any:
    """Build a spec instance from a (possibly nested) mapping of our names or nav2 names.

    Keys in `ignored` (ROS plumbing such as `use_sim_time`) are accepted and dropped. Unknown keys,
    out-of-range and mistyped values raise a `UserError` naming them and `source`.
    """
    where = f"{source}: " if source else ""
    if not isinstance(mapping, Mapping):
        raise UserError(f"{where}expected a mapping of parameter names to values, got {type(mapping).__name__}")
    table = _alias_table(params_type)
    values: dict[str, Any] = {}
    given_as: dict[str, str] = {}
    unknown = []
    problems: list[str] = []  # every problem of the file, not only the first: the user fixes them in one go
    for key, value in _flatten(mapping).items():
        info = table.get(key)
        if info is None:
            if key not in ignored:
                unknown.append(key)
            continue
        if info.name in given_as:  # both alpha1 and its descriptive name: which one was meant?
            problems.append(f"{given_as[info.name]} and {key} both set {info.name}; give one of them")
            continue
        given_as[info.name] = key
        try:
            values[info.name] = coerce_value(info, value, "", key)
        except UserError as exc:
            problems.append(str(exc))
    if unknown:
        unknown.sort()
        names = ", ".join(_key_text(key) + _hint(key, table) for key in unknown[:MAX_NAMED_KEYS])
        more = f" and {len(unknown) - MAX_NAMED_KEYS} more" if len(unknown) > MAX_NAMED_KEYS else ""
        problems.append(f"unknown parameter(s) {names}{more} for {params_type.__name__}")
    if len(problems) == 1:
        raise UserError(f"{where}{problems[0]}")
    if problems:
        raise UserError(f"{where}{len(problems)} problems: " + "; ".join(problems))
    return params_type(**values)


def _key_text(key: str) -> str:
    """A key as written when it is short and printable, else its (cut) repr: messages stay one line."""
    return key if len(key) <= 60 and key.isprintable() else shown(key)


def _hint(key: str, table: Mapping[str, ParamInfo]) -> str:
    """' (did you mean alpha?)' for a misspelt key, '' when nothing is close."""
    close = difflib.get_close_matches(key, list(table), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def validate(params: Any, source: str = "") -> None:
    """Check every field of an instance against its declared type and range."""
    for info in spec(params):
        coerce_value(info, getattr(params, info.name), source)


def replace(params: Any, source: str = "", **changes: Any) -> Any:
    """A copy of `params` with `changes` (our names or nav2 names), validated."""
    table = _alias_table(type(params))
    resolved = {}
    for key, value in changes.items():
        info = table.get(key)
        if info is None:
            raise UserError(
                f"{source + ': ' if source else ''}unknown parameter {key} for {type(params).__name__}{_hint(key, table)}"
            )
        resolved[info.name] = coerce_value(info, value, source, key)
    return dataclasses.replace(params, **resolved)


def with_overrides(params: Any, assignments: list[str], source: str = "--set") -> Any:
    """Apply `key=value` strings (the CLI's `--set`); values are parsed as YAML scalars (`load_yaml_value`)."""
    table = _alias_table(type(params))
    changes = {}
    for text in assignments:
        key, sep, raw = text.partition("=")
        key, raw = key.strip(), raw.strip()
        if not sep or not key:
            raise UserError(f"{source} {text!r}: expected key=value")
        info = table.get(key)
        if info is not None and info.kind in ("str", "choice"):
            changes[key] = raw  # `--set frame=123` means the text "123", not a number
            continue
        # The checked loader of map and parameter files: no aliases, 64 levels, numbers Python can convert. Text
        # that is not YAML comes back as it is, and coerce_value names the key and what it expected.
        changes[key] = load_yaml_value(raw, f"{source} {key}") if raw else raw
    return replace(params, source=source, **changes)


def to_mapping(params: Any) -> dict[str, Any]:
    return {info.name: getattr(params, info.name) for info in spec(params)}


def load_yaml(
    params_type: type,
    path: str | Path,
    backend: str,
    ignored: frozenset[str] = frozenset(),
    nav2_node: str | None = None,
) -> Any:
    """Read our parameter file (`backend: NAME` + `params: {...}`) or a nav2 params file.

    A nav2 file is recognised by `<nav2_node>: ros__parameters:` (e.g. `amcl:`); its other nodes are ignored.
    """
    path = Path(path)
    # Size, UTF-8, nesting depth and aliases are checked there: an uploaded file cannot hang or exhaust us.
    document = load_yaml_file(path, "parameter file")
    if document is None:
        document = {}
    if not isinstance(document, Mapping):
        raise UserError(f"{path}: expected a mapping of parameters at the top level")
    # rclcpp takes the node name with or without its leading slash, and "/**" for every node.
    node_key = next((k for k in (nav2_node, f"/{nav2_node}", "/**") if nav2_node and k in document), None)
    if node_key is not None and isinstance(document[node_key], Mapping):
        node = document[node_key]
        if "ros__parameters" not in node:
            raise UserError(f"{path}: {node_key}: expected ros__parameters")
        return from_mapping(params_type, node["ros__parameters"] or {}, source=str(path), ignored=ignored)
    if "params" in document or "backend" in document:  # ours; `backend:` alone means every default
        if document.get("backend", backend) != backend:
            raise UserError(f"{path}: backend: file is for {shown(document.get('backend'))}, expected {backend!r}")
        extra = sorted(_key_text(str(key)) for key in set(document) - {"backend", "params"})  # keys may be numbers
        if extra:
            names = ", ".join(extra[:MAX_NAMED_KEYS]) + (
                f" and {len(extra) - MAX_NAMED_KEYS} more" if len(extra) > MAX_NAMED_KEYS else ""
            )
            raise UserError(f"{path}: unknown top-level key(s) {names}; expected backend and params")
        return from_mapping(params_type, document.get("params") or {}, source=str(path), ignored=ignored)
    return from_mapping(params_type, document, source=str(path), ignored=ignored)


def dump_yaml(params: Any, path: str | Path, backend: str) -> None:
    """Write our parameter file; `load_yaml` of it gives back an equal instance."""
    document = {"backend": backend, "params": to_mapping(params)}
    Path(path).write_text(yaml.safe_dump(document, sort_keys=False))


def dump_nav2_yaml(params: Any, path: str | Path, nav2_node: str) -> None:
    """Write the parameters that nav2 knows, under `<nav2_node>: ros__parameters:`, with nav2's names."""
    ros: dict[str, Any] = {}
    for info in spec(params):
        if info.nav2 is None:
            continue
        node = ros
        *parents, leaf = info.nav2.split(".")
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = getattr(params, info.name)
    Path(path).write_text(yaml.safe_dump({nav2_node: {"ros__parameters": ros}}, sort_keys=False))


def with_default(params_type: type, name: str, default: Any) -> Any:
    """The field `name` of `params_type`, declared once there, with another default: a subclass that needs a
    different default takes it this way instead of declaring the parameter again (range, unit and doc stay)."""
    base = {f.name: f for f in dataclasses.fields(params_type)}[name]
    info = dict(base.metadata[_META_KEY], default=default)
    return field(default=default, metadata={_META_KEY: info})
