"""compose3d and inverse3d on one pose (Python floats, issue 22) against their numpy expressions on a batch of one,
to the bit: random poses, yaw-only ones (signed zeros), quaternions of any norm and sign, w = 0 and a zero one."""

from __future__ import annotations

import numpy as np

from prism_loc.evaluation.pose3d import canonical, compose3d, inverse3d, lift_planar
from prism_loc.geometry import quaternion_conjugate, quaternion_multiply, quaternion_rotate


def _numpy_compose(ap, aq, bp, bq):
    return ap + quaternion_rotate(aq, bp), canonical(quaternion_multiply(aq, bq))


def _numpy_inverse(p, q):
    conjugate = quaternion_conjugate(q)
    return -quaternion_rotate(conjugate, p), canonical(conjugate)


def _same(got, expected):
    return all(g.shape == e.shape and g.tobytes() == e.tobytes() for g, e in zip(got, expected, strict=True))


def test_one_pose_compose3d_and_inverse3d_give_the_numpy_bits():
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(3000):
        scale = rng.choice([1.0, 1e-3, 7.0])
        poses.append((rng.normal(size=3) * 50.0, rng.normal(size=4) * scale))  # any norm, any sign of w
    poses += [lift_planar(np.r_[rng.normal(size=2), yaw]) for yaw in rng.uniform(-np.pi, np.pi, 500)]
    poses += [(np.zeros(3), np.array([0.0, 0.0, 1.0, 0.0])), (np.ones(3), np.array([0.0, -0.0, 0.0, -1.0]))]
    checked = 0
    for k in range(len(poses)):
        (ap, aq), (bp, bq) = poses[k], poses[(k * 7 + 1) % len(poses)]
        expected = _numpy_compose(ap[None], aq[None], bp[None], bq[None])
        assert _same([x[None] for x in compose3d(ap, aq, bp, bq)], expected), k
        assert _same([x[None] for x in inverse3d(ap, aq)], _numpy_inverse(ap[None], aq[None])), k
        checked += 1
    assert checked == 3502
    with np.errstate(invalid="ignore"):  # a zero quaternion: NaN as numpy gives it, no exception
        assert np.isnan(inverse3d(np.zeros(3), np.zeros(4))[1]).all()
