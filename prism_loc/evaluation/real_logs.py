"""laser2d on the real logs of ../shared/data (issue 18): each log, our defaults beside nav2's model, same start.

Each `RealLog` says where its log and map are, which scan topic the filter reads, which topic (if any) is the
reference and where the filter starts. `run_real_log` replays it through `open_session` (what `evaluate` does),
then reports the errors against the reference at every scan (`session_metrics`) and, for every log, the share of
each scan's endpoints within 0.10 m of a wall at the pose the TF tree gives for that scan (`scan_alignment`).
`nav2_model()` is nav2_amcl's `laser_model_type: likelihood_field` with all of nav2's defaults (alphas 0.2,
sigma_hit 0.2, 60 beams) and none of our additions (no deskew, the field to any occupied cell).

The errors "at every scan" interpolate the reference at each scan's stamp. A log whose stamps are not the scans'
acquisition times makes that wrong: the Intel Lab's CARMEN stamps are bunched and out of order, so scans taken 0.9 m
before a reference scan carry stamps within 0.1 s after it (docs/accuracy.md). `reference_scan_errors` takes the
errors only at the scans whose stamp is a reference pose's own (the Intel Lab's 910 poses are stamped with their
scans' stamps), where no interpolation enters.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc import params as P
from prism_loc.evaluation.reference import pose_errors
from prism_loc.evaluation.scan_alignment import WallDistance, read_endpoints, scan_alignment
from prism_loc.evaluation.session_metrics import session_metrics
from prism_loc.geometry import yaw_from_quaternion
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.replay.open_session import open_session
from prism_loc.replay.session import REORDER_WINDOW

INITIAL_FROM = ("reference", "odometry", "pose")
SAME_STAMP = 1e-6  # s: a scan and a reference pose stamped from one message (microsecond stamps, float64 seconds)


@dataclass(frozen=True)
class RealLog:
    """One real log under the shared data root, and how the filter starts on it."""

    name: str
    log: str  # path under the data root
    map: str  # Nav2 map.yaml under the data root
    scan_topic: str
    reference_topic: str | None = None
    # "reference": the first reference pose, at its stamp; "odometry": the first odometry pose (a log whose odom
    # frame is the map's), at its stamp; "pose": `initial_pose`, at the first odometry stamp
    initial_from: str = "reference"
    initial_pose: tuple[float, float, float] | None = None  # m, m, rad
    note: str = ""
    # s: the Replay's reorder window; a topic stamped later than this behind its log time is dropped as late
    reorder_window: float = REORDER_WINDOW
    topics: dict[str, str] = field(default_factory=dict)


# s: /stable_scan is logged 0.47-0.74 s after its stamp (measured on ac109_1_a); the session's 0.5 s window would
# drop about half of its scans as late
NEATO_STABLE_SCAN_LAG = 1.0

# What each log is and why it starts where it does: the folders' READMEs.
REAL_LOGS = {
    log.name: log
    for log in (
        # ceiling-AprilTag /map_pose (~8 cm of its own noise); /stable_scan is /scan stamped ~0.3 s nearer the
        # sweep (the course fed it to the filter); mount yaw pi on /tf; invalid returns 0.0 (under range_min)
        RealLog(
            "neato-ac109-a",
            "olin-ac109-neato/ac109_1_a.bag",
            "olin-ac109-neato/maps/ac109_1_gray.yaml",
            "/stable_scan",
            "/map_pose",
            note="Neato, AprilTag reference, 78 s",
            reorder_window=NEATO_STABLE_SCAN_LAG,
        ),
        RealLog(
            "neato-ac109-b",
            "olin-ac109-neato/ac109_1_b.bag",
            "olin-ac109-neato/maps/ac109_1_gray.yaml",
            "/stable_scan",
            "/map_pose",
            note="Neato, AprilTag reference, 87 s",
            reorder_window=NEATO_STABLE_SCAN_LAG,
        ),
        # 910 GMapping-corrected poses, exactly at scans; the map is drawn from them; 81.83 m = no return
        RealLog(
            "intel-lab",
            "intel-lab-carmen/intel_raw.bag",
            "intel-lab-carmen/maps/intel_corrected_map.yaml",
            "/scan",
            "/ground_truth",
            note="Pioneer + SICK, SLAM reference, 45 min",
        ),
        # no reference; the odom frame is aligned with mac_1st_floor_9_23, so the first odom pose is the start
        RealLog(
            "turtlebot4-take2",
            "olin-mac-turtlebot4/macfirst_floor_take_2.mcap",
            "olin-mac-turtlebot4/mac_1st_floor_9_23.yaml",
            "/scan",
            initial_from="odometry",
            note="TurtleBot 4, no reference, 46 s",
        ),
        # no reference; the README's brute-force scan-to-map fit of the first scan in mac_1st_floor_final
        RealLog(
            "turtlebot4-take1",
            "olin-mac-turtlebot4-take1/cleaned",
            "olin-mac-turtlebot4-take1/maps/mac_1st_floor_final.yaml",
            "/scan",
            initial_from="pose",
            initial_pose=(0.895, 0.135, 0.025),
            note="TurtleBot 4, no reference, 30 s",
        ),
    )
}


def nav2_model() -> Laser2dParams:
    """nav2_amcl's filter and `likelihood_field` model with nav2's defaults: the peer in every comparison."""
    return P.replace(P.nav2_defaults(Laser2dParams), source="nav2_amcl", deskew_scan=False, field_from_surfaces=False)


@dataclass
class RealLogResult:
    """One run of one log: the numbers of the README's table and the per-scan series behind them."""

    log: RealLog
    metrics: dict[str, Any]  # session_metrics: errors at every scan against the reference
    alignment_stamps: np.ndarray  # (M,) s
    alignment: np.ndarray  # (M,) share of the scan's endpoints within NEAR_WALL of a wall
    seconds: float  # CPU time of the replay (s; the machine may be shared)
    at_reference_scans: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (K,) m, `reference_scan_errors`

    def summary(self) -> dict[str, float | int | None]:
        reference = self.metrics.get("reference") or {}
        position = (self.metrics.get("position_error_m") or {}).get("all") or {}
        yaw = (self.metrics.get("yaw_error_rad") or {}).get("all") or {}
        return {
            "scans": len(self.alignment),
            "updates": self.metrics["updates"],
            "position_mean_m": position.get("mean"),
            "position_max_m": position.get("max"),
            "yaw_mean_rad": yaw.get("mean"),
            "yaw_max_rad": yaw.get("max"),
            "matched": reference.get("matched_poses"),
            "alignment_median": float(np.median(self.alignment)) if len(self.alignment) else None,
            "alignment_p10": float(np.percentile(self.alignment, 10)) if len(self.alignment) else None,
            "reference_scans": len(self.at_reference_scans),
            "reference_scans_mean_m": float(np.mean(self.at_reference_scans)) if len(self.at_reference_scans) else None,
            "reference_scans_max_m": float(np.max(self.at_reference_scans)) if len(self.at_reference_scans) else None,
            "seconds": self.seconds,
        }


