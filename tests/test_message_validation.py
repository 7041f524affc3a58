"""Every number an estimator reads is checked where a ROS message becomes a dataclass (ros_convert + message_checks):
a bad one is a BadMessage whose one line names topic, stamp, field and what was expected; the TF buffer keeps
non-finite transforms out; the map refuses what cannot be a map. A property test feeds arbitrary floats to every
numeric field of every message type: from_ros returns finite used fields or raises BadMessage, nothing else."""

from __future__ import annotations

import copy
import math
import re
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from prism_loc import messages as m
from prism_loc.errors import BadMessage, UserError
from prism_loc.io.ros_convert import from_ros
from prism_loc.io.ros_dicts import to_ros_dict
from prism_loc.maps.grid_message import grid_from_message
from prism_loc.tf_buffer import TfBuffer

STAMP = 12.3  # s: "12.300 s" in every message
UNIT_Q = np.array([0.0, 0.0, 0.0, 1.0])


def ns(value: Any) -> Any:
    """to_ros_dict's nested dicts -> attribute objects, as a decoder hands them to from_ros."""
    if isinstance(value, dict):
        return SimpleNamespace(**{k: ns(v) for k, v in value.items()})
    if isinstance(value, list):
        return [ns(v) for v in value]
    return value


def scan(**changes: Any) -> m.LaserScan:
    # 5 beams from -0.2 rad in steps of 0.1 rad: angle_max = -0.2 + 4 * 0.1 = 0.2
    fields = dict(
        stamp=STAMP,
        frame_id="laser",
        angle_min=-0.2,
        angle_max=0.2,
        angle_increment=0.1,
        time_increment=0.001,
        scan_time=0.1,
        range_min=0.1,
        range_max=10.0,
        ranges=np.array([1.0, np.nan, np.inf, 2.0, 3.0], np.float32),
        intensities=np.zeros(0, np.float32),
    )
    fields.update(changes)
    return m.LaserScan(**fields)


def samples() -> dict[str, tuple[str, Any]]:
    """topic -> (ROS type, a good message) of every type with numbers."""
    cov6 = np.diag([0.25, 0.25, 0.0, 0.0, 0.0, 0.07])
    return {
        "/scan": ("sensor_msgs/msg/LaserScan", scan()),
        "/odom": (
            "nav_msgs/msg/Odometry",
            m.Odometry(
                STAMP, "odom", "base_link", np.array([1.0, 2.0, 0.0]), UNIT_Q, cov6, np.ones(3), np.ones(3), cov6
            ),
        ),
        "/tf": (
            "tf2_msgs/msg/TFMessage",
            m.TFMessage(
                [
                    m.Transform(STAMP, "map", "odom", np.zeros(3), UNIT_Q),
                    m.Transform(STAMP, "odom", "base_link", np.array([1.0, 0.0, 0.0]), UNIT_Q),
                ],
                static=False,
            ),
        ),
        "/ground_truth": ("geometry_msgs/msg/PoseStamped", m.PoseStamped(STAMP, "map", np.ones(3), UNIT_Q)),
        "/initialpose": (
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            m.PoseWithCovarianceStamped(STAMP, "map", np.ones(3), UNIT_Q, cov6),
        ),
        "/imu": (
            "sensor_msgs/msg/Imu",
            m.Imu(STAMP, "imu", UNIT_Q, np.zeros(3), np.array([0.0, 0.0, 9.81]), np.eye(3), np.eye(3), np.eye(3)),
        ),
        "/fix": (
            "sensor_msgs/msg/NavSatFix",
            m.NavSatFix(STAMP, "gps", 48.1, 11.5, 520.0, 0, 1, np.eye(3), 2),
        ),
        "/map": (
            "nav_msgs/msg/OccupancyGrid",
            m.OccupancyGridMsg(STAMP, "map", 0.05, 3, 2, np.zeros(3), UNIT_Q, np.zeros((2, 3), np.int8)),
        ),
        "/cmd_vel": ("geometry_msgs/msg/Twist", m.Twist(STAMP, np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, 0.3]))),
    }


