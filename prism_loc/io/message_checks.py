"""What makes a decoded ROS message usable: the checks `ros_convert.from_ros` runs on every number an estimator reads.

A failed check raises `BadMessage` (a UserError) with one line naming the topic, the stamp, the field, the value and
what was expected, e.g. "/scan at 12.300 s: angle_increment is 0; expected a non-zero beam spacing"; the log reader
skips and counts that message (`LogReader.skipped`), so one bad message does not end a replay.

Bounds, each far beyond any real robot and far below where float arithmetic in the filters breaks down:
- stamps: finite, in [0, 2^32] s (ROS 1 time is uint32 seconds, ROS 2 int32: both fit), and at most
  STAMP_LEAD_MAX ahead of the message's log time (`check_stamp_lead`);
- positions and translations: |x| <= 1e7 m (UTM northings reach 1e7 m);
- quaternions: finite and |q|^2 within 0.01 of 1, then normalised: tf2's QUATERNION_NORMALIZATION_TOLERANCE
  (tf2/src/buffer_core.cpp, setTransform rejects a transform outside it as TF_DENORMALIZED_QUATERNION);
- velocities: |v| <= 1e3 m/s and rad/s; accelerations |a| <= 1e4 m/s^2 (1000 g);
- ranges: 0 <= range_min < range_max <= 1e5 m; angles: |angle| <= 4 pi rad (a sweep of at most a turn or two);
- covariances: finite, |c| <= 1e14 (a 1e7 m standard deviation squared).
"""

from __future__ import annotations

import math
from typing import Any, NoReturn

import numpy as np

from prism_loc import messages as m
from prism_loc.errors import BadMessage

STAMP_MAX = 2.0**32  # s
# s a header stamp may lead the time the recorder logged its message. A message cannot be received before it was
# stamped, so a lead is only a clock offset between the robot and the recorder: the real logs in
# /work/shared/data lead by at most 1 ms. A minute covers an unsynchronised clock; far beyond it the stamp is
# corrupt (one flipped bit in a stamp's seconds puts it 1e4..1e9 s ahead), and a replay in stamp order would wait
# for it until the end and then treat the whole gap as passed log time. Stamps that lag (sensor clocks such as the
# Ouster's, about 991 s against Unix log times) are left alone: a replay releases them at once.
STAMP_LEAD_MAX = 60.0
POSITION_BOUND = 1e7  # m
VELOCITY_BOUND = 1e3  # m/s and rad/s
ACCELERATION_BOUND = 1e4  # m/s^2
RANGE_BOUND = 1e5  # m
ANGLE_BOUND = 4.0 * math.pi  # rad
COVARIANCE_BOUND = 1e14  # m^2 (and rad^2, m/s^2, ...)
QUATERNION_TOLERANCE = 0.01  # on |q|^2 - 1, tf2's QUATERNION_NORMALIZATION_TOLERANCE
UNIT_EPSILON = 1e-12  # on |q|^2 - 1: a quaternion this close to unit is not renormalised
# A beam count may differ from (angle_max - angle_min) / angle_increment + 1 by this many beams plus 1 % of the count:
# drivers disagree on whether angle_max is the last beam or one step past it, and float32 angles round.
BEAM_COUNT_SLACK = 1.0
BEAM_COUNT_FRACTION = 0.01


def show(value: Any) -> str:
    """A number or vector as the error line shows it: 0, nan, 1e+200, [0, 0, 0, 0]."""
    if isinstance(value, np.ndarray | list | tuple):
        return "[" + ", ".join(show(v) for v in np.asarray(value, dtype=float).reshape(-1)) + "]"
    return f"{float(value):g}"


def as_float(value: Any) -> float:
    """float(value), NaN for what cannot be read as one (a string, None): the checks then reject it."""
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def floats_of(value: Any, axes: str) -> list[float]:
    """[as_float(value.<axis>) ...], NaN for a missing axis; plain float() first (issue 22: 200 Hz IMU)."""
    try:
        if axes == "xyz":
            return [float(value.x), float(value.y), float(value.z)]
        if axes == "xyzw":
            return [float(value.x), float(value.y), float(value.z), float(value.w)]
    except (AttributeError, TypeError, ValueError, OverflowError):
        pass
    return [as_float(getattr(value, axis, math.nan)) for axis in axes]


def as_floats(values: Any, count: int | None = None) -> np.ndarray:
    """float64 array of `values`; NaN-filled when they cannot be read, so the checks reject them."""
    try:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        array = np.full(count or 1, np.nan)
    return array


