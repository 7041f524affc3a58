"""localization.mcap, as `evaluate` writes it: decoded by rosbags' AnyReader with the types of the file's own
schemas (no type store given), every topic with its count, one message of each checked against a session
replayed independently with the same arguments; the ParticleCloud block path against rosbags' serializer; the
recorder's fallbacks (no map -> odom, a twist) and decimation on a hand-built run."""

from __future__ import annotations

import math
from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from sim_fixtures import make_sim_world
from test_evaluate import _run  # the command parsed and run as on the command line
from test_global_localization import TWIN_WORLD

from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.evaluation.results_mcap import DIAGNOSTIC_NAME, ResultsRecorder, write_results_mcap
from prism_loc.io.log_base import seconds
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.ros_dicts import stamp_to_ros
from prism_loc.replay.open_session import open_session
from prism_loc.replay.timeline import StepResult

SCHEMA_DEPENDENCIES = {
    "nav2_msgs/msg/ParticleCloud": ["std_msgs/Header", "nav2_msgs/Particle", "geometry_msgs/Pose"],
    "diagnostic_msgs/msg/DiagnosticArray": ["diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue"],
    "geometry_msgs/msg/PoseArray": ["std_msgs/Header", "geometry_msgs/Pose"],
}


def _decoded(path) -> dict[str, list]:
    """topic -> [(log time s, message)], decoded with the types registered from the file's schemas."""
    messages = defaultdict(list)
    with AnyReader([path]) as reader:
        for connection, log_ns, raw in reader.messages():
            messages[connection.topic].append((seconds(log_ns), reader.deserialize(raw, connection.msgtype)))
    return messages


def _stamp(header) -> tuple[int, int]:
    return header.stamp.sec, header.stamp.nanosec


def _ros_stamp(t: float) -> tuple[int, int]:
    split = stamp_to_ros(t)
    return split["sec"], split["nanosec"]


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def _replay(world, global_localization: bool = False):
    """An independent session with evaluate's arguments: (session, the state after each update, the session's
    state after the first message at or past each 1 Hz tick, (stamp, state) after the first scan)."""
    session = open_session(
        world.log_path, map_path=world.map_yaml, backend="laser2d", seed=0, global_localization=global_localization
    )
    at_updates, at_ticks, first_scan = [], [], None
    while (result := session.step()) is not None:
        while len(at_ticks) <= session.duration and session.start + len(at_ticks) <= result.stamp:
            at_ticks.append(session.diagnostics(now=session.start + len(at_ticks)))
        if result.update is not None:
            at_updates.append(session.estimator.state())
        if result.topic == session.topics["scan"] and first_scan is None:
            first_scan = (result.stamp, session.estimator.state())
    session.run_to_end()
    return session, at_updates, at_ticks, first_scan


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    world = make_sim_world(tmp_path_factory)
    out = tmp_path_factory.mktemp("results_mcap")
    metrics = _run(world, out)
    return out / "localization.mcap", _decoded(out / "localization.mcap"), _replay(world), metrics


def test_every_topic_with_its_count_and_schema(tracked) -> None:
    path, messages, (session, at_updates, _, _), metrics = tracked
    updates = len(session.update_arrays())
    assert updates == len(at_updates) > 20
    # 1 Hz of log time over the log: ticks start + k s, k = 0 .. floor(duration)
    ticks = math.floor(session.duration) + 1
    counts = {topic: len(items) for topic, items in messages.items()}
    assert counts == {"/amcl_pose": updates, "/tf": updates, "/particle_cloud": updates, "/diagnostics": ticks}
    assert metrics["localization_mcap"] == {"messages_per_topic": counts, "particle_cloud_every_n_updates": 1}
    # no global localization ran: no candidates; laser2d reports no twist: no /odometry/filtered
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {schema.name: schema for schema in summary.schemas.values()}
    for name, dependencies in SCHEMA_DEPENDENCIES.items():
        if name in schemas:
            text = schemas[name].data.decode()
            assert schemas[name].encoding == "ros2msg"
            assert all(f"\nMSG: {dependency}\n" in text for dependency in dependencies), name
    assert "nav2_msgs/Particle[] particles" in schemas["nav2_msgs/msg/ParticleCloud"].data.decode()
    for topic, items in messages.items():  # log time = header stamp, in order
        times = [t for t, _ in items]
        assert times == sorted(times), topic