def ros(topic: str) -> tuple[str, SimpleNamespace]:
    ros_type, msg = samples()[topic]
    return ros_type, ns(to_ros_dict(msg))


def convert(topic: str, obj: SimpleNamespace, ros_type: str | None = None) -> Any:
    return from_ros(ros_type or samples()[topic][0], obj, topic=topic, log_time=STAMP)


def bad(topic: str, obj: SimpleNamespace, expected: str) -> None:
    """from_ros raises BadMessage whose whole one-line text is `expected`."""
    with pytest.raises(BadMessage) as caught:
        convert(topic, obj)
    assert str(caught.value) == expected
    assert "\n" not in str(caught.value)
    assert isinstance(caught.value, UserError)


def test_good_samples_convert_unchanged():
    for topic, (ros_type, msg) in samples().items():
        back = from_ros(ros_type, ns(to_ros_dict(msg)), topic=topic, log_time=STAMP)
        assert type(back) is type(msg), topic


# --- LaserScan geometry -----------------------------------------------------------------------------------


def test_scan_angle_increment_zero_is_the_briefs_example():
    _, obj = ros("/scan")
    obj.angle_increment = 0.0
    bad("/scan", obj, "/scan at 12.300 s: angle_increment is 0; expected a non-zero beam spacing")


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        (
            "angle_increment",
            math.nan,
            "angle_increment is nan; expected a finite value with |angle_increment| <= 6.28319 rad",
        ),
        ("angle_min", math.inf, "angle_min is inf; expected a finite value with |angle_min| <= 12.5664 rad"),
        ("angle_max", 1e200, "angle_max is 1e+200; expected a finite value with |angle_max| <= 12.5664 rad"),
        (
            "time_increment",
            -math.inf,
            "time_increment is -inf; expected a finite time between beams in s (0: not given)",
        ),
        ("scan_time", math.nan, "scan_time is nan; expected a finite time >= 0 s (0: not given)"),
        ("scan_time", -0.1, "scan_time is -0.1; expected a finite time >= 0 s (0: not given)"),
        ("range_min", -1.0, "range_min is -1; expected a finite range in [0, 100000) m"),
        ("range_max", math.inf, "range_max is inf; expected a finite range in (range_min 0.1, 100000] m"),
        ("range_max", 0.05, "range_max is 0.05; expected a finite range in (range_min 0.1, 100000] m"),
    ],
)
def test_scan_numbers_must_be_finite_and_sane(field: str, value: float, expected: str):
    _, obj = ros("/scan")
    setattr(obj, field, value)
    bad("/scan", obj, f"/scan at 12.300 s: {expected}")


def test_scan_increment_sign_must_follow_min_to_max():
    _, obj = ros("/scan")
    obj.angle_increment = -0.1  # min -0.2 < max 0.2, so beams must go up
    bad(
        "/scan",
        obj,
        "/scan at 12.300 s: angle_increment is -0.1; expected the sign of angle_max - angle_min = 0.4 rad "
        "(angle_min -0.2, angle_max 0.2)",
    )
    # a reversed sweep (max < min, negative increment) is a real driver's, and fine
    obj.angle_min, obj.angle_max = 0.2, -0.2
    assert convert("/scan", obj).angle_increment == pytest.approx(-0.1)


def test_scan_beam_count_must_match_the_geometry():
    _, obj = ros("/scan")
    obj.angle_increment = 0.01  # (0.2 + 0.2) / 0.01 + 1 = 41 beams expected, 5 given
    bad(
        "/scan",
        obj,
        "/scan at 12.300 s: len(ranges) is 5; expected (angle_max - angle_min) / angle_increment + 1 = 41.0 beams "
        "(angle_min -0.2, angle_max 0.2, angle_increment 0.01 rad)",
    )
    # one beam off (angle_max one step past the last beam, as some drivers write it) is accepted
    obj.angle_increment, obj.angle_max = 0.1, 0.3
    assert len(convert("/scan", obj).ranges) == 5


