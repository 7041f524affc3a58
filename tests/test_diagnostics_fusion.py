"""fusion3d's status, `prism_loc_fusion: fusion`: its values in the seed's order, and each rule on a log made to
trigger it (the 3D sample, and copies of it with a topic taken out)."""

from __future__ import annotations

from pathlib import Path

import pytest

from prism_loc.diagnostics import FUSION_STATUS_NAME, FUSION_VALUE_KEYS, DiagnosticsParams
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.replay.open_session import open_session

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
PARAMS = SAMPLE3D / "fusion3d.yaml"


def _without(path: Path, drop: tuple[str, ...]) -> Path:
    with Ros2McapWriter(path) as writer, open_log(SAMPLE3D / "drive.mcap") as reader:
        for message in reader.messages():
            if message.topic not in drop:
                writer.write(message.topic, message.msg, log_time=message.log_time)
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    if not (SAMPLE3D / "drive.mcap").exists():
        pytest.skip("maps/sample3d is missing")
    folder = tmp_path_factory.mktemp("fusion_diag")
    return {
        "no_points": _without(folder / "no_points.mcap", ("/points",)),
        "no_imu": _without(folder / "no_imu.mcap", ("/imu",)),
    }


def _session(log, map_path=SAMPLE3D / "map.pcd"):
    return open_session(log, map_path, backend="fusion3d", params_path=PARAMS)


def test_a_tracking_run_is_ok_with_the_fusion_values():
    session = _session(SAMPLE3D / "drive.mcap")
    session.run_until(session.start + 8.0)
    status = session.diagnostics()
    assert status.name == FUSION_STATUS_NAME and tuple(status.values) == FUSION_VALUE_KEYS
    assert status.level == "OK", status
    assert float(status.values["imu_rate_hz"]) == pytest.approx(200.0, rel=0.01)
    assert status.values["imu_gaps_total"] == "0" and status.values["yaw_source"] == "initial_pose"
    assert float(status.values["seconds_since_ndt_correction"]) < 0.5


def test_the_imu_stopping_is_an_error():
    session = _session(SAMPLE3D / "drive.mcap")
    session.run_until(session.start + 8.0)
    late = session.diagnostics(now=session.start + 8.0 + 3.0)  # 3 s without an IMU sample
    assert late.level == "ERROR" and late.message.startswith("IMU stopped: none for 3.0 s"), late


def test_no_ndt_correction_with_a_map_is_a_warning(logs):
    session = _session(logs["no_points"])
    session.run_until(session.start + 12.0)
    status = session.diagnostics()
    assert status.level == "WARN" and "no accepted NDT correction for" in status.message, status
    assert "the covariance grows" in status.message


def test_no_imu_is_an_error_after_the_startup_timeout(logs):
    session = _session(logs["no_imu"])
    session.diagnostics_params = DiagnosticsParams(startup_timeout_s=5.0)
    session.run_until(session.start + 8.0)
    status = session.diagnostics()
    assert status.level == "ERROR" and "no IMU after 5 s" in status.message, status
    assert "no IMU" not in session.diagnostics(now=session.start + 4.0).message  # within the startup timeout
