"""The NDT score (Magnusson 2009 eqs. 6.8-6.13): constants, Euler derivatives, gradient and Hessian against
finite differences, the batched score against the single-pose one, the peak at the true pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_loc.maps.pcd import read_pcd
from prism_loc.ndt.batch_score import planar_poses, score_planar, score_poses
from prism_loc.ndt.euler import pose_matrix, pose_vector, rotation_derivatives, rotation_matrices
from prism_loc.ndt.score import gauss_constants, match_pairs, score, score_derivatives
from prism_loc.ndt.voxel_map import NdtVoxelMap


def room(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points on a 10 m x 8 m x 3 m room: floor, four walls, a 1 m box (so every axis is constrained)."""
    k = n // 6
    u = rng.uniform(size=(6, k, 2))
    faces = [
        np.c_[10 * u[0, :, 0], 8 * u[0, :, 1], np.zeros(k)],
        np.c_[np.zeros(k), 8 * u[1, :, 0], 3 * u[1, :, 1]],
        np.c_[np.full(k, 10.0), 8 * u[2, :, 0], 3 * u[2, :, 1]],
        np.c_[10 * u[3, :, 0], np.zeros(k), 3 * u[3, :, 1]],
        np.c_[10 * u[4, :, 0], np.full(k, 8.0), 3 * u[4, :, 1]],
        np.c_[4 + u[5, :, 0], 3 + u[5, :, 1], np.full(k, 1.0)],
    ]
    return np.concatenate(faces) + rng.normal(0, 0.01, (6 * k, 3))


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(11)
    ndt_map = NdtVoxelMap.build(room(rng, 60000), 1.0)
    scan = room(rng, 1200)  # other samples of the same surfaces
    return ndt_map, scan


def test_gauss_constants_golden_and_fit_the_mixture():
    # resolution 1 m, outlier ratio 0.55: c1 = 4.5, c2 = 0.55, d3 = -ln 0.55 = 0.597837;
    # d1 = -ln 5.05 - d3 = -1.619388 - 0.597837 = -2.217225;
    # d2 = -2 ln((-ln(4.5 e^-0.5 + 0.55) - d3) / d1) = -2 ln((-1.187656 - 0.597837) / -2.217225) = 0.433123
    d1, d2 = gauss_constants(1.0, 0.55)
    assert d1 == pytest.approx(-2.217225, abs=1e-6) and d2 == pytest.approx(0.433123, abs=1e-6)
    # eq. 6.8's purpose: d1 exp(-d2 q / 2) + d3 equals -log(c1 exp(-q / 2) + c2) at q = 0 and q = 1
    for res, ratio in ((0.5, 0.1), (2.0, 0.3), (1.0, 0.55)):
        d1, d2 = gauss_constants(res, ratio)
        c1, c2 = 10 * (1 - ratio), ratio / res**3
        for q in (0.0, 1.0):
            assert d1 * np.exp(-d2 * q / 2) - np.log(c2) == pytest.approx(-np.log(c1 * np.exp(-q / 2) + c2))
    with pytest.raises(ValueError, match="outlier_ratio"):
        gauss_constants(1.0, 1.0)


