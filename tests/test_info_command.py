"""`python launch.py info PATH` on the shared real logs, maps and clouds, and on bad paths."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from app.commands.info import describe
from app.entry import main
from prism_loc import messages as m
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.maps.pcd import read_pcd, write_pcd


def _row(lines: list[str], first: str) -> list[str]:
    """The whitespace-split cells of the line starting with `first`."""
    hits = [line.split() for line in lines if line.split()[:1] == [first]]
    assert len(hits) == 1, f"{first}: {hits}"
    return hits[0]


def test_olin_mcap(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert _row(lines, "format") == ["format", "mcap"]
    assert _row(lines, "duration") == ["duration", "46.203", "s"]
    assert _row(lines, "messages") == ["messages", "2425"]
    assert _row(lines, "start")[1:4] == ["1663967375.548411", "s", "(2022-09-23"]
    # Rates are intervals over each topic's own span: /scan 356 / (1663967421.699542 - 1663967375.548411 s) = 7.71.
    assert _row(lines, "/scan") == ["/scan", "sensor_msgs/msg/LaserScan", "357", "7.7", "Hz"]
    assert _row(lines, "/odom")[:3] == ["/odom", "nav_msgs/msg/Odometry", "920"]
    assert _row(lines, "/tf_static")[2:4] == ["2", "1.7"]  # 1 interval of 0.5886 s (was 2 / 46.2 s = 0.043)
    assert _row(lines, "/robot_description")[-1] == "unsupported"
    assert "unsupported, not read: /robot_description (std_msgs/msg/String, 1 message)" in lines


def test_sqlite_folder_and_ros1_bag(shared_data: Path) -> None:
    lines = describe(shared_data / "olin-mac-turtlebot4/rosbag2-sqlite")
    assert _row(lines, "format") == ["format", "rosbag2-sqlite3"]
    assert _row(lines, "/tf")[:3] == ["/tf", "tf2_msgs/msg/TFMessage", "953"]
    lines = describe(shared_data / "robot-localization-bags/test1.bag")
    assert _row(lines, "format") == ["format", "ros1-bag"]
    assert _row(lines, "/fix") == ["/fix", "sensor_msgs/msg/NavSatFix", "989", "2.5", "Hz"]  # 988 / 395.19 s
    assert _row(lines, "/imu/data")[2] == "11865"
    assert not any(line.startswith("unsupported") for line in lines)


def test_sim_time_log_has_no_date(shared_data: Path) -> None:
    lines = describe(shared_data / "robot-localization-bags/jackal_test2.mcap")
    assert _row(lines, "start") == ["start", "47.580000", "s"]  # stamps from 47.58 s: simulated clock, no date
    assert _row(lines, "duration") == ["duration", "61.201", "s"]


def test_nav2_map(shared_data: Path) -> None:
    pytest.importorskip("prism_loc.maps.nav2_yaml")
    lines = describe(shared_data / "nav2-maps/depot.yaml")
    # depot.yaml: 604 x 307 pixels at 0.05 m -> 30.20 x 15.35 m; grey 205 counts as free at free_thresh 0.25.
    assert _row(lines, "size") == ["size", "604", "x", "307", "cells,", "30.20", "x", "15.35", "m"]
    assert _row(lines, "resolution") == ["resolution", "0.05", "m/cell"]
    counts = {key: int(_row(lines, key)[1]) for key in ("free", "occupied", "unknown")}
    assert sum(counts.values()) == 604 * 307 and counts["unknown"] == 0 and counts["occupied"] > 0


def test_pcd_cloud(shared_data: Path) -> None:
    pytest.importorskip("prism_loc.maps.pcd")
    lines = describe(shared_data / "hdl-501-map/hdl_501_filtered_map.pcd")
    assert _row(lines, "points") == ["points", "62863"]  # README: 62,863 points
    assert _row(lines, "fields") == ["fields", "x", "y", "z", "intensity"]
    assert _row(lines, "format") == ["format", "binary"]
    lo, hi = (float(v) for v in re.findall(r"-?\d+\.\d+", " ".join(_row(lines, "x")))[:2])
    assert lo < hi


def test_written_log_and_bad_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "two.mcap"
    with Ros2McapWriter(path) as writer:
        for k in range(3):
            writer.write("/cmd_vel", m.Twist(10.0 + k, np.zeros(3), np.zeros(3)))
    lines = describe(path)
    # 3 messages 1 s apart: 2 intervals in 2 s = 1.0 Hz (count / duration said 1.5 Hz).
    assert _row(lines, "/cmd_vel") == ["/cmd_vel", "geometry_msgs/msg/Twist", "3", "1.0", "Hz"]
    assert main(["info", str(tmp_path / "nope.bag")]) == 2
    assert capsys.readouterr().err.strip() == f"prism-loc: error: {tmp_path / 'nope.bag'}: no such log file or folder"


SAMPLE3D_MAP = Path(__file__).resolve().parents[1] / "maps" / "sample3d" / "map.pcd"


def _by_key(lines: list[str]) -> dict[str, str]:
    """The aligned `key  value` lines as a dict (keys may hold one space: "ndt voxels")."""
    return {key.strip(): value.strip() for key, value in (line.split("  ", 1) for line in lines if "  " in line)}


def test_pcd_ndt_summary_on_a_hand_built_cloud(tmp_path: Path) -> None:
    g4 = (np.arange(4) + 0.5) / 4.0  # 0.125 .. 0.875: four points across a 1 m voxel
    g3 = (np.arange(3) + 0.5) / 3.0
    plane = np.array([[x, y, 0.5] for x in g4 for y in g4])  # voxel (0, 0, 0): 16 points, l1 = 0, l2 = l3: planar
    line = np.array([[2.0 + (k + 0.5) / 8.0, 0.5, 0.5] for k in range(8)])  # voxel (2, 0, 0): 8 points, linear
    blob = np.array([[4.0 + x, y, z] for x in g3 for y in g3 for z in g3])  # voxel (4, 0, 0): 27, l1 = l2 = l3
    sparse = np.array([[6.2, 0.5, 0.5], [6.5, 0.5, 0.5], [6.8, 0.6, 0.5]])  # voxel (6, 0, 0): 3 < 6 points, dropped
    path = tmp_path / "four_voxels.pcd"
    write_pcd(path, np.vstack([plane, line, blob, sparse]).astype(np.float32))
    text = _by_key(describe(path, resolution=1.0))
    # 4 occupied voxels, the 3-point one dropped (ndt3d's ndt_min_points_per_voxel 6)
    assert text["ndt voxels"].startswith("3 at 1 m (1 of 4 occupied voxels had fewer than 6 points")
    # counts 16, 8, 27: median 16; 51 of the 54 points in kept voxels
    assert text["ndt points/voxel"] == "median 16, min 8, max 27 (51 of 54 points in kept voxels)"
    assert text["ndt planar"] == "33.3 % of voxels (1)"  # the plane; the line is linear, the blob scattered
    assert re.fullmatch(r"\d+ ms", text["ndt build"])
    assert not any(line.startswith("ndt") for line in describe(path))  # only with --resolution


def test_pcd_ndt_summary_on_the_3d_sample(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(SAMPLE3D_MAP), "--resolution", "1.0"]) == 0
    by_key = _by_key(capsys.readouterr().out.splitlines())
    xyz = read_pcd(SAMPLE3D_MAP).xyz.astype(np.float64)
    # the same voxels counted independently: occupied cells floor(p / 1 m) and those with >= 6 points
    _, counts = np.unique(np.floor(xyz), axis=0, return_counts=True)
    kept = counts[counts >= 6]
    assert by_key["ndt voxels"].startswith(
        f"{len(kept)} at 1 m ({len(counts) - len(kept)} of {len(counts)} occupied voxels had fewer than 6 points"
    )
    assert by_key["ndt points/voxel"].startswith(f"median {np.median(kept):g}, min 6, max {kept.max()} ")
    # a survey of ground, box walls, pillars and trunks: most voxels are planar (84 % measured), the crowns not
    planar = float(by_key["ndt planar"].split(" %")[0])
    assert 60.0 < planar < 100.0
    assert main(["info", str(SAMPLE3D_MAP.with_name("drive.mcap")), "--resolution", "1"]) == 2
    assert "--resolution: applies to a .pcd point cloud" in capsys.readouterr().err