def test_pose_tf_and_particles_are_the_sessions(tracked) -> None:
    _, messages, (session, at_updates, _, _), _ = tracked
    updates = session.update_arrays()
    k = len(updates) // 2
    _, pose = messages["/amcl_pose"][k]
    assert pose.header.frame_id == "map" and _stamp(pose.header) == _ros_stamp(updates.stamp[k])
    p, q = pose.pose.pose.position, pose.pose.pose.orientation
    np.testing.assert_array_equal([p.x, p.y, p.z], updates.position[k])
    np.testing.assert_array_equal([q.x, q.y, q.z, q.w], updates.orientation[k])
    np.testing.assert_array_equal(pose.pose.covariance.reshape(6, 6), updates.pose_covariance[k])
    assert p.z == 0.0 and pose.pose.covariance[2 * 6 + 2] == 0.0  # planar: z = 0, no z variance

    _, tf = messages["/tf"][k]
    (transform,) = tf.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("map", "odom")
    t, r = transform.transform.translation, transform.transform.rotation
    np.testing.assert_allclose([t.x, t.y, _yaw(r)], at_updates[k].map_to_odom, atol=1e-12)
    np.testing.assert_allclose([t.x, t.y, _yaw(r)], session.map_to_odom_at(updates.stamp[k]), atol=1e-12)

    _, cloud = messages["/particle_cloud"][k]
    assert cloud.header.frame_id == "map" and _stamp(cloud.header) == _ros_stamp(updates.stamp[k])
    state = at_updates[k]
    assert len(cloud.particles) == len(state.particles) == updates.particle_count[k]
    got = np.array(
        [[c.pose.position.x, c.pose.position.y, _yaw(c.pose.orientation), c.weight] for c in cloud.particles]
    )
    np.testing.assert_array_equal(got[:, :2], state.particles[:, :2])
    np.testing.assert_array_equal(got[:, 3], state.weights)
    yaw_error = np.angle(np.exp(1j * (got[:, 2] - state.particles[:, 2])))
    assert np.abs(yaw_error).max() < 1e-12  # through sin / cos of the half angle and back


def test_diagnostics_at_one_hertz_carry_the_sessions_state(tracked) -> None:
    _, messages, (session, _, at_ticks, _), _ = tracked
    diagnostics = messages["/diagnostics"]
    for k, (t, array) in enumerate(diagnostics):
        assert t == pytest.approx(session.start + k, abs=1e-9)
        assert _stamp(array.header) == _ros_stamp(session.start + k)
    k = 10
    (status,) = diagnostics[k][1].status
    expected = at_ticks[k]  # the seed's status, as the studio's diagnostics panel shows it
    assert status.name == DIAGNOSTIC_NAME == expected.name and status.hardware_id == ""
    assert status.level == {"OK": 0, "WARN": 1, "ERROR": 2}[expected.level] and status.message == expected.message
    values = {kv.key: kv.value for kv in status.values}
    assert values == expected.values
    assert list(values)[:7] == ["n_eff", "particles", "covariance_trace_xy", "covariance_yaw", "input_rate_hz",
                                "seconds_since_last_input", "seconds_since_last_update"]  # fmt: skip
    assert float(values["particles"]) > 0 and float(values["input_rate_hz"]) == pytest.approx(10.0, rel=0.05)


def test_candidates_when_global_localization_ran(tmp_path_factory) -> None:
    twin = make_sim_world(tmp_path_factory, **TWIN_WORLD)
    out = tmp_path_factory.mktemp("results_mcap_global")
    metrics = _run(twin, out, "--global")
    messages = _decoded(out / "localization.mcap")
    session, at_updates, _, (stamp, state) = _replay(twin, global_localization=True)
    assert len(messages["/amcl_pose"]) == len(messages["/particle_cloud"]) == metrics["updates"] == len(at_updates)
    candidates = messages["/relocalization/candidates"]
    # one PoseArray at each change: the search's candidates at the first scan, then the verifier's re-matches
    assert 1 < len(candidates) <= metrics["skipped"]["messages_per_topic"]["/scan"]
    t, first = candidates[0]
    assert t == pytest.approx(stamp, abs=1e-9) and first.header.frame_id == "map"
    poses = np.array([[p.position.x, p.position.y, _yaw(p.orientation)] for p in first.poses])
    np.testing.assert_allclose(poses, state.candidates, atol=1e-12)
    arrays = [np.array([[p.position.x, p.position.y] for p in msg.poses]) for _, msg in candidates]
    assert all(not np.array_equal(a, b) for a, b in zip(arrays[:-1], arrays[1:], strict=True))  # each one a change


@pytest.mark.parametrize("frame", ["", "map", "odom_long_name"])
@pytest.mark.parametrize("n", [0, 1, 7])
def test_particle_block_is_what_rosbags_writes_element_by_element(tmp_path, frame, n) -> None:
    rng = np.random.default_rng(n)
    block = rng.normal(size=(n, 8))
    header = {"stamp": {"sec": 1_700_000_000, "nanosec": 5}, "frame_id": frame}
    elements = [
        {
            "pose": {
                "position": dict(zip("xyz", r[:3], strict=True)),
                "orientation": dict(zip("xyzw", r[3:7], strict=True)),
            },
            "weight": r[7],
        }
        for r in block
    ]
    with Ros2McapWriter(tmp_path / "x.mcap") as writer:
        fast = writer._serialize("nav2_msgs/msg/ParticleCloud", {"header": header, "particles": block})
        slow = writer._serialize("nav2_msgs/msg/ParticleCloud", {"header": header, "particles": elements})
    assert fast == slow


