"""`evaluate`: replay a log through a backend as fast as it runs and write trajectory.tum, metrics.json,
params.yaml and localization.mcap (and reference.tum with a reference topic); `--params OUT/params.yaml` with the
same seed reproduces trajectory.tum byte for byte.

localization.mcap holds what a localization node would have published (/amcl_pose, /tf, /particle_cloud,
/diagnostics at 1 Hz, /relocalization/candidates, /odometry/filtered for a backend with a twist;
`prism_loc.evaluation.results_mcap`), for Foxglove or `ros2 bag play` beside the log.

trajectory.tum has the robot's pose at every scan stamp from the first filter update on, as the TF tree gives
it: map -> odom of the latest update at or before the scan (+) odom -> base_link at the scan's stamp
(`Session.scan_trajectory`). metrics.json's errors are taken at those rows; "at_updates" has them at the filter
updates alone, whose stamps are "update_stamps". Both files hold full poses (z and the whole quaternion; a planar
backend's are z = 0, yaw only): reference.tum is the reference topic as read, so `evo_ape tum reference.tum
trajectory.tum` compares the two as they are, and metrics.json reports the same errors evo does (3D translation,
z, rotation angle) beside the planar position and yaw errors.

`--global` starts with no initial pose (an /initialpose in the log is not read): the backend localizes itself
globally from the first scan (global_localization_at_start), trajectory.tum holds the poses from its commit on,
and metrics.json reports the relocalization; "after settling" then counts from the commit, not the start.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from app import arg_types
from app.backend_choice import BACKEND_HELP, backend_for
from app.topic_option import named_topics
from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.evaluation.results_mcap import ResultsRecorder, write_results_mcap
from prism_loc.evaluation.session_metrics import session_metrics
from prism_loc.evaluation.tum import write_tum
from prism_loc.io.output_folder import output_folder
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS
from prism_loc.mcl.filter import WAITING_MESSAGE
from prism_loc.replay.open_session import open_session
from prism_loc.replay.session import PROGRESS_EVERY
from prism_loc.replay.topics import ROLES

HELP = "replay a log through a backend and write trajectory.tum, metrics.json, params.yaml and localization.mcap"
# "evaluate:  41%|████      | 24.6/60.0 s of log [00:03<00:04, 8.1x real time]"
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s of log [{elapsed}<{remaining}{postfix}]"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", help="map.yaml (Nav2) or .pcd; default: the log's /map")
    parser.add_argument("--log", required=True, help="ROS 2 .mcap / rosbag2 folder / .db3 / ROS 1 .bag")
    parser.add_argument("--backend", default=None, help=BACKEND_HELP)
    parser.add_argument("--params", help="parameter YAML (ours, e.g. a previous OUT/params.yaml, or nav2's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter")
    parser.add_argument("--reference", help="reference pose topic (default /ground_truth when the log has it)")
    parser.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=TOPIC",
        help=f"name the topic of a role ({', '.join(ROLES)}); default: found by type",
    )
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="random seed (default 0 .. 2^32-1)")
    parser.add_argument(
        "--global",
        dest="global_localization",
        action="store_true",
        help="start without an initial pose (the log's /initialpose is ignored) and localize globally",
    )
    parser.add_argument("--out", required=True, help="output folder (created)")
    arg_types.add_initial_pose(parser)
    arg_types.add_max_map_cells(parser)


RVIZ_SEED_STD = (0.5, 0.5, math.pi / 12)  # m, m, rad: RViz's 2D Pose Estimate, for a backend without initial_std_*


def initial_covariance(params: Any) -> np.ndarray:
    """(3, 3) covariance of a pose the user gives: the backend's initial_std_* (x, y, yaw), else RViz's."""
    names = ("initial_std_x", "initial_std_y", "initial_std_yaw")
    return np.diag(
        np.square([getattr(params, name, default) for name, default in zip(names, RVIZ_SEED_STD, strict=True)])
    )


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Run the evaluation of `args` (the command's options) and write its files; returns the metrics."""
    topics = named_topics(getattr(args, "topic", []))
    if args.reference:
        topics["reference"] = args.reference
    if args.backend is None:  # the one the map and the log fit (app/backend_choice.py), written in metrics.json
        args = argparse.Namespace(**{**vars(args), "backend": backend_for(None, args.map, args.log, topics)})
    spec = backend_spec(args.backend)
    names = {info.name for info in P.spec(spec.Params)}
    # --initial-pose is the user's pose, as a click in the studio is: an event at the log's start, so it wins
    # over a /initialpose recorded later; z (3D) goes to the backend's initial_pose.z; six numbers are a 6-DoF seed
    given = arg_types.initial_pose_values(
        getattr(args, "initial_pose", None), "initial_pose_z" in names, "initial_pose_roll" in names
    )
    pose = [] if given is None or len(given) != 4 else [f"initial_pose.z={given[2]!r}"]
    session = open_session(
        args.log,
        map_path=args.map,
        backend=args.backend,
        params_path=args.params,
        overrides=[*args.set, *pose],
        seed=args.seed,
        topics=topics,
        global_localization=bool(getattr(args, "global_localization", False)),
        max_map_cells=getattr(args, "max_map_cells", DEFAULT_MAX_MAP_CELLS),
    )
    session.snapshot_interval = math.inf  # replayed once, never sought back: no snapshots to copy (issue 22)
    global_start = not session.use_log_initial_pose
    if given is not None:
        if global_start:
            raise UserError("--initial-pose and --global: give a pose or search for one, not both")
        seed = given if len(given) == 6 else [given[0], given[1], given[-1]]
        session.post_initial_pose(np.array(seed), initial_covariance(session.params), session.start)
    out = output_folder(args.out)
    # progress in seconds of log replayed, the unit the user thinks in, and the speed as x real time
    span = max(session.duration, 1e-3)
    with tqdm(total=round(span, 1), desc="evaluate", file=sys.stderr, leave=False, bar_format=BAR_FORMAT) as bar:

        def advance(progress: float) -> None:
            bar.update(round(progress * span, 1) - bar.n)
            elapsed = bar.format_dict.get("elapsed") or 0.0
            if elapsed > 0:
                bar.set_postfix_str(f"{bar.n / elapsed:.1f}x real time", refresh=False)

        # Session.run_to_end's loop, with the recorder reading the state after updates and sensor messages
        # (localization.mcap's particles, candidates and 1 Hz diagnostics); run_to_end then finds nothing left
        # and sets the clock to the log's end.
        recorder = ResultsRecorder(session)
        processed = 0
        while (result := session.step()) is not None:
            recorder.after_step(result)
            processed += 1
            if processed % PROGRESS_EVERY == 0:
                advance(session.progress)
        session.run_to_end(progress_callback=advance)
        recorder.finish()
    trajectory = session.scan_trajectory()
    write_tum(
        out / "trajectory.tum", trajectory.stamp, positions=trajectory.position, orientations=trajectory.orientation
    )
    P.dump_yaml(session.params, out / "params.yaml", backend=args.backend)
    if session.topics["reference"] is not None:
        reference_full = session.reference_poses()  # (K, 8) full
        write_tum(
            out / "reference.tum",
            reference_full[:, 0],
            positions=reference_full[:, 1:4],
            orientations=reference_full[:, 4:],
        )
    metrics = session_metrics(session)
    metrics["reference_topic"] = session.topics["reference"]
    state = session.state()  # the estimator's, WARN when the reader skipped unusable messages
    metrics["final_state"] = {
        "level": state.level,
        "message": state.message,
        # the backend's counters (laser2d: scans received, gated by motion, TF failures, empty scans, ...)
        "diagnostics": {k: _json_number(v) for k, v in state.diagnostics.items()},
    }
    metrics["run"] = {
        "backend": args.backend,
        "seed": args.seed,
        "log": str(Path(args.log).resolve()),
        "map": None if args.map is None else str(Path(args.map).resolve()),
        "params": None if args.params is None else str(Path(args.params).resolve()),
        "overrides": list(args.set),
        "global": global_start,
        # --initial-pose is an event, not a parameter: give it again (with params.yaml and --seed) to reproduce
        "initial_pose": given,
        "log_initial_pose_used": session.use_log_initial_pose and session.topics["initialpose"] is not None,
        "topics": session.topics,
    }
    # messages the reader could not use (a NaN field, a zero quaternion, bytes that do not decode): count, per topic,
    # and the first reason per topic
    metrics["skipped_messages"] = session.skipped_messages()
    metrics["skipped"] = {
        "replay": session.replay_stats,
        "sensor_messages_without_update": session.counts["sensor messages without update"],
        "unsupported_topics": dict(session.reader.unsupported_topics),
        "messages_per_topic": {k: v for k, v in session.counts.items() if k.startswith("/")},
    }
    # what localization.mcap holds: messages per topic, and every how many updates /particle_cloud has one (1: all;
    # more only past the recorder's memory budget)
    metrics["localization_mcap"] = {
        "messages_per_topic": write_results_mcap(out / "localization.mcap", session, recorder),
        "particle_cloud_every_n_updates": recorder.cloud_stride,
    }
    metrics["update_stamps"] = metrics.pop("update_stamps")  # the long list last
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    return metrics