def reference_scan_errors(stamps: np.ndarray, poses: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(K,) position errors (m) against each reference pose (rows (R, 4) t, x, y, yaw) that a trajectory row
    (stamps (N,) non-decreasing, poses (N, 3)) is stamped within SAME_STAMP of: the first such row, no interpolation."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    reference = np.asarray(reference, dtype=float).reshape(-1, 4)
    k = np.minimum(np.searchsorted(stamps, reference[:, 0] - SAME_STAMP), max(len(stamps) - 1, 0))
    if not len(stamps):
        return np.zeros(0)
    matched = np.abs(stamps[k] - reference[:, 0]) <= SAME_STAMP
    position, _ = pose_errors(np.asarray(poses, dtype=float).reshape(-1, 3)[k[matched]], reference[matched, 1:])
    return position


def initial_pose(session: Any, log: RealLog) -> tuple[np.ndarray, float]:
    """(pose (3,), stamp) the filter starts from on `log` (see RealLog.initial_from)."""
    if log.initial_from not in INITIAL_FROM:
        raise ValueError(f"{log.name}: initial_from {log.initial_from!r}; expected one of {INITIAL_FROM}")
    topic = log.reference_topic if log.initial_from == "reference" else session.topics["odom"]
    first = next(iter(session.reader.messages([topic])), None)
    if first is None:
        raise ValueError(f"{log.name}: {topic} has no message to start from")
    msg = first.msg
    if log.initial_from == "pose":
        return np.asarray(log.initial_pose, dtype=float), float(msg.stamp)
    return np.array([msg.position[0], msg.position[1], yaw_from_quaternion(msg.orientation)]), float(msg.stamp)


def run_real_log(
    data_root: str | Path,
    log: RealLog,
    params: Laser2dParams | None = None,
    seed: int = 0,
    until: float | None = None,
    endpoints: Any = None,
) -> RealLogResult:
    """Replay `log` through laser2d with `params` (default: ours) from its initial pose, to the end or to `until`
    s after the start; `endpoints` (`read_endpoints` of the log, to share between runs) is read when None."""
    root = Path(data_root)
    topics = {"scan": log.scan_topic, **log.topics}
    if log.reference_topic:
        topics["reference"] = log.reference_topic
    session = open_session(
        root / log.log,
        root / log.map,
        "laser2d",
        params=params or Laser2dParams(),
        seed=seed,
        topics=topics,
        reorder_window=log.reorder_window,
    )
    pose, stamp = initial_pose(session, log)
    p = session.params
    covariance = np.diag(np.square([p.initial_std_x, p.initial_std_y, p.initial_std_yaw]))
    session.post_initial_pose(pose, covariance, stamp)
    started = time.process_time()
    if until is None:
        session.run_to_end()
    else:
        session.run_until(stamp + until)
    seconds = time.process_time() - started
    metrics = session_metrics(session)
    trajectory = session.scan_trajectory()
    if endpoints is None:
        endpoints = read_endpoints(root / log.log, log.scan_topic, session.estimator.base_frame(), log.reorder_window)
    walls = WallDistance(session.grid)
    stamps, share = scan_alignment(walls, endpoints, trajectory.stamp, trajectory.pose)
    at_scans = reference_scan_errors(trajectory.stamp, trajectory.pose, session.reference_path())
    return RealLogResult(log, metrics, stamps, share, seconds, at_scans)