class _Estimator:
    """A backend with no map -> odom and no particles but a twist, as fusion3d will report it."""

    def __init__(self) -> None:
        self.pose = np.zeros(3)

    def state(self) -> EstimatorState:
        state = EstimatorState(stamp=0.0, pose=self.pose.copy(), diagnostics={"n": 1.5})
        state.twist = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.1])  # a field a backend may add
        return state


def _fake_session(updates: list[UpdateResult]) -> SimpleNamespace:
    estimator = _Estimator()
    arrays = SimpleNamespace(
        stamp=np.array([u.stamp for u in updates]),
        position=np.array([[u.pose[0], u.pose[1], 0.0] for u in updates]),
        orientation=np.array([[0.0, 0.0, math.sin(u.pose[2] / 2), math.cos(u.pose[2] / 2)] for u in updates]),
        pose_covariance=np.zeros((len(updates), 6, 6)),
    )
    return SimpleNamespace(
        topics={"scan": "/scan"},
        start=0.0,
        duration=2.5,
        params=SimpleNamespace(),
        estimator=estimator,
        state=estimator.state,
        updates=updates,
        update_arrays=lambda: _Arrays(arrays, len(updates)),
        odom_at=lambda t: None,
        end=2.5,
        diagnostics=lambda now=None: SimpleNamespace(
            name=DIAGNOSTIC_NAME, level=estimator.state().level, message=estimator.state().message, values={}
        ),
    )


class _Arrays(SimpleNamespace):
    def __init__(self, arrays: SimpleNamespace, n: int) -> None:
        super().__init__(**vars(arrays))
        self.n = n

    def __len__(self) -> int:
        return self.n


def test_without_map_to_odom_tf_is_map_to_base_and_a_twist_gives_odometry(tmp_path) -> None:
    updates = [UpdateResult(0.5 * k, np.array([k, 0.0, 0.1 * k]), np.eye(3), 1, 1.0, 1.0) for k in range(4)]
    session = _fake_session(updates)
    recorder = ResultsRecorder(session)
    for update in updates:
        session.estimator.pose = update.pose
        recorder.after_step(StepResult(update.stamp, "/scan", update))
    recorder.finish()
    counts = write_results_mcap(tmp_path / "r.mcap", session, recorder)
    assert counts == {"/tf": 4, "/amcl_pose": 4, "/odometry/filtered": 4, "/diagnostics": 3}
    messages = _decoded(tmp_path / "r.mcap")
    (transform,) = messages["/tf"][3][1].transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ("map", "base_link")
    assert transform.transform.translation.x == 3.0 and _yaw(transform.transform.rotation) == pytest.approx(0.3)
    odometry = messages["/odometry/filtered"][3][1]
    assert (odometry.header.frame_id, odometry.child_frame_id) == ("map", "base_link")
    assert odometry.twist.twist.linear.x == 0.5 and odometry.twist.twist.angular.z == 0.1
    assert odometry.pose.pose.position.x == 3.0
    # ticks 0, 1, 2 s: the first two at the updates at 0 and 1 s, the third after the run (the final state)
    assert [t for t, _ in messages["/diagnostics"]] == [0.0, 1.0, 2.0]


def test_particles_past_the_budget_keep_every_stride_th_update() -> None:
    status = SimpleNamespace(name=DIAGNOSTIC_NAME, level="OK", message="", values={})
    session = SimpleNamespace(
        topics={"scan": "/scan"}, start=0.0, duration=0.0, end=0.0, diagnostics=lambda now: status
    )
    particles, weights = np.zeros((10, 3)), np.full(10, 0.1)  # 320 B a cloud
    state = EstimatorState(particles=particles, weights=weights, map_to_odom=np.zeros(3))
    session.estimator = SimpleNamespace(state=lambda: state)
    session.state = session.estimator.state
    recorder = ResultsRecorder(session, particle_budget_bytes=320 * 4)
    for k in range(11):
        recorder.after_step(StepResult(float(k), "/scan", UpdateResult(float(k), np.zeros(3), np.eye(3), 10, 1, 1)))
    # 11 clouds do not fit 4: stride 4 keeps updates 0, 4, 8 (stride 2 would keep 6)
    assert recorder.cloud_stride == 4 and [c[0] for c in recorder.clouds] == [0, 4, 8]
    assert len(recorder.updates) == 11