def test_scan_nan_and_inf_ranges_are_data_not_errors():
    _, obj = ros("/scan")
    msg = convert("/scan", obj)
    assert np.isnan(msg.ranges[1]) and np.isinf(msg.ranges[2])


@pytest.mark.parametrize(
    ("sec", "nanosec", "shown"), [(math.nan, 0, "nan"), (-5, 0, "-5"), (1e200, 0, "1e+200"), (math.inf, 0, "inf")]
)
def test_header_stamp_must_be_finite_and_non_negative(sec: float, nanosec: int, shown: str):
    _, obj = ros("/scan")
    obj.header.stamp = SimpleNamespace(sec=sec, nanosec=nanosec)
    bad("/scan", obj, f"/scan: header.stamp is {shown}; expected a finite time in [0, 4294967296] s")


# --- poses, quaternions, twists -----------------------------------------------------------------------------

UNIT_EXPECTED = "expected a unit quaternion x, y, z, w (|q|^2 within 0.01 of 1, as tf2 accepts)"


def test_odometry_zero_quaternion():
    _, obj = ros("/odom")
    obj.pose.pose.orientation = SimpleNamespace(x=0.0, y=0.0, z=0.0, w=0.0)
    bad("/odom", obj, f"/odom at 12.300 s: pose.pose.orientation is [0, 0, 0, 0]; {UNIT_EXPECTED}")


def test_slightly_non_unit_quaternion_is_normalised_a_far_one_refused():
    _, obj = ros("/odom")
    obj.pose.pose.orientation = SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.004)  # |q|^2 = 1.008 < 1 + 0.01
    np.testing.assert_allclose(convert("/odom", obj).orientation, [0.0, 0.0, 0.0, 1.0], rtol=0, atol=1e-15)
    obj.pose.pose.orientation.w = 1.006  # |q|^2 = 1.012: tf2 refuses it (TF_DENORMALIZED_QUATERNION)
    bad("/odom", obj, f"/odom at 12.300 s: pose.pose.orientation is [0, 0, 0, 1.006]; {UNIT_EXPECTED}")


def test_odometry_absurd_position_and_nan_twist():
    _, obj = ros("/odom")
    obj.pose.pose.position.x = 1e200
    bad(
        "/odom",
        obj,
        "/odom at 12.300 s: pose.pose.position is [1e+200, 2, 0]; expected finite x, y, z with |each| <= 1e+07 m",
    )
    _, obj = ros("/odom")
    obj.twist.twist.angular.z = math.nan
    bad(
        "/odom",
        obj,
        "/odom at 12.300 s: twist.twist.angular is [1, 1, nan]; expected finite x, y, z with |each| <= 1000 rad/s",
    )


def test_tf_names_the_transform_and_its_frames():
    _, obj = ros("/tf")
    obj.transforms[1].transform.translation.y = math.inf
    bad(
        "/tf",
        obj,
        "/tf at 12.300 s: transforms[1] (odom -> base_link) transform.translation is [1, inf, 0]; "
        "expected finite x, y, z with |each| <= 1e+07 m",
    )
    _, obj = ros("/tf")
    obj.transforms[0].transform.rotation = SimpleNamespace(x=math.nan, y=0.0, z=0.0, w=1.0)
    bad(
        "/tf",
        obj,
        f"/tf at 12.300 s: transforms[0] (map -> odom) transform.rotation is [nan, 0, 0, 1]; {UNIT_EXPECTED}",
    )


def test_initialpose_nan_pose_and_nan_covariance():
    _, obj = ros("/initialpose")
    obj.pose.pose.position.y = math.nan
    bad(
        "/initialpose",
        obj,
        "/initialpose at 12.300 s: pose.pose.position is [1, nan, 1]; expected finite x, y, z with |each| <= 1e+07 m",
    )
    _, obj = ros("/initialpose")
    covariance = np.array(obj.pose.covariance, dtype=float)
    covariance[7] = math.nan  # row 1, column 1: var(y)
    obj.pose.covariance = covariance
    bad(
        "/initialpose",
        obj,
        "/initialpose at 12.300 s: pose.covariance[7] is nan; expected finite covariance entries with |c| <= 1e+14",
    )


