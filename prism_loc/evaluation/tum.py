"""TUM trajectory files: one pose per line, `t x y z qx qy qz qw`, as evo and the TUM RGB-D benchmark read them.

Format (Sturm et al. 2012, "A Benchmark for the Evaluation of RGB-D SLAM Systems", file formats page):
whitespace-separated floats, `#` starts a comment line, t in seconds, position in metres, orientation as a
unit quaternion with w last. Full poses are written as given; planar ones with z = 0 and a yaw-only quaternion.

Stamps of ROS logs are near 1.7e9 s: `%.9f` prints every digit a float64 holds there (its spacing is 2.4e-7 s),
so a written stamp reads back to the identical float and two identical runs give identical bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prism_loc.errors import UserError
from prism_loc.evaluation.pose3d import lift_planar
from prism_loc.geometry import yaw_from_quaternion

# s, m, m, m, then the quaternion: 9 decimals are 1 ns and 1e-9 of a unit quaternion (sub-micro-radian).
_LINE_FORMAT = "%.9f %.9f %.9f %.9f %.9f %.9f %.9f %.9f"


@dataclass
class TumTrajectory:
    stamps: np.ndarray  # (N,) s
    positions: np.ndarray  # (N, 3) m
    quaternions: np.ndarray  # (N, 4) xyzw

    @property
    def poses2d(self) -> np.ndarray:
        """(N, 3) x, y, yaw: the planar part (yaw of the ZYX Euler angles)."""
        return np.column_stack([self.positions[:, :2], yaw_from_quaternion(self.quaternions)])

    def __len__(self) -> int:
        return len(self.stamps)


def format_tum(stamps: np.ndarray, poses: np.ndarray) -> str:
    """The TUM text of planar poses (N, 3) at stamps (N,): z = 0, rotation about z by yaw."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} stamps for {len(poses)} poses")
    return format_tum_poses(stamps, *lift_planar(poses))


def format_tum_poses(stamps: np.ndarray, positions: np.ndarray, orientations: np.ndarray) -> str:
    """The TUM text of full poses: positions (N, 3) m and orientations (N, 4) x y z w at stamps (N,)."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    orientations = np.asarray(orientations, dtype=float).reshape(-1, 4)
    if not len(stamps) == len(positions) == len(orientations):
        raise ValueError(f"{len(stamps)} stamps for {len(positions)} positions and {len(orientations)} orientations")
    if len(stamps) == 0:
        return ""
    rows = np.column_stack([stamps, positions, orientations])
    # A loop over rows here is text formatting, not filter arithmetic; "%" formatting is exact and locale-free.
    return "".join(_LINE_FORMAT % tuple(row) + "\n" for row in rows)


def write_tum(
    path: str | Path,
    stamps: np.ndarray,
    poses: np.ndarray | None = None,
    positions: np.ndarray | None = None,
    orientations: np.ndarray | None = None,
) -> Path:
    """Write a TUM file of planar poses (N, 3) (`format_tum`) or of full poses, `positions` (N, 3) with
    `orientations` (N, 4) (`format_tum_poses`); returns the path."""
    path = Path(path)
    if positions is not None and orientations is not None:
        text = format_tum_poses(stamps, positions, orientations)
    elif poses is not None:
        text = format_tum(stamps, poses)
    else:
        raise ValueError("write_tum: give planar poses, or positions and orientations")
    path.write_text(text)
    return path


def read_tum(path: str | Path) -> TumTrajectory:
    """Read a TUM file; a malformed line is a UserError naming the file and the line number."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: TUM trajectory file not found")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.replace(",", " ").split()
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise UserError(f"{path}:{number}: expected 8 numbers 't x y z qx qy qz qw', got {text[:60]!r}") from None
        if len(values) != 8:
            raise UserError(f"{path}:{number}: expected 8 numbers 't x y z qx qy qz qw', got {len(values)}")
        rows.append(values)
    table = np.array(rows, dtype=float).reshape(-1, 8)
    return TumTrajectory(stamps=table[:, 0], positions=table[:, 1:4], quaternions=table[:, 4:8])
