"""Without --backend, the map's kind and the log's topics choose the backend (app/backend_choice.py): the 2D sample
laser2d, the 3D sample (IMU + GNSS + points + odometry) fusion3d, points + odometry ndt3d, PointCloud2 alone the
LiDAR-only backend once one is registered. The logs are the 3D sample with topics left out (tests/log_subset.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from log_subset import subset_log

from app.backend_choice import backend_for, choose_backend
from app.entry import build_parser, main
from app.studio.server import source_from_args
from prism_loc import backends
from prism_loc.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
MAP_2D = ROOT / "maps" / "sample" / "map.yaml"
MAP_3D = ROOT / "maps" / "sample3d" / "map.pcd"
LOG_3D = ROOT / "maps" / "sample3d" / "drive.mcap"
SUBSETS = {
    "no_imu": ("/points", "/odom", "/tf", "/tf_static", "/ground_truth"),
    "no_odometry": ("/points", "/imu", "/gnss", "/tf_static", "/ground_truth"),
    "points_only": ("/points", "/tf_static"),
}
SUFFIX = "(--backend NAME to choose another)"


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    if not LOG_3D.exists():
        pytest.skip(f"{LOG_3D} is missing from this checkout")
    folder = tmp_path_factory.mktemp("subsets")
    # 2 s of the 15 s sample: the choice reads topics and the first /tf messages only
    return {name: subset_log(LOG_3D, folder / f"{name}.mcap", topics, seconds=2.0) for name, topics in SUBSETS.items()}


def test_a_nav2_map_is_laser2d_without_reading_the_log():
    choice = choose_backend(str(MAP_2D), "no/such/log.mcap")  # the log is not opened: a missing one is fine here
    assert (choice.backend, choice.read_log) == ("laser2d", False)
    assert choose_backend(None, "no/such/log.mcap").backend == "laser2d"  # no map: the log's /map, a 2D grid


def test_the_3d_sample_with_imu_and_gnss_is_fusion3d():
    choice = choose_backend(str(MAP_3D), str(LOG_3D))
    assert choice.backend == "fusion3d" and choice.read_log
    assert choice.why == f"backend fusion3d: a point-cloud map (.pcd) and a log with /imu + /gnss + /points {SUFFIX}"


def test_points_and_odometry_without_imu_is_ndt3d(logs):
    choice = choose_backend(str(MAP_3D), str(logs["no_imu"]))
    assert choice.why == f"backend ndt3d: a point-cloud map (.pcd) and a log with /points + odometry {SUFFIX}"


def test_imu_and_gnss_without_odometry_is_fusion3d(logs):
    # fusion3d declares needs_odometry false (it publishes map -> base_link); ndt3d needs odometry
    assert choose_backend(str(MAP_3D), str(logs["no_odometry"])).backend == "fusion3d"


def test_pointcloud2_alone_is_lidar3d(logs):
    choice = choose_backend(str(MAP_3D), str(logs["points_only"]))
    assert choice.why == f"backend lidar3d: a point-cloud map (.pcd) and a log with /points {SUFFIX}"


def test_pointcloud2_alone_says_none_fits_without_a_lidar_only_backend(logs, monkeypatch):
    monkeypatch.delitem(backends.BACKENDS, "lidar3d")
    log = str(logs["points_only"])
    with pytest.raises(UserError) as error:
        choose_backend(str(MAP_3D), log)
    assert str(error.value) == (
        f"{log}: no backend for a point-cloud map (.pcd) fits this log (it has /points; ndt3d needs odometry "
        "(nav_msgs/msg/Odometry or /tf odom -> base); fusion3d needs sensor_msgs/msg/Imu and "
        "sensor_msgs/msg/NavSatFix); name one with --backend (ndt3d, fusion3d)"
    )


class LidarOnly:
    """A backend as the registry sees it: what it declares (prism_loc/backends.py), no estimator needed here."""

    map_kind = "point_cloud"
    inputs = ("points",)
    needs_odometry = False


def test_the_choice_reads_the_registry_so_a_lidar_only_backend_takes_part(logs, monkeypatch):
    monkeypatch.delitem(backends.BACKENDS, "lidar3d")
    monkeypatch.setitem(backends.BACKENDS, "lidar_only_test", LidarOnly)
    assert choose_backend(str(MAP_3D), str(logs["points_only"])).backend == "lidar_only_test"
    # with odometry in the log, the backend that uses it wins the tie of one input each
    assert choose_backend(str(MAP_3D), str(logs["no_imu"])).backend == "ndt3d"
    assert choose_backend(str(MAP_3D), str(LOG_3D)).backend == "fusion3d"


def test_backend_overrides_and_the_choice_is_printed_with_why(logs, capsys):
    assert backend_for("ndt3d", str(MAP_3D), "no/such/log.mcap") == "ndt3d"  # given: the log is not read
    assert capsys.readouterr().err == ""
    argv = ["--map", str(MAP_3D), "--log", str(logs["no_imu"])]
    assert source_from_args(build_parser().parse_args(argv)).backend == "ndt3d"
    assert (
        capsys.readouterr().err
        == f"prism-loc: backend ndt3d: a point-cloud map (.pcd) and a log with /points + odometry {SUFFIX}\n"
    )
    assert source_from_args(build_parser().parse_args([*argv, "--backend", "fusion3d"])).backend == "fusion3d"
    assert source_from_args(build_parser().parse_args(["--map", str(MAP_2D), "--log", "x.mcap"])).backend == "laser2d"
    assert capsys.readouterr().err == ""  # the 2D default says nothing


@pytest.mark.parametrize("command", ["evaluate", "record"])
def test_evaluate_and_record_choose_too(command, tmp_path, capsys):
    # a 2D log (LaserScan, no PointCloud2) fits no point-cloud backend, registered now or later: the choice's
    # one-line error, before any replay or output folder
    log = str(ROOT / "maps" / "sample" / "drive.mcap")
    assert main([command, "--map", str(MAP_3D), "--log", log, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"prism-loc: error: {log}: no backend for a point-cloud map (.pcd) fits this log (it has /scan"
    )
    assert err.count("\n") == 1 and not (tmp_path / "out").exists()