def _json_number(value: Any) -> Any:
    """NaN (no covariance yet) as null: json.dumps would write NaN, which is not JSON."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


# laser2d's counters of scans that gave no update, by reason, for the summary's "scans:" line
SCAN_COUNTERS = {"gated_scans": "gated by motion", "tf_failures": "TF failures", "empty_scans": "no valid returns"}


def _format(value: float | None, unit: str, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f} {unit}"


def _relocalization_summary(report: dict[str, Any]) -> str:
    line = f"relocalization: {report['state']} after {report['scans_used']} scans ({report['scans_skipped']} skipped)"
    if report.get("undecided_at_end"):
        line += f", the log ended while {report['undecided_at_end']}"
    if report["commit_time_s"] is not None:
        x, y, yaw = report["committed_pose"]
        line += f" at {report['commit_time_s']:.2f} s, pose ({x:.3f} m, {y:.3f} m, {yaw:.3f} rad)"
    check = report["commit_check"]
    if check is not None and check["right"] is not None:
        line += f"; {'right' if check['right'] else 'WRONG'}: {check['position_error_m']:.3f} m off"
    return line + f"; search {report['search_time_s']:.3f} s"


def summary(metrics: dict[str, Any], out: str) -> str:
    lines = [
        f"updates: {metrics['updates']}; trajectory.tum: {metrics['poses']} poses (every scan from the first update)"
    ]
    final = metrics.get("final_state") or {}
    counters = final.get("diagnostics") or {}
    if "scans_received" in counters:
        reasons = ", ".join(f"{label} {int(counters[k])}" for k, label in SCAN_COUNTERS.items() if k in counters)
        lines.append(f"scans: {int(counters['scans_received'])} received; without update: {reasons}")
    waiting = metrics["updates"] == 0 and final.get("message") == WAITING_MESSAGE
    if metrics["updates"] == 0 and final.get("message") and not waiting:
        lines.append(f"no filter update: {final['level']}: {final['message']}")
    skipped = metrics.get("skipped_messages") or {}
    if skipped.get("count"):
        lines.append(f"skipped as unusable: {skipped['count']} messages")
        lines += [
            f"  {topic}: {n} (first: {skipped['reasons'].get(topic, 'no reason given')})"
            for topic, n in skipped["per_topic"].items()
        ]
    if final.get("level", "OK") != "OK" and metrics["updates"] > 0:
        lines.append(f"final state: {final['level']}: {final['message']}")
    if metrics.get("relocalization"):
        lines.append(_relocalization_summary(metrics["relocalization"]))
    if metrics.get("reference"):
        position = metrics["position_error_m"]["all"] or {}
        settled = metrics["position_error_m"]["after_settle"] or {}
        yaw = metrics["yaw_error_rad"]["all"] or {}
        lines += [
            f"reference {metrics['reference_topic']}: {metrics['reference']['matched_poses']} poses matched, "
            f"{metrics['reference']['unmatched_poses']} unmatched (errors at every scan; at the updates only: "
            f'"at_updates" in metrics.json)',
            f"position error: mean {_format(position.get('mean'), 'm')}, rmse {_format(position.get('rmse'), 'm')}, "
            f"max {_format(position.get('max'), 'm')}; after {metrics['settle_time_s']:g} s: "
            f"max {_format(settled.get('max'), 'm')}",
            f"yaw error: mean {_format(yaw.get('mean'), 'rad')}, max {_format(yaw.get('max'), 'rad')}",
            f"time to converge: {_format(metrics['time_to_converge_s'], 's', 1)} from the "
            f"{metrics['converge_from']['what']} (error within {metrics['converge_tolerance_m']:g} m from then on)",
        ]
    else:
        lines.append("no reference topic: errors and the time to converge not computed (--reference TOPIC)")
    if metrics["update_ms"]:
        lines.append(
            f"update time: median {metrics['update_ms']['median']:.2f} ms, p95 {metrics['update_ms']['p95']:.2f} ms"
        )
    stride = (metrics.get("localization_mcap") or {}).get("particle_cloud_every_n_updates", 1)
    if stride > 1:
        lines.append(f"localization.mcap: /particle_cloud at every {stride}th update (the particles' memory budget)")
    written = "trajectory.tum, reference.tum" if metrics.get("reference_topic") else "trajectory.tum"
    lines.append(f"wrote {out}/{written}, metrics.json, params.yaml, localization.mcap")
    if waiting:  # an empty trajectory.tum must say why, last (Olin bag: no /initialpose, the filter waited all along)
        lines.append(waiting_warning(metrics["run"]))
    return "\n".join(lines)


def waiting_warning(run: dict[str, Any]) -> str:
    """WARN: no pose reached the filter, and the one option that gives it (X Y Z YAW on a point-cloud map)."""
    spec = backend_spec(run["backend"])
    why = "the log has no /initialpose" if run["topics"].get("initialpose") is None else "no initial pose came"
    hint = f"--initial-pose X Y {'Z ' if spec.map_kind == 'point_cloud' else ''}YAW (m, rad)"
    if "global_localization" in spec.capabilities:
        hint += ", or --global to search the map"
    return f"WARN: no filter update: {WAITING_MESSAGE}: {why} and none was given; give one with {hint}"


def run(args: argparse.Namespace) -> int:
    metrics = evaluate(args)
    print(summary(metrics, args.out))
    return 0