class Checker:
    """The checks of one message: `where` is "topic at stamp s", the prefix of every error."""

    def __init__(self, topic: str, stamp: float | None = None) -> None:
        self.topic = topic
        self.stamp_value = stamp  # `where` is formatted only when a check fails (most messages pass, issue 22)

    @property
    def where(self) -> str:
        stamp = self.stamp_value
        return self.topic if stamp is None else f"{self.topic} at {stamp + 0.0:.3f} s"  # + 0.0: -0.0 shows as 0.000

    def fail(self, field: str, value: Any, expected: str) -> NoReturn:
        shown = value if isinstance(value, str) else show(value)
        raise BadMessage(f"{self.where}: {field} is {shown}; expected {expected}")

    def stamp(self, field: str, value: float) -> float:
        if not (math.isfinite(value) and 0.0 <= value <= STAMP_MAX):
            self.fail(field, value, f"a finite time in [0, {STAMP_MAX:.0f}] s")
        return value + 0.0  # -0.0 -> 0.0

    def number(self, field: str, value: Any, bound: float, unit: str) -> float:
        x = as_float(value)
        if not (math.isfinite(x) and abs(x) <= bound):
            self.fail(field, x, f"a finite value with |{field.rsplit('.', 1)[-1]}| <= {bound:g} {unit}".rstrip())
        return x

    def integer(self, field: str, value: Any, low: int, high: int) -> int:
        x = as_float(value)
        if not (math.isfinite(x) and x == int(x) and low <= x <= high):
            self.fail(field, x, f"an integer in [{low}, {high}]")
        return int(x)

    def vector(self, field: str, value: Any, bound: float, unit: str) -> np.ndarray:
        # Checked on the Python floats: numpy's reductions over 3 numbers cost more than the numbers (issue 22).
        xyz = floats_of(value, "xyz")
        x, y, z = xyz
        if not (abs(x) <= bound and abs(y) <= bound and abs(z) <= bound):  # NaN compares False: refused; inf > bound
            self.fail(field, xyz, f"finite x, y, z with |each| <= {bound:g} {unit}")
        return np.array(xyz)

    def quaternion(self, field: str, value: Any) -> np.ndarray:
        """(4,) x y z w normalised; BadMessage when non-finite, zero or further from unit than tf2 accepts."""
        xyzw = floats_of(value, "xyzw")
        q = np.array(xyzw)
        x, y, z, w = xyzw
        # Most logs' quaternions are unit to float rounding: |q|^2 summed here differs from np.dot's by a few ulp
        # (~1e-16), so within UNIT_EPSILON / 10 of 1 both are within UNIT_EPSILON: kept as they are, without
        # np.dot's call (4 us at every odometry, TF and pose message, issue 22). NaN and inf fail the test.
        if abs(x * x + y * y + z * z + w * w - 1.0) <= 0.1 * UNIT_EPSILON:
            return q
        with np.errstate(over="ignore"):  # 1e200 squared: inf, refused below
            norm2 = float(np.dot(q, q)) if all(map(math.isfinite, xyzw)) else math.nan
        if not abs(norm2 - 1.0) < QUATERNION_TOLERANCE:  # NaN compares False: rejected too
            self.fail(
                field, q, f"a unit quaternion x, y, z, w (|q|^2 within {QUATERNION_TOLERANCE} of 1, as tf2 accepts)"
            )
        # Unit to within float rounding: kept bit for bit, so a write / read round trip is exact.
        return q if abs(norm2 - 1.0) <= UNIT_EPSILON else q / math.sqrt(norm2)

    def covariances(self, fields: tuple[str, ...], values: tuple[Any, ...], n: int) -> list[np.ndarray]:
        """`covariance` of each of `fields`: one check of the sum of all the |c| when every one is a float64 array of
        n * n numbers (what cdr_decode gives: the 3 covariances of a 200 Hz IMU, issue 22), else (or when that sum
        is beyond the bound) one by one, in order, so the first bad field is the one named."""
        shape = (n * n,)
        for v in values:
            if type(v) is not np.ndarray or v.dtype != np.float64 or v.shape != shape:
                break
        else:
            joined = np.concatenate(values)  # a fresh copy: each covariance is a (n, n) view of it
            if sum(map(abs, joined.tolist())) <= COVARIANCE_BOUND:
                return list(joined.reshape(len(values), n, n))
        return [self.covariance(f, v, n) for f, v in zip(fields, values, strict=True)]

    def covariance(self, field: str, values: Any, n: int) -> np.ndarray:
        c = as_floats(values, n * n)
        if c.size != n * n:
            self.fail(field, f"{c.size} numbers", f"{n * n} ({n} x {n}, row-major)")
        # On the Python floats (as `vector`): 4x cheaper than numpy's abs, compare and all over 9 or 36 numbers,
        # three times per 200 Hz IMU message (issue 22). NaN and inf compare False: refused. The sum of the |c|
        # first, in C: every rounded partial sum of non-negative numbers is at least each number added so far, so
        # a sum within the bound puts each within it; only a sum beyond it (or NaN, inf) needs the entries one by one.
        values = c.tolist()
        if not sum(map(abs, values)) <= COVARIANCE_BOUND and not all(abs(x) <= COVARIANCE_BOUND for x in values):
            bad = int(np.flatnonzero(~(np.abs(c) <= COVARIANCE_BOUND))[0])
            self.fail(f"{field}[{bad}]", c[bad], f"finite covariance entries with |c| <= {COVARIANCE_BOUND:g}")
        return c.reshape(n, n).copy()