def test_euler_conventions_and_their_derivatives():
    rng = np.random.default_rng(12)
    r, p, y = rng.uniform(-1, 1, 3)
    rx, ry, rz = (rotation_matrices(np.array(a), "xyz") for a in ([r, 0, 0], [0, p, 0], [0, 0, y]))
    np.testing.assert_allclose(rotation_matrices(np.array([r, p, y]), "xyz"), rx @ ry @ rz, atol=1e-15)
    np.testing.assert_allclose(rotation_matrices(np.array([r, p, y]), "rpy"), rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(rx, [[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    # PCL computeAngleDerivatives, j_ang_a: row y of dR/droll for R = Rx Ry Rz (Magnusson eq. 6.19's "a" entries)
    sx, cx, sy, cy, sz, cz = np.sin(r), np.cos(r), np.sin(p), np.cos(p), np.sin(y), np.cos(y)
    _, d_r, d2_r = rotation_derivatives(np.array([r, p, y]), "xyz")
    np.testing.assert_allclose(d_r[0][1], [-sx * sz + cx * sy * cz, -sx * cz - cx * sy * sz, -cx * cy], atol=1e-15)
    h = 1e-6
    for convention in ("rpy", "xyz"):
        _, d_r, d2_r = rotation_derivatives(np.array([r, p, y]), convention)
        for i in range(3):
            e = np.eye(3)[i] * h
            fd = [rotation_derivatives(np.array([r, p, y]) + s * e, convention) for s in (1, -1)]
            np.testing.assert_allclose((fd[0][0] - fd[1][0]) / (2 * h), d_r[i], atol=1e-9)
            np.testing.assert_allclose((fd[0][1] - fd[1][1]) / (2 * h), d2_r[:, i], atol=1e-9)
        pose = np.r_[rng.normal(size=3), r, p, y]
        np.testing.assert_allclose(pose_vector(pose_matrix(pose, convention), convention), pose, atol=1e-12)


@pytest.mark.parametrize(("neighbours", "convention"), [(1, "rpy"), (7, "rpy"), (7, "xyz")])
def test_gradient_and_hessian_match_central_differences(world, neighbours, convention):
    ndt_map, scan = world
    rng = np.random.default_rng(13)
    pts = scan[::3]
    h = 1e-6  # m, rad; h^2 truncation and 1e-16 / h round-off both far below the 1e-4 bound
    for _ in range(3):
        pose = np.r_[rng.normal(0, 0.2, 3), rng.normal(0, 0.05, 3)]
        at = score_derivatives(ndt_map, pts, pose, neighbours=neighbours, convention=convention)
        assert at.pairs > 0.5 * len(pts)
        fd_grad, fd_hess = np.zeros(6), np.zeros((6, 6))
        for i in range(6):
            step = np.eye(6)[i] * h
            plus = score_derivatives(ndt_map, pts, pose + step, neighbours=neighbours, convention=convention)
            minus = score_derivatives(ndt_map, pts, pose - step, neighbours=neighbours, convention=convention)
            # the score is smooth only while no point changes voxel: check that none did
            for s in (plus, minus):
                assert s.pairs == at.pairs
            fd_grad[i] = (plus.value - minus.value) / (2 * h)
            fd_hess[:, i] = (plus.gradient - minus.gradient) / (2 * h)
        assert np.abs(at.gradient - fd_grad).max() < 1e-4 * np.abs(fd_grad).max()
        assert np.abs(at.hessian - fd_hess).max() < 1e-4 * np.abs(fd_hess).max()
        np.testing.assert_allclose(at.hessian, at.hessian.T, atol=1e-9 * np.abs(at.hessian).max())
        assert at.value == score(ndt_map, pts, pose, neighbours=neighbours, convention=convention)


def test_matrix_pose_equals_vector_pose(world):
    ndt_map, scan = world
    pose = np.array([0.1, -0.2, 0.05, 0.02, -0.03, 0.4])
    a = score_derivatives(ndt_map, scan, pose)
    b = score_derivatives(ndt_map, scan, pose_matrix(pose))
    assert b.value == pytest.approx(a.value, rel=1e-12)
    np.testing.assert_allclose(b.gradient, a.gradient, rtol=1e-9, atol=1e-9)
    pi, vi = match_pairs(ndt_map, scan, 7)
    assert len(pi) == len(vi) and (ndt_map.lookup(scan[pi], 7) == vi[:, None]).any(axis=1).all()


@pytest.mark.parametrize("neighbours", [1, 7])
def test_batched_score_equals_single_pose_score(world, neighbours):
    ndt_map, scan = world
    rng = np.random.default_rng(14)
    poses = np.c_[rng.normal(0, 0.3, (40, 3)), rng.normal(0, 0.05, (40, 2)), rng.normal(0, 0.3, 40)]
    single = np.array([score(ndt_map, scan, p, neighbours=neighbours) for p in poses])
    batched = score_poses(ndt_map, scan, poses, neighbours=neighbours, backend="numpy")
    # the batch works in offset voxel units (~2^20): round-off ~1e-10 voxel, so 1e-9 relative, not bit equality
    np.testing.assert_allclose(batched, single, rtol=1e-9)
    matrices = pose_matrix(poses)
    np.testing.assert_allclose(score_poses(ndt_map, scan, matrices, neighbours=neighbours), single, rtol=1e-9)
    # another block size regroups the sums (last-bit differences); the same block size repeats bit for bit
    one_by_one = score_poses(ndt_map, scan, poses, neighbours=neighbours, chunk_pairs=1, backend="numpy")
    np.testing.assert_allclose(one_by_one, batched, rtol=1e-13)
    assert np.ptp(single) > 0.2 * single.max()  # the poses differ enough for a mix-up to show


@pytest.mark.parametrize("lookup", ["dense", "hash"])
@pytest.mark.parametrize("neighbours", [1, 7])
def test_numba_kernel_agrees_with_the_numpy_reference(world, neighbours, lookup, monkeypatch):
    pytest.importorskip("numba", reason="numba is optional; without it score_poses runs numpy only")
    ndt_map, scan = world
    rng = np.random.default_rng(17)
    poses = np.c_[rng.normal(0, 0.5, (64, 3)), rng.normal(0, 0.05, (64, 2)), rng.normal(0, 0.5, 64)]
    poses[-1, :2] = 40.0  # outside the map's box and its dense index: scored 0
    reference = score_poses(ndt_map, scan, poses, neighbours=neighbours, backend="numpy")
    dense = score_poses(ndt_map, scan, poses, neighbours=neighbours, backend="numba")
    if lookup == "hash":  # a map too large for the dense index: the kernel hashes, to the same bits
        monkeypatch.setitem(ndt_map.__dict__, "dense_index", None)
    fused = score_poses(ndt_map, scan, poses, neighbours=neighbours, backend="numba")
    np.testing.assert_array_equal(fused, dense)
    assert fused[-1] == 0.0 and reference[-1] == 0.0
    # same arithmetic, other summation order (GEMM vs per point, pairwise vs serial sums): round-off only
    np.testing.assert_allclose(fused, reference, rtol=1e-11)
    np.testing.assert_array_equal(score_poses(ndt_map, scan, poses, neighbours=neighbours, backend="auto"), fused)


def test_numba_kernel_scores_each_pose_alone_to_the_bit(world):
    """The kernel scores LANES poses side by side: a pose's score is the same double in any batch, at any
    position (a full block, the last block's partial one, alone), as ndt3d's byte-identical replays need."""
    pytest.importorskip("numba", reason="numba is optional; without it score_poses runs numpy only")
    from prism_loc.ndt.batch_numba import LANES

    ndt_map, scan = world
    rng = np.random.default_rng(19)
    n = 2 * LANES + 5
    poses = np.c_[rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.05, (n, 2)), rng.normal(0, 0.5, n)]
    batched = score_poses(ndt_map, scan, poses, backend="numba")
    alone = np.concatenate([score_poses(ndt_map, scan, p[None], backend="numba") for p in poses])
    np.testing.assert_array_equal(batched, alone)
    np.testing.assert_array_equal(score_poses(ndt_map, scan, poses[3:], backend="numba"), batched[3:])
    assert len(np.unique(batched)) == n  # the poses differ, so a mix-up of lanes would show


def test_numba_backend_without_numba_is_an_error(world, monkeypatch):
    from prism_loc.ndt import batch_score

    ndt_map, scan = world
    monkeypatch.setattr(batch_score, "_numba_kernel", lambda: None)
    with pytest.raises(ValueError, match="needs the numba package"):
        score_poses(ndt_map, scan, np.zeros((2, 6)), backend="numba")
    expected = score_poses(ndt_map, scan, np.zeros((2, 6)), backend="numpy")
    np.testing.assert_array_equal(score_poses(ndt_map, scan, np.zeros((2, 6)), backend="auto"), expected)
    with pytest.raises(ValueError, match="backend"):
        score_poses(ndt_map, scan, np.zeros((2, 6)), backend="cuda")


def test_planar_particles_and_per_particle_tilt(world):
    ndt_map, scan = world
    xy_yaw = np.array([[0.0, 0.0, 0.0], [0.3, -0.1, 0.2], [-0.2, 0.4, -0.5]])
    zrp = np.array([[0.0, 0.0, 0.0], [0.1, 0.02, -0.01], [-0.05, 0.0, 0.03]])
    poses = planar_poses(xy_yaw, zrp)
    np.testing.assert_array_equal(poses[1], [0.3, -0.1, 0.1, 0.02, -0.01, 0.2])
    expected = [score(ndt_map, scan, p) for p in poses]
    np.testing.assert_allclose(score_planar(ndt_map, scan, xy_yaw, zrp), expected, rtol=1e-9)
    np.testing.assert_allclose(score_planar(ndt_map, scan, xy_yaw), score_poses(ndt_map, scan, planar_poses(xy_yaw)))


def test_score_peaks_at_the_true_pose(world):
    ndt_map, scan = world
    true = np.array([0.6, -0.4, 0.0, 0.0, 0.0, 0.15])  # the sensor's pose in the map
    sensor = (scan - true[:3]) @ rotation_matrices(true[3:])  # the map points seen from there
    offsets = np.linspace(-0.5, 0.5, 21)  # 5 cm / 0.05 rad steps
    for axis in (0, 1, 5):
        sweep = np.tile(true, (len(offsets), 1))
        sweep[:, axis] += offsets
        for nb in (1, 7):
            values = score_poses(ndt_map, sensor, sweep, neighbours=nb)
            assert np.argmax(values) == 10, (axis, nb, values)
            assert values[10] > 1.1 * max(values[0], values[-1])


def test_batched_score_is_deterministic(world):
    ndt_map, scan = world
    poses = planar_poses(np.random.default_rng(15).normal(0, 0.3, (300, 3)))
    np.testing.assert_array_equal(score_poses(ndt_map, scan, poses), score_poses(ndt_map, scan.copy(), poses.copy()))
    assert score(ndt_map, scan, poses[3]) == score(ndt_map, scan, poses[3])


def test_empty_and_bad_inputs(world):
    ndt_map, scan = world
    assert score(ndt_map, np.zeros((0, 3)), np.zeros(6)) == 0.0
    np.testing.assert_array_equal(score_poses(ndt_map, np.zeros((0, 3)), np.zeros((4, 6))), np.zeros(4))
    far = score_derivatives(ndt_map, scan + 1000.0, np.zeros(6))
    assert far.value == 0.0 and far.pairs == 0 and not far.gradient.any()
    with pytest.raises(ValueError, match="finite"):
        score_poses(ndt_map, np.array([[np.nan, 0.0, 0.0]]), np.zeros((1, 6)))
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        score(ndt_map, scan, np.zeros(5))


def test_real_scan_pair_scores_highest_at_the_reference_alignment(shared_data):
    folder = shared_data / "ndt-omp-scans"
    target = read_pcd(folder / "251370668.pcd").xyz.astype(np.float64)
    source = read_pcd(folder / "251371071.pcd").xyz.astype(np.float64)
    reference = np.loadtxt(folder / "T_target_source_from_small_gicp.txt")  # small_gicp's alignment
    ndt_map = NdtVoxelMap.build(target, 1.0)
    pts = source[np.random.default_rng(16).choice(len(source), 3000, replace=False)]
    ref = pose_vector(reference)
    shifted = np.tile(ref, (5, 1))
    shifted[1:, :2] += [[0.1, 0], [-0.1, 0], [0, 0.1], [0, -0.1]]  # 10 cm off along x and y
    values = score_poses(ndt_map, pts, shifted)
    assert np.argmax(values) == 0 and values[0] > score(ndt_map, pts, np.eye(4))
    # 20 cm off in x or y, the gradient (the ascent direction) has a component back towards it
    for offset in ([0.2, 0.0], [-0.2, 0.0], [0.0, 0.2], [0.0, -0.2]):
        start = ref.copy()
        start[:2] += offset
        gradient = score_derivatives(ndt_map, pts, start, neighbours=7, order=1).gradient[:2]
        assert gradient @ -np.array(offset) > 0.0, offset


def test_numba_exponential_is_within_two_ulp_of_libm():
    pytest.importorskip("numba", reason="numba is optional; without it score_poses runs numpy only")
    from prism_loc.ndt.batch_numba import exp_nonpositive

    rng = np.random.default_rng(23)
    # the kernel's exponents: -d2 q / 2 <= 0 (q >= 0), a round-off above 0, and the floor at -708
    a = np.r_[0.0, 1e-17, -1e-300, -math.log(2.0) / 2, rng.uniform(-40.0, 0.0, 20000),
              rng.uniform(-707.9, -40.0, 5000), -708.0, -708.1, -745.2, -1e6]  # fmt: skip
    out, scratch = np.full(len(a) + 3, np.nan), np.empty(len(a) + 3)
    exp_nonpositive(a, out, scratch, len(a))
    expected = np.array([math.exp(x) for x in a])
    normal = a >= -708.0
    ulps = np.abs(out[: len(a)][normal] - expected[normal]) / np.spacing(expected[normal])
    assert ulps.max() <= 2.0
    assert 0.3 < np.mean(ulps == 0) < 1.0  # not libm itself: most, not all, are the same double
    assert out[0] == 1.0 and out[1] == math.exp(1e-17)
    np.testing.assert_array_equal(out[: len(a)][~normal], 0.0)  # below the floor: 0 (exp(-708.1) ~ 2e-308)
    assert np.isnan(out[len(a) :]).all()  # only n values written
