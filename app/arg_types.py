"""argparse types that refuse what would fail later with a traceback (`--seed -1`, `--duration nan`)."""

from __future__ import annotations

import argparse
import math

from prism_loc.errors import UserError

MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes any non-negative int; this keeps seeds printable and portable


def seed(text: str) -> int:
    """A random seed: an integer 0 .. 2^32 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {value}")
    return value


def non_negative_seconds(text: str) -> float:
    """A duration in s: finite and >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds >= 0, got {text}")
    return value


def positive_seconds(text: str) -> float:
    value = non_negative_seconds(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a number of seconds > 0, got 0")
    return value


def positive_count(text: str) -> int:
    """A count such as a number of map cells: an integer >= 1 (1e8 and 100_000_000 are accepted)."""
    try:
        value = float(text.replace("_", "")) if any(c in text for c in "eE.") else int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if not math.isfinite(value) or value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return int(value)


def add_max_map_cells(parser: argparse.ArgumentParser) -> None:
    """`--max-map-cells`: the largest occupancy map read, checked from the image header before decoding."""
    from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS

    parser.add_argument(
        "--max-map-cells",
        type=positive_count,
        default=DEFAULT_MAX_MAP_CELLS,
        metavar="N",
        help=f"largest map image read, in cells (default {DEFAULT_MAX_MAP_CELLS:.0e}: ~200 MB to read)",
    )


def add_initial_pose(parser: argparse.ArgumentParser) -> None:
    """`--initial-pose X Y YAW` (m, m, rad), X Y Z YAW for a 3D backend, or X Y Z ROLL PITCH YAW for a 6-DoF one:
    one option instead of four --set."""
    parser.add_argument(
        "--initial-pose",
        nargs="+",
        type=float,
        metavar="V",
        help="seed the filter at X Y YAW (m, m, rad), or X Y Z YAW for a 3D backend (as RViz's 2D Pose Estimate), "
        "or X Y Z ROLL PITCH YAW for a 6-DoF backend (lidar3d)",
    )


def initial_pose_values(values: list[float] | None, has_z: bool, full: bool = False) -> list[float] | None:
    """`--initial-pose` checked: [x, y, yaw], [x, y, z, yaw] (has_z) or [x, y, z, roll, pitch, yaw] (full), m and
    rad; None when not given."""
    if not values:
        return None
    allowed = (3, *((4,) if has_z else ()), *((6,) if full else ()))
    if len(values) not in allowed:
        forms = {3: "X Y YAW", 4: "X Y Z YAW", 6: "X Y Z ROLL PITCH YAW"}
        expected = " or ".join(forms[n] for n in allowed)
        raise UserError(f"--initial-pose: expected {expected}, got {len(values)} numbers")
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"--initial-pose: expected finite numbers, got {' '.join(str(v) for v in values)}")
    return [float(v) for v in values]


def port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0 .. 65535, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0 .. 65535, got {value}")
    return value


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the option, with where to look, and exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse's name
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def number_pair(text: str | None, option: str, shape: str, example: str) -> tuple[float, float] | None:
    """'A:B' -> (A, B), both finite, or a UserError naming the option, its shape and an example; None (the option
    not given) -> None. The one parser of simulate2d's --scan-gap and simulate3d's --gnss-outage / --gnss-jump."""
    if text is None:
        return None
    first, sep, second = text.partition(":")
    try:
        if not sep:
            raise ValueError
        pair = float(first), float(second)
    except ValueError:
        pair = (math.nan, math.nan)
    if not all(math.isfinite(v) for v in pair):
        raise UserError(f"{option} {text!r}: expected {shape}, e.g. {example}")
    return pair
