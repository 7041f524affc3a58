"""The replay Session: topic discovery and its errors, event order on the timeline, snapshots and seek
(bit-identical to an uninterrupted replay), restart, and the derived histories.

Most tests drive a recording estimator (it logs every call with its stamp and draws its "estimates" from
its seeded generator, so a wrong order or a lost RNG state changes the numbers) over a real simulated
drive; one runs laser2d itself through a seek.
"""

from __future__ import annotations

import copy
import subprocess
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from sim_fixtures import make_sim_world

from prism_loc import backends
from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.errors import UserError
from prism_loc.geometry import compose, quaternion_from_yaw
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan, OccupancyGridMsg, Odometry, TFMessage, Transform
from prism_loc.params import param
from prism_loc.replay.session import Session

T0 = 1_700_000_000.0  # s


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The shared default simulated drive (seed 0, 30 s; scans 10 Hz, odometry and ground truth 30 Hz)."""
    return make_sim_world(tmp_path_factory)


@dataclass(frozen=True)
class RecordingParams:
    noise_std: float = param(
        0.1, doc="std of the made-up estimate", group="test", unit="m", low=0.0, high=1.0, step=0.01
    )


class RecordingEstimator:
    """Logs (kind, stamp) of every input; updates at every scan once it has an initial pose."""

    name = "recording"
    Params = RecordingParams

    def __init__(self, params: RecordingParams, grid: OccupancyGrid, seed: int = 0) -> None:
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.calls: list[tuple[str, float]] = []
        self.pose: np.ndarray | None = None
        self.odom = np.zeros(3)

    def set_params(self, params: Any) -> None:
        self.calls.append(("params", params.noise_std))
        self.params = params

    def set_initial_pose(self, stamp: float, pose: np.ndarray, covariance: np.ndarray) -> None:
        self.calls.append(("initial_pose", stamp))
        self.pose = np.array(pose, dtype=float)

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.calls.append(("tf_static" if static else "tf", transform.stamp))

    def add_odometry(self, odometry: Odometry) -> None:
        self.calls.append(("odom", odometry.stamp))
        self.odom = np.array([odometry.position[0], odometry.position[1], 0.0])

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        self.calls.append(("scan", scan.stamp))
        if self.pose is None:
            return None
        self.pose = self.pose + self.rng.normal(0.0, self.params.noise_std, 3)
        return UpdateResult(scan.stamp, self.pose.copy(), np.eye(3), 100, 50.0, 1.0)

    def add_point_cloud(self, cloud: Any) -> None:
        return None

    def snapshot(self) -> Any:
        return copy.deepcopy((self.calls, self.rng.bit_generator.state, self.pose, self.params, self.odom))

    def restore(self, snapshot: Any) -> None:
        calls, rng_state, self.pose, self.params, self.odom = copy.deepcopy(snapshot)
        self.calls = calls
        self.rng.bit_generator.state = rng_state

    def state(self) -> EstimatorState:
        m2o = None if self.pose is None else compose(self.pose, -self.odom)
        return EstimatorState(pose=self.pose, map_to_odom=m2o)


@pytest.fixture
def recording(monkeypatch):
    monkeypatch.setitem(backends.BACKENDS, "recording", RecordingEstimator)  # one registry line, as a backend is


def _session(world, **kwargs) -> Session:
    return Session(world.log_path, grid=world.grid, backend=kwargs.pop("backend", "recording"), **kwargs)


def test_topics_are_found_by_type_and_conventional_name(world, recording):
    s = _session(world)
    assert s.topics == {
        "reference": "/ground_truth",
        "tf": "/tf",
        "tf_static": "/tf_static",
        "scan": "/scan",
        "points": None,
        "imu": None,
        "gnss": None,
        "odom": "/odom",
        "initialpose": "/initialpose",
        "map": "/map",
    }
    assert s.odometry.topic == "/odom"


def test_named_topics_are_checked(world, recording):
    with pytest.raises(
        UserError, match=r"topic /odom \(scan\) is nav_msgs/msg/Odometry, expected sensor_msgs/msg/LaserScan"
    ):
        _session(world, topics={"scan": "/odom"})
    with pytest.raises(UserError, match=r"no topic /lidar for the scan \(topics: /cmd_vel, /ground_truth"):
        _session(world, topics={"scan": "/lidar"})
    with pytest.raises(UserError, match="topics: unknown role.* laser"):
        _session(world, topics={"laser": "/scan"})
    # An Odometry topic is a valid reference; then /odom is both odometry and reference.
    s = _session(world, topics={"reference": "/odom"})
    assert s.topics["reference"] == "/odom" and s.topics["odom"] == "/odom"


def _write_log(path, with_scan=True, with_odom=True, with_map=True, odom_tf=False):
    scan = LaserScan(
        T0 + 0.1, "laser", -1.0, 1.0, 1.0, 0.0, 0.1, 0.1, 10.0, np.ones(3, np.float32), np.zeros(0, np.float32)
    )
    grid = OccupancyGridMsg(T0, "map", 0.5, 2, 2, np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros((2, 2), np.int8))
    tf = TFMessage([Transform(T0 + 0.1, "map", "odom", np.zeros(3), quaternion_from_yaw(0.0))], static=False)
    if odom_tf:
        tf.transforms.append(
            Transform(T0 + 0.1, "odom", "base_link", np.array([1.0, 2.0, 0]), quaternion_from_yaw(0.5))
        )
    with Ros2McapWriter(path) as w:
        if with_map:
            w.write("/map", grid)
        w.write("/tf", tf)  # map -> odom only: no odometry edge
        if with_odom:
            w.write(
                "/odom",
                Odometry(
                    T0 + 0.1,
                    "odom",
                    "base_link",
                    np.zeros(3),
                    np.array([0, 0, 0, 1.0]),
                    np.eye(6),
                    np.zeros(3),
                    np.zeros(3),
                    np.eye(6),
                ),
            )
        if with_scan:
            w.write("/scan", scan)
    return path


def test_log_errors_name_what_is_missing(tmp_path, recording):
    with pytest.raises(
        UserError,
        match=r"no_scan\.mcap: no sensor_msgs/msg/LaserScan or sensor_msgs/msg/PointCloud2 topic for backend recording",
    ):
        Session(_write_log(tmp_path / "no_scan.mcap", with_scan=False), backend="recording")
    with pytest.raises(
        UserError, match=r"no_odom\.mcap: no odometry: no nav_msgs/msg/Odometry topic and no /tf odom -> base"
    ):
        Session(_write_log(tmp_path / "no_odom.mcap", with_odom=False), backend="recording")
    with pytest.raises(UserError, match=r"no_map\.mcap: no map given and the log has no nav_msgs/msg/OccupancyGrid"):
        Session(_write_log(tmp_path / "no_map.mcap", with_map=False), backend="recording")
    s = Session(_write_log(tmp_path / "ok.mcap"), backend="recording")  # the map comes from /map
    assert (s.grid.width, s.grid.height, s.grid.resolution) == (2, 2, 0.5)
    with pytest.raises(UserError, match="backend 'nope' is unknown; known backends: fusion3d, laser2d, lidar3d, ndt3d"):
        Session(tmp_path / "ok.mcap", backend="nope")


def test_odometry_from_tf_when_there_is_no_odometry_topic(tmp_path, recording):
    s = Session(_write_log(tmp_path / "tf_odom.mcap", with_odom=False, odom_tf=True), backend="recording")
    assert (s.odometry.topic, s.odometry.parent, s.odometry.child) == (None, "odom", "base_link")
    s.run_to_end()
    np.testing.assert_allclose(s.odometry_path(), [[T0 + 0.1, 1.0, 2.0, 0.5]])


def test_step_walks_the_log_in_stamp_order(world, recording):
    s = _session(world)
    results = []
    while (result := s.step()) is not None:
        results.append(result)
    assert s.done and s.progress == 1.0 and s.step() is None
    stamps = np.array([r.stamp for r in results if r.topic != "/tf_static"])
    assert np.all(np.diff(stamps) >= 0)
    assert [r.topic for r in results].count("/scan") == len(world.scan_stamps)
    assert sum(r.update is not None for r in results) == len(s.updates) > 0


def test_an_event_comes_after_the_messages_of_its_stamp_and_before_later_ones(world, recording):
    s = _session(world, use_log_initial_pose=False)
    stamp = float(world.scan_stamps[30])  # exactly a scan stamp: the scan goes first
    s.post_initial_pose(np.array([1.0, 2.0, 0.0]), np.eye(3) * 0.01, stamp=stamp)
    s.set_params(RecordingParams(noise_std=0.0), stamp=stamp)
    s.run_to_end()
    calls = s.estimator.calls
    at = calls.index(("initial_pose", stamp))
    assert calls[at + 1] == ("params", 0.0)  # same stamp: insertion order
    before = [t for kind, t in calls[:at] if kind != "tf_static"]
    after = [t for kind, t in calls[at + 2 :] if kind != "tf_static"]
    assert max(before) == stamp and ("scan", stamp) in calls[:at]
    assert min(after) > stamp
    # No update before the initial pose; after it, noise 0: every update returns the posted pose.
    poses = s.update_arrays().pose
    assert len(poses) == np.count_nonzero(world.scan_stamps > stamp)
    np.testing.assert_array_equal(poses, np.tile([1.0, 2.0, 0.0], (len(poses), 1)))
    assert [e.kind for e in s.events] == ["initial_pose", "params"]


def test_log_initial_pose_is_fed_unless_disabled(world, recording):
    s = _session(world)
    s.run_to_end()
    assert ("initial_pose", world.initial_pose_stamp) in s.estimator.calls
    assert len(s.updates) == np.count_nonzero(world.scan_stamps >= world.initial_pose_stamp)
    s = _session(world, use_log_initial_pose=False)
    s.run_to_end()
    assert not any(kind == "initial_pose" for kind, _ in s.estimator.calls) and len(s.updates) == 0
    assert s.counts["sensor messages without update"] == len(world.scan_stamps)


def test_a_user_seed_is_not_undone_by_a_later_log_initial_pose(world, recording):
    s = _session(world)
    s.post_initial_pose(np.array([1.0, 2.0, 0.0]), np.eye(3) * 0.01, stamp=world.start_stamp + 0.1)
    s.run_to_end()
    # the user's seed at +0.1 s is applied; the log's /initialpose at +0.5 s is skipped and counted
    assert [c for c in s.estimator.calls if c[0] == "initial_pose"] == [("initial_pose", world.start_stamp + 0.1)]
    assert s.counts["log /initialpose ignored after a user seed"] == 1
    # a seed posted after the log's pose leaves the log's pose in place before it
    s = _session(world)
    s.post_initial_pose(np.array([1.0, 2.0, 0.0]), np.eye(3) * 0.01, stamp=world.initial_pose_stamp + 1.0)
    s.run_to_end()
    seeds = [c[1] for c in s.estimator.calls if c[0] == "initial_pose"]
    assert seeds == [world.initial_pose_stamp, world.initial_pose_stamp + 1.0]


def test_seek_back_and_forth_equals_an_uninterrupted_replay(world, recording):
    full = _session(world)
    full.run_to_end()
    s = _session(world)
    s.run_until(world.start_stamp + 15.0)
    assert len(s._snapshots) >= 7  # one at the first message, then every 2 s of log time
    for t in (12.3, 0.05, 7.77, 19.0, 3.0):
        s.seek(world.start_stamp + t)
        assert s.time == world.start_stamp + t
        assert all(u.stamp <= world.start_stamp + t for u in s.updates)
    s.run_to_end()
    assert s.estimator.calls == full.estimator.calls
    np.testing.assert_array_equal(s.update_arrays().pose, full.update_arrays().pose)
    np.testing.assert_array_equal(s.odometry_path(), full.odometry_path())
    np.testing.assert_array_equal(s.reference_path(), full.reference_path())


def test_an_event_in_the_past_replays_from_before_it(world, recording):
    stamp = world.start_stamp + 6.02
    late = _session(world)
    late.run_until(world.start_stamp + 14.0)
    late.set_params(RecordingParams(noise_std=0.5), stamp=stamp)  # behind the replay: recomputed at once
    assert late.time == world.start_stamp + 14.0
    assert ("params", 0.5) in late.estimator.calls and late.params_in_effect.noise_std == 0.5
    late.run_to_end()
    early = _session(world)
    early.set_params(RecordingParams(noise_std=0.5), stamp=stamp)
    early.run_to_end()
    assert late.estimator.calls == early.estimator.calls
    np.testing.assert_array_equal(late.update_arrays().pose, early.update_arrays().pose)


def test_restart_keeps_events_unless_told_and_takes_a_new_seed(world, recording):
    s = _session(world)
    s.set_params(RecordingParams(noise_std=0.0), stamp=world.start_stamp + 10.0)
    s.run_to_end()
    first = s.update_arrays().pose.copy()
    s.restart()
    s.run_to_end()
    np.testing.assert_array_equal(s.update_arrays().pose, first)
    s.restart(seed=1)
    s.run_to_end()
    assert not np.array_equal(s.update_arrays().pose, first)
    s.restart(keep_events=False)
    assert s.events == [] and s.time == s.start and len(s.updates) == 0


def test_rerun_from_here_drops_later_parameter_changes(world, recording):
    s = _session(world)
    s.set_params(RecordingParams(noise_std=0.3), stamp=world.start_stamp + 15.0)
    s.run_until(world.start_stamp + 5.0)
    s.rerun_from_here(RecordingParams(noise_std=0.0))
    assert [(e.kind, e.stamp, e.payload.noise_std) for e in s.events] == [("params", world.start_stamp + 5.0, 0.0)]
    assert s.params_in_effect.noise_std == 0.0  # applied at once: the app shows it
    s.run_to_end()
    after = s.update_arrays()
    later = after.pose[after.stamp > world.start_stamp + 5.0]
    np.testing.assert_array_equal(later, np.tile(later[0], (len(later), 1)))


def test_histories_and_pose_at(world, recording):
    s = _session(world)
    s.run_until(world.start_stamp + 10.0)
    ref = s.reference_path()
    # /ground_truth at 30 Hz from the start: the samples with stamp <= 10 s, exactly the simulator's poses.
    n = np.count_nonzero(world.truth_t <= world.start_stamp + 10.0)
    np.testing.assert_array_equal(ref[:, 0], world.truth_t[:n])
    np.testing.assert_allclose(ref[:, 1:], world.truth_pose[:n], atol=1e-9)
    # pose_at between scans: the last map -> odom (+) the odometry interpolated at t.
    t = world.start_stamp + 9.95
    m2o = s.map_to_odom_at(t)
    odom = s.odometry_path()
    assert odom.shape[1] == 4 and odom[-1, 0] <= world.start_stamp + 10.0
    expected = compose(m2o, s._odom.at(t))
    np.testing.assert_array_equal(s.pose_at(t), expected)
    assert s.pose_at(world.start_stamp - 1.0) is None  # before any estimate


def test_laser2d_seek_is_bit_identical(world):
    full = Session(world.log_path, grid=world.grid)
    full.run_to_end()
    s = Session(world.log_path, grid=world.grid)
    s.run_until(world.start_stamp + 16.0)
    s.seek(world.start_stamp + 4.1)
    s.seek(world.start_stamp + 9.0)
    s.run_to_end()
    a, b = full.update_arrays(), s.update_arrays()
    assert len(a) > 10
    np.testing.assert_array_equal(a.stamp, b.stamp)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    np.testing.assert_array_equal(full.estimator.state().particles, s.estimator.state().particles)


def test_core_never_imports_viser(world):
    # In a fresh interpreter: the studio's tests import viser into this one.
    code = (
        "import sys; from prism_loc.replay.session import Session; "
        f"s = Session({str(world.log_path)!r}); s.run_until(s.start + 1.0); "
        "assert len(s.updates) > 0; print('viser' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_snapshot_store_due_usable_and_dropped():
    from prism_loc.replay.snapshots import Snapshot, SnapshotStore

    store = SnapshotStore(Snapshot(-np.inf, None, (0,), None, {}), interval=2.0)
    assert store.due(5.0)  # only the one before the first message: take one at once
    store.add(Snapshot(5.0, None, (10,), None, {}))
    assert not store.due(6.9) and store.due(7.0)  # 2 s of log time after the last one
    store.add(Snapshot(7.0, None, (30,), None, {}))
    assert store.latest_usable(8.0, [30]).stamp == 7.0
    assert store.latest_usable(8.0, [29]).stamp == 5.0  # its histories were discarded: the one before
    assert store.latest_usable(4.0, [30]).stamp == -np.inf
    store.drop_from(5.0)  # an event at 5.0 is in neither
    assert [s.stamp for s in store] == [-np.inf]