def test_pose_stamped_nan_orientation():
    _, obj = ros("/ground_truth")
    obj.pose.orientation.w = math.nan
    bad("/ground_truth", obj, f"/ground_truth at 12.300 s: pose.orientation is [0, 0, 0, nan]; {UNIT_EXPECTED}")


def test_imu_checks_only_what_it_gives():
    _, obj = ros("/imu")
    obj.orientation = SimpleNamespace(x=0.0, y=0.0, z=0.0, w=0.0)
    bad("/imu", obj, f"/imu at 12.300 s: orientation is [0, 0, 0, 0]; {UNIT_EXPECTED}")
    # REP-145: orientation_covariance[0] = -1 says "no orientation"; the zero quaternion is then not an error
    covariance = np.zeros(9)
    covariance[0] = -1.0
    obj.orientation_covariance = covariance
    assert convert("/imu", obj).orientation_covariance[0, 0] == -1.0
    obj.angular_velocity.z = math.inf
    bad(
        "/imu",
        obj,
        "/imu at 12.300 s: angular_velocity is [0, 0, inf]; expected finite x, y, z with |each| <= 1000 rad/s",
    )


def test_navsatfix_needs_a_position_only_with_a_fix():
    _, obj = ros("/fix")
    obj.latitude = math.nan
    bad("/fix", obj, "/fix at 12.300 s: latitude is nan; expected a finite value with |latitude| <= 90 deg")
    obj.status.status = -1  # STATUS_NO_FIX: the position is not a reading
    assert math.isnan(convert("/fix", obj).latitude)
    _, obj = ros("/fix")
    obj.altitude = math.nan  # "quiet NaN if no altitude is available" (sensor_msgs/NavSatFix)
    assert math.isnan(convert("/fix", obj).altitude)
    obj.longitude = 200.0
    bad("/fix", obj, "/fix at 12.300 s: longitude is 200; expected a finite value with |longitude| <= 180 deg")


def test_twist_nan():
    _, obj = ros("/cmd_vel")
    obj.linear.x = math.nan
    bad("/cmd_vel", obj, "/cmd_vel at 12.300 s: linear is [nan, 0, 0]; expected finite x, y, z with |each| <= 1000 m/s")


# --- the map ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("value", "shown"), [(0.0, "0"), (math.nan, "nan"), (-0.05, "-0.05"), (1e308, "1e+308")])
def test_map_resolution_must_be_a_positive_cell_size(value: float, shown: str):
    _, obj = ros("/map")
    obj.info.resolution = value
    bad("/map", obj, f"/map at 12.300 s: info.resolution is {shown}; expected a finite cell size in (0, 1000] m")


def test_map_origin_and_size():
    _, obj = ros("/map")
    obj.info.origin.position.x = math.nan
    bad(
        "/map",
        obj,
        "/map at 12.300 s: info.origin.position is [nan, 0, 0]; expected finite x, y, z with |each| <= 1e+07 m",
    )
    _, obj = ros("/map")
    obj.info.width = 4
    bad("/map", obj, "/map at 12.300 s: len(data) is 6 cells; expected width * height = 4 x 2 = 8")


def test_grid_from_message_refuses_what_cannot_be_a_map():
    empty = m.OccupancyGridMsg(0.0, "map", 0.05, 0, 0, np.zeros(3), UNIT_Q, np.zeros((0, 0), np.int8))
    with pytest.raises(UserError, match=r"^/map: OccupancyGrid has 0 x 0 cells: expected a map of at least one cell$"):
        grid_from_message(empty, topic="/map")
    nan_resolution = m.OccupancyGridMsg(0.0, "map", math.nan, 1, 1, np.zeros(3), UNIT_Q, np.zeros((1, 1), np.int8))
    with pytest.raises(UserError, match=r"^/map: OccupancyGrid resolution nan: expected a positive cell size in m$"):
        grid_from_message(nan_resolution, topic="/map")
    no_rotation = m.OccupancyGridMsg(0.0, "map", 0.05, 1, 1, np.zeros(3), np.zeros(4), np.zeros((1, 1), np.int8))
    with pytest.raises(
        UserError, match=r"^/map: OccupancyGrid origin .*expected finite numbers and a non-zero quaternion$"
    ):
        grid_from_message(no_rotation, topic="/map")


