"""Live through a real Foxglove WebSocket server (foxglove-sdk's, `tests/live_server.py`) serving the bundled samples.

Each server sends a two-second slice of a sample at its recorded pace with its ROS 2 schemas and CDR bytes; the
reference is the replay of the same slice as a file. The live path decodes, orders and feeds with the log path's
code, so the same messages in the same order with the same seed give the same estimates: the bound is 1 cm (the
issue's), the runs below agree to the bit. Each test costs the slice's wall time plus its filter time (3-8 s).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from live_server import SliceServer, write_slice
from mcap.reader import make_reader
from polling import wait_until

from prism_loc.errors import UserError
from prism_loc.live.session import open_live, run_live
from prism_loc.replay.open_session import open_session

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = {
    "2d": (ROOT / "maps/sample/drive.mcap", ROOT / "maps/sample/map.yaml", "laser2d"),
    "3d": (ROOT / "maps/sample3d/drive.mcap", ROOT / "maps/sample3d/map.pcd", "ndt3d"),
}
SLICE_S = 2.0  # s of each sample served: 15 laser2d updates, 2 ndt3d updates
POSITION_BOUND_M = 0.01  # the issue's: live within 1 cm of the replay of the same messages


@pytest.fixture(scope="module")
def slices(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("live")
    return {name: write_slice(log, folder / f"{name}.mcap", SLICE_S) for name, (log, _, _) in SAMPLES.items()}


def replayed(path: Path, name: str):
    _, map_path, backend = SAMPLES[name]
    session = open_session(path, map_path, backend, seed=0)
    session.snapshot_interval = float("inf")
    session.run_to_end()
    return session.update_arrays()


def assert_same_trajectory(live, reference) -> None:
    assert len(live) == len(reference) > 0
    np.testing.assert_array_equal(live.stamp, reference.stamp)
    assert np.max(np.hypot(*(live.pose[:, :2] - reference.pose[:, :2]).T)) <= POSITION_BOUND_M
    np.testing.assert_array_equal(live.pose, reference.pose)  # same messages, order and seed: the same numbers


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_live_run_matches_the_replay_of_the_same_messages_and_its_recording_replays_to_it(slices, name, tmp_path):
    _, map_path, backend = SAMPLES[name]
    server = SliceServer(slices[name])
    try:
        session = open_live(server.url, map_path, backend, seed=0, record_to=tmp_path / "live.mcap")
        run_live(session, idle_s=1.0)
        session.close()
    finally:
        server.stop()
    assert session.skipped_messages()["count"] == 0
    reference = replayed(slices[name], name)
    assert_same_trajectory(session.update_arrays(), reference)
    # --record-to: the stream as it arrived (the subscribed topics), replayed by the file path: the same run
    assert_same_trajectory(replayed(tmp_path / "live.mcap", name), reference)
    assert set(session.live.subscribed) >= {"/tf_static", "/odom", "/scan" if name == "2d" else "/points"}


def test_the_live_session_refuses_what_the_command_line_got_wrong(tmp_path):
    _, map_path, _ = SAMPLES["2d"]
    with pytest.raises(UserError, match="expected a ws://HOST:PORT"):
        open_live("http://robot:8765", map_path)
    (tmp_path / "old.mcap").write_bytes(b"")
    with pytest.raises(UserError, match="the file exists"):
        open_live("ws://127.0.0.1:9", map_path, record_to=tmp_path / "old.mcap")
    started = time.monotonic()
    with pytest.raises(UserError, match="no Foxglove WebSocket server advertised any topic within 0.5 s"):
        open_live("ws://127.0.0.1:9", map_path, wait_s=0.5)  # port 9 (discard): nothing listens
    assert time.monotonic() - started < 5.0


def test_a_dropped_server_is_reconnected_to_and_the_session_runs_on(tmp_path):
    log, map_path, backend = SAMPLES["2d"]
    before, after = write_slice(log, tmp_path / "a.mcap", 1.0), write_slice(log, tmp_path / "b.mcap", 1.0, skip=1.5)
    server = SliceServer(before, pace=2.0)  # twice the recorded pace: the test waits less
    session = open_live(server.url, map_path, backend, seed=0)
    client = session.live.client
    try:
        run_live(session, idle_s=0.5)
        first = len(session.updates)
        port = server.server.port
        server.stop()
        wait_until(lambda: client.status.startswith("reconnecting"), timeout=10, what="the drop to be noticed")
        server = SliceServer(after, port=port, pace=2.0)  # the robot's bridge restarted on its port, time went on
        wait_until(lambda: client.connections == 2 and client.connected, timeout=20, what="a reconnection")
        wait_until(lambda: session.step() and len(session.updates) > first, timeout=20, what="updates after it")
    finally:
        session.close()
        server.stop()
    assert first > 0
    assert "/scan" in session.live.subscribed and client.connections == 2


def test_a_seed_from_the_page_is_in_the_recording_once_and_its_replay_follows_the_live_run(tmp_path):
    """The studio's seed (session event + /initialpose to the robot) is written to the recording where it came, so
    the replay re-seeds there too; the robot's echo of our own /initialpose (foxglove_bridge serves the topic back
    once we publish on it) is neither a second seed nor a second record."""
    log, map_path, backend = SAMPLES["2d"]
    served = write_slice(log, tmp_path / "slice.mcap", 3.0)
    server = SliceServer(served)
    try:
        session = open_live(server.url, map_path, backend, seed=0, record_to=tmp_path / "live.mcap")
        wait_until(lambda: session.step() and len(session.updates) >= 5, timeout=30, what="five live updates")
        estimate = session.update_arrays().pose[-1]
        pose, covariance = estimate[:3] + np.array([0.4, -0.3, 0.2]), np.diag([0.01, 0.01, 0.003])
        event = session.post_initial_pose(pose, covariance)  # what the studio's seed does, then the robot's copy
        assert session.live.publisher.initial_pose(pose, covariance, event.stamp, "map")
        wait_until(lambda: any(t == "/initialpose" for t, _, _ in server.received), timeout=10, what="/initialpose")
        (echo,) = [d for t, _, d in server.received if t == "/initialpose"]
        server.channels["/initialpose"].log(echo, log_time=int(event.stamp * 1e9))  # the bridge serves it back
        run_live(session, idle_s=1.0)
        session.close()
    finally:
        server.stop()
    live = session.update_arrays()
    after = live.stamp > event.stamp
    assert after.sum() >= 5 and np.hypot(*(live.pose[after][0, :2] - estimate[:2])) > 0.2  # it jumped to the seed
    assert session.live.echoes == 1 and session.skipped_messages()["count"] == 0
    with open(tmp_path / "live.mcap", "rb") as f:
        seeds = [m.log_time for _, c, m in make_reader(f).iter_messages(topics=["/initialpose"])]
    assert len(seeds) == 2  # the slice's own /initialpose at its start, and ours
    assert_same_trajectory(replayed(tmp_path / "live.mcap", "2d"), live)  # the seed in the file: the same run
