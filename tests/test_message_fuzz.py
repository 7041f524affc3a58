"""Property: whatever numbers an IMU or NavSatFix carries (covariances of any size and value, REP-145's -1
"not given", statuses and covariance types in and out of range), `from_ros` returns a message whose every
number an estimator reads is finite and bounded, or raises BadMessage (one line naming the topic). Likewise a
PointCloud2 whose layout lies (point_step, width x height, a field twice) decodes within its bytes or is refused."""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from prism_loc import messages as m
from prism_loc.errors import BadMessage
from prism_loc.io.message_checks import COVARIANCE_BOUND
from prism_loc.io.ros_convert import from_ros

# Per test. Drawing an example's dozens of numbers is what costs: 400 took 60 s (IMU) and 18 s (NavSatFix) at load
# average 20; 100 keep the file near 20 s there. PRISM_FUZZ_EXAMPLES=20000 digs deeper by hand.
EXAMPLES = max(1, int(os.environ.get("PRISM_FUZZ_EXAMPLES", "800")) // 8)
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([-1.0, 0.0, 1e14, 1.0000001e14, 90.0, -90.0, 180.0, 1e300]),
    st.integers(-(2**70), 2**70),
    st.text(max_size=3),
    st.none(),
)
COVARIANCE = st.one_of(
    st.lists(NUMBER, min_size=0, max_size=12),
    st.builds(lambda head, rest: [head, *rest], st.just(-1.0), st.lists(NUMBER, min_size=8, max_size=8)),
)
STAMP = SimpleNamespace(sec=1_700_000_000, nanosec=5)


def _header():
    return SimpleNamespace(stamp=STAMP, frame_id="sensor")


def _xyz(draw, names: str):
    return SimpleNamespace(**{axis: draw(NUMBER) for axis in names})


@st.composite
def imus(draw):
    return SimpleNamespace(
        header=_header(),
        orientation=_xyz(draw, "xyzw") if draw(st.booleans()) else SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=draw(COVARIANCE),
        angular_velocity=_xyz(draw, "xyz"),
        angular_velocity_covariance=draw(COVARIANCE),
        linear_acceleration=_xyz(draw, "xyz"),
        linear_acceleration_covariance=draw(COVARIANCE),
    )


@st.composite
def fixes(draw):
    status = draw(st.one_of(st.sampled_from([-1, 0, 1, 2]), st.integers(-300, 300), NUMBER))
    return SimpleNamespace(
        header=_header(),
        status=SimpleNamespace(status=status, service=draw(st.one_of(st.integers(-5, 70000), NUMBER))),
        latitude=draw(NUMBER),
        longitude=draw(NUMBER),
        altitude=draw(NUMBER),
        position_covariance=draw(COVARIANCE),
        position_covariance_type=draw(st.one_of(st.sampled_from([0, 1, 2, 3]), st.integers(-5, 300), NUMBER)),
    )


def _refused_in_one_line(exc: BadMessage, topic: str) -> None:
    assert str(exc).startswith(f"{topic} at ") and "\n" not in str(exc)


@FUZZ
@given(msg=imus())
def test_any_imu_is_usable_or_one_bad_message_line(msg) -> None:
    try:
        imu = from_ros("sensor_msgs/msg/Imu", msg, topic="/imu", log_time=1_700_000_000.0)
    except BadMessage as exc:
        _refused_in_one_line(exc, "/imu")
        return
    assert isinstance(imu, m.Imu)
    for name in ("orientation", "angular_velocity", "linear_acceleration"):
        covariance = getattr(imu, f"{name}_covariance")
        assert covariance.shape == (3, 3) and np.all(np.isfinite(covariance))
        assert np.all(np.abs(covariance) <= COVARIANCE_BOUND)
        if covariance[0, 0] != -1.0:  # given: what the estimator reads is finite
            assert np.all(np.isfinite(getattr(imu, name)))
    if imu.orientation_covariance[0, 0] != -1.0:
        assert abs(float(np.dot(imu.orientation, imu.orientation)) - 1.0) < 1e-9


@FUZZ
@given(msg=fixes())
def test_any_navsatfix_is_usable_or_one_bad_message_line(msg) -> None:
    try:
        fix = from_ros("sensor_msgs/msg/NavSatFix", msg, topic="/gnss", log_time=1_700_000_000.0)
    except BadMessage as exc:
        _refused_in_one_line(exc, "/gnss")
        return
    assert isinstance(fix, m.NavSatFix)
    assert -128 <= fix.status <= 127 and 0 <= fix.position_covariance_type <= 255 and 0 <= fix.service <= 65535
    assert fix.position_covariance.shape == (3, 3)
    if fix.status >= 0:  # a fix: its position is read
        assert abs(fix.latitude) <= 90.0 and abs(fix.longitude) <= 180.0
        assert math.isnan(fix.altitude) or abs(fix.altitude) <= 1e7
        if fix.position_covariance_type != 0:
            assert np.all(np.isfinite(fix.position_covariance))
            assert np.all(np.abs(fix.position_covariance) <= COVARIANCE_BOUND)


@st.composite
def cloud_layouts(draw):
    """PointCloud2 layouts, one in four honest and the rest lying in one way: point_step smaller than its fields,
    width x height beyond the data (up to 2^62 points), or the same field twice (at another offset or type)."""
    lie = draw(st.sampled_from(["none", "point_step", "count", "duplicate"]))
    datatype = draw(st.sampled_from([7, 8]))  # float32, float64
    size = 4 if datatype == 7 else 8
    fields = [SimpleNamespace(name=n, offset=i * size, datatype=datatype, count=1) for i, n in enumerate("xyz")]
    if lie == "duplicate":
        name = draw(st.sampled_from(["x", "y", "z"]))
        fields.append(
            SimpleNamespace(
                name=name, offset=draw(st.integers(0, 3 * size)), datatype=draw(st.sampled_from([2, 6, 7, 8])), count=1
            )
        )
    end = max(f.offset + {2: 1, 6: 4, 7: 4, 8: 8}[f.datatype] for f in fields)
    point_step = end + draw(st.sampled_from([0, 4])) if lie != "point_step" else draw(st.integers(0, end - 1))
    height, width = draw(st.integers(1, 3)), draw(st.integers(1, 5))
    data_points = height * width
    if lie == "count":
        height, width = draw(st.sampled_from([(height + 1, width), (2**31, 2**31), (1, 2**40)]))
    values = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).uniform(-50, 50, data_points * point_step)
    data = values.astype(np.float32 if size == 4 else np.float64).tobytes()[: data_points * point_step]
    return SimpleNamespace(
        header=_header(),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=width * point_step,
        data=data,
        is_dense=False,
    )


@FUZZ
@given(msg=cloud_layouts())
def test_any_lying_cloud_layout_decodes_within_its_data_or_is_one_bad_message_line(msg) -> None:
    try:
        cloud = from_ros("sensor_msgs/msg/PointCloud2", msg, topic="/points", log_time=1_700_000_000.0)
    except BadMessage as exc:
        assert str(exc).startswith("PointCloud2 on /points: ") and "\n" not in str(exc)
        return
    # what decoded lies within the bytes given, and is finite
    assert msg.height * msg.width * msg.point_step <= len(msg.data)
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape[1] == 3 and np.all(np.isfinite(cloud.xyz))
    assert len(cloud.xyz) <= msg.height * msg.width
