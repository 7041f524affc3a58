"""The studio on a live robot (`--connect`): the Live panel instead of the timeline, Pause freezes the view while the
estimator goes on, and a seed from the page reaches the robot as /initialpose. Against foxglove-sdk's server
(`tests/live_server.py`) serving the 2D sample at its recorded pace; about 8 s."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from live_server import SliceServer, write_slice
from log_subset import subset_log
from mcap.reader import make_reader
from polling import wait_until

from app.entry import build_parser
from app.studio.server import source_from_args, start_studio
from app.studio.studio import open_source
from prism_loc.errors import UserError
from prism_loc.io.cdr_decode import compile_decoder
from prism_loc.live.publish import POSE_TYPE

ROOT = Path(__file__).resolve().parents[1]
MAP = str(ROOT / "maps/sample/map.yaml")


def test_live_options_come_from_the_command_line_and_are_checked():
    parse = build_parser().parse_args
    source = source_from_args(parse(["--connect", "ws://robot:8765", "--map", MAP, "--record-to", "x.mcap"]))
    assert (source.mode, source.connect, source.backend, source.record_to, source.publish) == (
        "live",
        "ws://robot:8765",
        "laser2d",
        "x.mcap",
        False,
    )
    with pytest.raises(UserError, match="--connect needs --map"):
        source_from_args(parse(["--connect", "ws://robot:8765"]))
    with pytest.raises(UserError, match="cannot be combined with --log or --sample"):
        source_from_args(parse(["--connect", "ws://robot:8765", "--map", MAP, "--log", "drive.mcap"]))
    with pytest.raises(UserError, match="--record-to goes with --connect"):
        source_from_args(parse(["--record-to", "x.mcap"]))
    with pytest.raises(UserError, match="--publish goes with --connect"):
        source_from_args(parse(["--publish"]))
    with pytest.raises(UserError, match="expected a ws://HOST:PORT"):
        source_from_args(parse(["--connect", "file:///etc/passwd", "--map", MAP]))


@pytest.mark.parametrize(
    "topics, backend, why",
    [
        (None, "fusion3d", "/imu + /gnss + /points"),  # the 3D sample's topics, all of them
        (["/points", "/odom", "/tf", "/tf_static"], "ndt3d", "/points + odometry"),
        (["/points", "/tf_static"], "lidar3d", "/points"),
    ],
)
def test_a_pcd_map_live_takes_the_backend_the_robots_advertised_topics_fit(tmp_path, capsys, topics, backend, why):
    served = write_slice(ROOT / "maps/sample3d/drive.mcap", tmp_path / "slice.mcap", 0.3)
    if topics is not None:
        served = subset_log(served, tmp_path / "subset.mcap", topics)
    robot = SliceServer(served)
    try:
        args = build_parser().parse_args(["--connect", robot.url, "--map", str(ROOT / "maps/sample3d/map.pcd")])
        assert source_from_args(args).backend == backend
    finally:
        robot.stop()
    assert f"backend {backend}: a point-cloud map (.pcd) and a robot with {why} (" in capsys.readouterr().err


def decode_pose(schema_text: str, data: bytes):
    return compile_decoder(POSE_TYPE, schema_text, lambda d: None)(data)


def test_the_studio_runs_live_pauses_only_its_view_and_a_seed_reaches_the_robot(tmp_path):
    served = write_slice(ROOT / "maps/sample/drive.mcap", tmp_path / "slice.mcap", 6.0)
    robot = SliceServer(served)
    args = build_parser().parse_args(["--connect", robot.url, "--map", MAP, "--publish"])
    source = source_from_args(args)
    session = open_source(source)
    server, studio = start_studio("127.0.0.1", 0, source, opened=session)
    try:
        titles = [panel.title for panel in studio.panels]
        assert "Live" in titles and not {"Replay", "Data", "A/B"} & set(titles)
        wait_until(lambda: len(session.updates) >= 3, timeout=30, what="live filter updates")
        assert studio.controller.playing and studio.controller.live
        # Pause: the frames stop, the estimator goes on with what arrives
        studio.controller.playing = False

        # the frame the pause itself asks for: drawn once the renderer shows a paused frame of the session (not after
        # a fixed time; the renderer draws on its own thread, and its first frame, before the session, is paused too)
        def paused_frame_drawn() -> bool:
            frame = studio.renderer.last_frame
            return frame is not None and frame.time > 0 and not frame.playing

        wait_until(paused_frame_drawn, timeout=30, what="the paused frame")
        # one more update first: the paused frame's count is taken after its publication has been counted
        paused_at = len(session.updates)
        wait_until(lambda: len(session.updates) > paused_at, timeout=30, what="an update while paused")
        frames, updates = studio.controller.frames_published, len(session.updates)
        wait_until(lambda: len(session.updates) >= updates + 3, timeout=30, what="updates while paused")
        assert studio.controller.frames_published == frames
        # a seed from the page: ours, and the robot's /initialpose with the same pose and covariance
        pose, covariance = np.array([1.5, -0.5, 0.75]), np.diag([0.25, 0.25, 0.0685])
        event = studio.post_initial_pose(pose, covariance).result(10)
        assert event.kind == "initial_pose"
        wait_until(lambda: any(t == "/initialpose" for t, _, _ in robot.received), timeout=10, what="/initialpose")
        # a parameter changed in the page reaches the live estimator from its next update
        studio.set_param("sigma_hit", 0.35)
        applied = lambda: studio.controller.call(lambda s: s.estimator.params.sigma_hit)  # noqa: E731
        wait_until(lambda: applied() == 0.35, timeout=30, what="sigma_hit 0.35 in the live estimator")
    finally:
        studio.close()
        server.stop()
        robot.stop()
    (data,) = [d for t, _, d in robot.received if t == "/initialpose"]
    msg = decode_pose(robot.client_schemas["/initialpose"].decode(), data)  # by the schema the robot was given
    assert (msg.header.frame_id, msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) == ("map", event.stamp)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (p.x, p.y, p.z) == (1.5, -0.5, 0.0)
    assert 2 * np.arctan2(q.z, q.w) == pytest.approx(0.75, abs=1e-12) and (q.x, q.y) == (0.0, 0.0)
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(cov[np.ix_([0, 1, 5], [0, 1, 5])], covariance)
    # --publish: our estimate and status went to the robot too, each on its own topic
    topics = {t for t, _, _ in robot.received}
    assert {"/prism_loc/amcl_pose", "/diagnostics"} <= topics
    assert session.live.client.status == "closed" and session.done


def test_sigterm_ends_the_studio_with_the_live_recording_complete(tmp_path):
    """`timeout`, `docker stop` and systemd stop a studio with SIGTERM: the recording must still get its summary
    (a file without one is refused as truncated), as it does on Ctrl+C."""
    with socket.socket() as probe:  # a free port for the studio's page
        probe.bind(("127.0.0.1", 0))
        page_port = probe.getsockname()[1]
    served = write_slice(ROOT / "maps/sample/drive.mcap", tmp_path / "slice.mcap", 3.0)
    server = SliceServer(served)
    record = tmp_path / "live.mcap"
    studio = subprocess.Popen(
        [sys.executable, str(ROOT / "launch.py"), "--connect", server.url, "--map", MAP]
        + ["--port", str(page_port), "--record-to", str(record)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        server.wait_served()
        # the recorder's writer holds a chunk in memory, so the file's size says nothing: wait on what was sent
        wait_until(lambda: server.sent == len(server.rows), timeout=60, what="the slice to be served")
        studio.send_signal(signal.SIGTERM)
        out, _ = studio.communicate(timeout=60)
    finally:
        studio.kill()
        server.stop()
    assert studio.returncode == 0, out
    with open(record, "rb") as f:
        summary = make_reader(f).get_summary()  # None for a file cut off without its summary
    assert summary is not None and summary.statistics.message_count > 0, out