# --- the TF buffer ----------------------------------------------------------------------------------------


def test_non_finite_transforms_never_enter_the_buffer():
    tf = TfBuffer()
    tf.add(m.Transform(1.0, "odom", "base_link", np.array([1.0, 0.0, 0.0]), UNIT_Q))
    tf.add(m.Transform(2.0, "odom", "base_link", np.array([3.0, 0.0, 0.0]), UNIT_Q))
    tf.add(m.Transform(1.5, "odom", "base_link", np.array([np.nan, 0.0, 0.0]), UNIT_Q))
    tf.add(m.Transform(1.6, "odom", "base_link", np.zeros(3), np.zeros(4)))
    tf.add(m.Transform(math.inf, "odom", "base_link", np.zeros(3), UNIT_Q))
    tf.add(m.Transform(0.0, "base_link", "laser", np.zeros(3), np.array([np.inf, 0, 0, 1.0])), static=True)
    assert tf.rejected == 4
    assert tf.rejection == "TF odom -> base_link ignored: translation [nan, 0.0, 0.0]: expected finite x, y, z in m"
    # the lookup interpolates between the two good samples only: x at 1.5 s is halfway from 1 m to 3 m
    translation, _ = tf.lookup("odom", "base_link", 1.5)
    np.testing.assert_allclose(translation, [2.0, 0.0, 0.0])
    assert "laser" not in tf.frames


# --- property: arbitrary floats in every numeric field ----------------------------------------------------

FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, -0.0, 0.0, 1e-320, 1.0, 0.05]),
)