def check_stamp_lead(msg: Any, topic: str | None, log_time: float) -> None:
    """BadMessage when a stamp of `msg` (a `prism_loc.messages` dataclass logged at `log_time` s) leads that log time
    by more than STAMP_LEAD_MAX. /tf_static is timeless (tf2 applies it at every time): not checked."""
    if isinstance(msg, m.TFMessage):
        if msg.static:
            return
        stamps = [t.stamp for t in msg.transforms]
    else:
        stamps = [msg.stamp]
    for i, stamp in enumerate(stamps):
        if stamp - log_time > STAMP_LEAD_MAX:
            field = f"transforms[{i}].header.stamp" if isinstance(msg, m.TFMessage) else "header.stamp"
            Checker(topic or "?", stamp).fail(
                field,
                f"{stamp - log_time:.6g} s ahead of its log time {log_time:.3f} s",
                f"at most {STAMP_LEAD_MAX:g} s ahead (a message is logged after it is stamped)",
            )


def check_scan_geometry(check: Checker, obj: Any, beams: int) -> dict[str, float]:
    """The numbers of a sensor_msgs/LaserScan an estimator uses, checked; beam i is at angle_min + i * increment."""
    angle_min = check.number("angle_min", obj.angle_min, ANGLE_BOUND, "rad")
    angle_max = check.number("angle_max", obj.angle_max, ANGLE_BOUND, "rad")
    increment = as_float(obj.angle_increment)
    if increment == 0.0:
        check.fail("angle_increment", increment, "a non-zero beam spacing")
    increment = check.number("angle_increment", increment, 2.0 * math.pi, "rad")
    span = angle_max - angle_min
    if span != 0.0 and (span > 0.0) != (increment > 0.0):
        check.fail(
            "angle_increment",
            increment,
            f"the sign of angle_max - angle_min = {span:g} rad (angle_min {angle_min:g}, angle_max {angle_max:g})",
        )
    expected = span / increment + 1.0
    if beams > 0 and abs(beams - expected) > BEAM_COUNT_SLACK + BEAM_COUNT_FRACTION * beams:
        check.fail(
            "len(ranges)",
            beams,
            f"(angle_max - angle_min) / angle_increment + 1 = {expected:.1f} beams "
            f"(angle_min {angle_min:g}, angle_max {angle_max:g}, angle_increment {increment:g} rad)",
        )
    # time_increment may be negative (a reversed sweep); a finite but absurd one is the estimator's to warn about
    # (laser2d: not deskewed), since the ranges are still good.
    time_increment = as_float(obj.time_increment)
    if not math.isfinite(time_increment):
        check.fail("time_increment", time_increment, "a finite time between beams in s (0: not given)")
    scan_time = as_float(obj.scan_time)
    if not (math.isfinite(scan_time) and scan_time >= 0.0):
        check.fail("scan_time", scan_time, "a finite time >= 0 s (0: not given)")
    range_min = as_float(obj.range_min)
    if not (math.isfinite(range_min) and 0.0 <= range_min < RANGE_BOUND):
        check.fail("range_min", range_min, f"a finite range in [0, {RANGE_BOUND:g}) m")
    range_max = as_float(obj.range_max)
    if not (math.isfinite(range_max) and range_min < range_max <= RANGE_BOUND):
        check.fail("range_max", range_max, f"a finite range in (range_min {range_min:g}, {RANGE_BOUND:g}] m")
    return dict(
        angle_min=angle_min,
        angle_max=angle_max,
        angle_increment=increment,
        time_increment=time_increment,
        scan_time=scan_time,
        range_min=range_min,
        range_max=range_max,
    )