def numeric_paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths (attribute names and list indices) of every number in a message object, arrays element by element."""
    paths = []
    items = vars(obj).items() if isinstance(obj, SimpleNamespace) else enumerate(obj)
    for key, value in items:
        path = (*prefix, key)
        if isinstance(value, SimpleNamespace | list):
            paths += numeric_paths(value, path)
        elif isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.size <= 36:
            paths += [(*path, i) for i in range(value.size)]
        elif isinstance(value, float | int) and not isinstance(value, bool):
            paths.append(path)
    return paths


def set_path(obj: Any, path: tuple, value: float) -> None:
    *head, last = path
    for key in head:
        obj = obj[key] if isinstance(key, int) else getattr(obj, key)
    if isinstance(obj, np.ndarray):
        if obj.dtype == np.float32:
            with np.errstate(over="ignore"):
                obj[last] = np.float32(value)
        else:
            obj[last] = value
    elif isinstance(last, int):
        obj[last] = value
    else:
        setattr(obj, last, value)


def used_fields_are_finite(msg: Any) -> bool:
    """The fields the estimators read are finite numbers (what REP-117 / REP-145 / NavSatFix leave open excepted)."""
    if isinstance(msg, m.TFMessage):
        return all(used_fields_are_finite(t) for t in msg.transforms)
    names = {
        m.LaserScan: (
            "stamp",
            "angle_min",
            "angle_max",
            "angle_increment",
            "time_increment",
            "scan_time",
            "range_min",
            "range_max",
        ),
        m.Odometry: ("stamp", "position", "orientation", "pose_covariance", "linear_velocity", "angular_velocity"),
        m.Transform: ("stamp", "translation", "rotation"),
        m.PoseStamped: ("stamp", "position", "orientation"),
        m.PoseWithCovarianceStamped: ("stamp", "position", "orientation", "covariance"),
        m.OccupancyGridMsg: ("stamp", "resolution", "origin_position", "origin_orientation"),
        m.Twist: ("stamp", "linear", "angular"),
        m.Imu: ("stamp",),
        m.NavSatFix: ("stamp",),
    }[type(msg)]
    values = [np.asarray(getattr(msg, name), dtype=float) for name in names]
    if isinstance(msg, m.Imu) and msg.orientation_covariance[0, 0] != -1.0:
        values.append(msg.orientation)
    if isinstance(msg, m.NavSatFix) and msg.status >= 0:
        values += [np.asarray(msg.latitude), np.asarray(msg.longitude)]
    quaternions = [getattr(msg, q) for q in ("orientation", "rotation", "origin_orientation") if hasattr(msg, q)]
    unit = all(
        abs(np.linalg.norm(q) - 1.0) < 1e-9
        for q in quaternions
        if not isinstance(msg, m.Imu) or msg.orientation_covariance[0, 0] != -1.0
    )
    return unit and all(np.all(np.isfinite(v)) for v in values)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), topic=st.sampled_from(sorted(samples())))
def test_from_ros_returns_finite_fields_or_raises_bad_message(data: st.DataObject, topic: str):
    ros_type, obj = ros(topic)
    obj = copy.deepcopy(obj)
    paths = numeric_paths(obj)
    chosen = data.draw(st.lists(st.sampled_from(paths), min_size=1, max_size=4, unique=True), label="fields")
    for path in chosen:
        set_path(obj, path, data.draw(FLOATS, label=".".join(map(str, path))))
    try:
        msg = from_ros(ros_type, obj, topic=topic, log_time=STAMP)
    except BadMessage as error:
        text = str(error)
        assert text.startswith(topic) and "expected" in text and "\n" not in text
        assert re.match(rf"^{re.escape(topic)}( at \d+\.\d{{3}} s)?: ", text)
        return
    assert used_fields_are_finite(msg), (chosen, msg)


def test_covariance_bound_holds_entry_by_entry_whatever_their_sum():
    # Checker.covariance sums the |c| first and checks entry by entry only when the sum exceeds the bound: 36
    # entries each at the bound (sum 36x over it) pass unchanged; one entry just over it, or inf, is refused by index.
    from prism_loc.io.message_checks import COVARIANCE_BOUND, Checker

    check = Checker("/odom", 1.0)
    full = np.full(36, -COVARIANCE_BOUND)
    assert check.covariance("pose.covariance", full, 6).tolist() == full.reshape(6, 6).tolist()
    for bad in (np.nextafter(COVARIANCE_BOUND, math.inf), math.inf):
        over = full.copy()
        over[20] = bad
        with pytest.raises(UserError, match=r"pose.covariance\[20\] is"):
            check.covariance("pose.covariance", over, 6)


def test_imu_covariances_checked_together_name_the_first_bad_one():
    # Checker.covariances sums the 27 |c| of the three IMU covariances at once when they are float64 arrays (as
    # cdr_decode gives them); beyond the bound it falls back to one by one, so the first bad field is named,
    # whether the arrays are numpy or lists, and an in-bound trio comes out as the single checks give it.
    from prism_loc.io.message_checks import COVARIANCE_BOUND, Checker

    names = ("a", "b", "c")
    check = Checker("/imu", 2.0)
    good = [np.full(9, -COVARIANCE_BOUND / 27), np.arange(9.0), np.zeros(9)]
    for values in (good, [v.tolist() for v in good]):
        got = check.covariances(names, tuple(values), 3)
        assert [g.tolist() for g in got] == [
            check.covariance(n, v, 3).tolist() for n, v in zip(names, values, strict=True)
        ]
        assert all(g.shape == (3, 3) and g.flags.writeable for g in got)
    for field, index, value in (
        ("b", 4, math.nan),
        ("c", 8, np.nextafter(COVARIANCE_BOUND, math.inf)),
        ("a", 0, -math.inf),
    ):
        values = [v.copy() for v in good]
        values[names.index(field)][index] = value
        values[2][0] = COVARIANCE_BOUND  # in bound alone, but the sum of all 27 is beyond it
        with pytest.raises(UserError, match=rf"^/imu at 2.000 s: {field}\[{index}\] is"):
            check.covariances(names, tuple(values), 3)
    with pytest.raises(UserError, match=r"^/imu at 2.000 s: b is 8 numbers; expected 9"):
        check.covariances(names, (good[0], good[1][:8], good[2]), 3)
