"""NDT registration (prism_loc.ndt.registration): line search, Newton direction, fused kernel, accuracy, covariance."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.entry import main
from prism_loc.cloud.preprocess import voxel_downsample
from prism_loc.maps.pcd import read_pcd, write_pcd
from prism_loc.ndt import line_search
from prism_loc.ndt.euler import pose_matrix, pose_vector, rotation_derivatives
from prism_loc.ndt.radius_score import radius_pairs, radius_score_derivatives
from prism_loc.ndt.registration import NdtRegistrationParams, newton_direction, register
from prism_loc.ndt.score import gauss_constants, score_derivatives
from prism_loc.ndt.voxel_map import NdtVoxelMap

# a known target <- source motion: 0.3 m, -0.2 m, 0.05 m; roll 1 deg, pitch -1.5 deg, yaw 4 deg
TRUTH = np.array([0.3, -0.2, 0.05, math.radians(1.0), math.radians(-1.5), math.radians(4.0)])


def room(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points on a 30 m x 24 m floor, its four 4 m walls and six 2 m x 3 m x 1.5 m boxes, 1 cm noise: planes in
    every direction, so all six pose components are observable."""
    kinds = rng.integers(0, 3, n)  # floor, walls, boxes
    u, v = rng.uniform(0, 1, (2, n))
    pts = np.empty((n, 3))
    floor = kinds == 0
    pts[floor] = np.c_[u[floor] * 30 - 15, v[floor] * 24 - 12, np.zeros(floor.sum())]
    walls = kinds == 1
    side = rng.integers(0, 4, walls.sum())
    along, up = u[walls], v[walls] * 4
    x = np.select([side == 0, side == 1], [np.full(len(side), -15.0), np.full(len(side), 15.0)], along * 30 - 15)
    y = np.select([side == 2, side == 3], [np.full(len(side), -12.0), np.full(len(side), 12.0)], along * 24 - 12)
    pts[walls] = np.c_[x, y, up]
    boxes = kinds == 2
    centres = np.array([[-8, -6], [-2, 5], [6, -4], [9, 7], [0, -8], [-10, 6]], float)
    c = centres[rng.integers(0, 6, boxes.sum())]
    face = rng.integers(0, 5, boxes.sum())  # -x, +x, -y, +y, top
    a, b = u[boxes], v[boxes]
    local = np.select(
        [face[:, None] == k for k in range(5)],
        [np.c_[np.full_like(a, -1.0), a * 3 - 1.5, b * 1.5], np.c_[np.full_like(a, 1.0), a * 3 - 1.5, b * 1.5],
         np.c_[a * 2 - 1, np.full_like(a, -1.5), b * 1.5], np.c_[a * 2 - 1, np.full_like(a, 1.5), b * 1.5],
         np.c_[a * 2 - 1, b * 3 - 1.5, np.full_like(a, 1.5)]],
    )  # fmt: skip
    pts[boxes] = local + np.c_[c, np.zeros(len(c))]
    return pts + rng.normal(0.0, 0.01, pts.shape)


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation deg) of estimate^-1 truth."""
    d = np.linalg.inv(truth) @ estimate
    cos = np.clip((np.trace(d[:3, :3]) - 1) / 2, -1.0, 1.0)
    return float(np.linalg.norm(d[:3, 3])), math.degrees(math.acos(cos))


@pytest.fixture(scope="module")
def world():
    """The room's map (40,000 points, 1 m voxels) and a scan of other points of it seen from TRUTH."""
    rng = np.random.default_rng(7)
    target = room(rng, 40_000)
    truth = pose_matrix(TRUTH)
    scan_in_map = room(rng, 6_000)  # other samples of the same surfaces, so the optimum is unbiased
    source = (scan_in_map - truth[:3, 3]) @ truth[:3, :3]  # x_source = R^T (x_map - t)
    return NdtVoxelMap.build(target, 1.0), source, truth


# ---- the line search on 1-D problems ----------------------------------------------------------------------


def test_more_thuente_interpolates_the_minimum_of_a_quadratic_after_an_overshoot():
    # phi(a) = (a - 2)^2: phi(0) = 4, phi'(0) = -4. The first trial a = 10 fails sufficient decrease
    # (psi(10) = 64 - 4 + 1e-4 * 4 * 10 > 0), so case 1 interpolates psi(a) = (a - 2)^2 - 4 + 4e-4 a, a quadratic
    # the cubic and quadratic fits reproduce exactly: its minimiser 2 - 2e-4 = 1.9998, accepted on one trial.
    calls = []

    def phi(a):
        calls.append(a)
        return (a - 2.0) ** 2, 2.0 * (a - 2.0)

    step, trials = line_search.more_thuente(phi, 4.0, -4.0, step_init=10.0, step_min=1e-3, step_max=20.0)
    assert step == pytest.approx(1.9998, abs=1e-9)
    assert trials == 1 and calls[0] == 10.0


def test_more_thuente_keeps_a_step_that_passes_and_clamps_to_step_max():
    # PCL's test: psi(a) <= 0 and phi'(a) <= -nu phi'(0). On (a - 2)^2 the trial 1.0 passes (psi = -2.9996,
    # phi' = -2 <= 3.6): no further trial. A Newton length of 5 with step_max 0.1 is cut to 0.1 and passes.
    def phi(a):
        return (a - 2.0) ** 2, 2.0 * (a - 2.0)

    assert line_search.more_thuente(phi, 4.0, -4.0, 1.0, 1e-3, 20.0) == (1.0, 0)
    assert line_search.more_thuente(phi, 4.0, -4.0, 5.0, 1e-3, 0.1) == (0.1, 0)


def test_more_thuente_on_a_non_quadratic_ends_with_sufficient_decrease_near_the_minimum():
    # phi(a) = -exp(-(a - 1)^2): minimum at a = 1, flat beyond ~3; from a = 6 the search must come back.
    def phi(a):
        e = math.exp(-((a - 1.0) ** 2))
        return -e, 2.0 * (a - 1.0) * e

    f0, g0 = phi(0.0)
    step, trials = line_search.more_thuente(phi, f0, g0, 6.0, 1e-4, 10.0)
    f, g = phi(step)
    assert f <= f0 + line_search.MU * step * g0  # sufficient decrease
    assert g <= -line_search.NU * g0  # PCL's curvature test
    assert 0.5 < step < 1.5 and 1 <= trials <= line_search.MAX_TRIALS


def test_backtracking_halves_until_armijo_holds():
    # (a - 2)^2 from 10: phi(10) = 64, phi(5) = 9 both > 4 - 4e-4 a; phi(2.5) = 0.25 passes after 2 halvings
    def phi(a):
        return (a - 2.0) ** 2, 2.0 * (a - 2.0)

    assert line_search.backtracking(phi, 4.0, -4.0, 10.0, 1e-3, 20.0) == (2.5, 2)


def test_line_searches_refuse_an_ascent_direction():
    with pytest.raises(ValueError, match="descent"):
        line_search.more_thuente(lambda a: (a, 1.0), 0.0, 1.0, 1.0, 1e-3, 1.0)


def test_newton_direction_climbs_even_where_the_hessian_is_indefinite():
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    hessian = q @ np.diag([-5.0, -2.0, -1.0, 0.5, 3.0, -1e-12]) @ q.T  # two positive curvatures, one ~0
    for _ in range(20):
        gradient = rng.normal(size=6)
        assert gradient @ newton_direction(gradient, hessian) > 0  # an ascent direction of the score
    negative = q @ np.diag([-5.0, -2.0, -1.0, -0.5, -3.0, -4.0]) @ q.T
    g = rng.normal(size=6)
    np.testing.assert_allclose(newton_direction(g, negative), -np.linalg.solve(negative, g), rtol=1e-10)


# ---- the fused kernel against the numpy reference ---------------------------------------------------------


def test_radius_neighbourhood_is_every_voxel_mean_within_the_radius(world):
    # PCL's radiusSearch over all voxel means, by brute force, against the 27-voxel hash lookups of radius_pairs
    ndt_map, source, _ = world
    pts = source[:500] @ pose_matrix(TRUTH)[:3, :3].T + TRUTH[:3]
    point, voxel = radius_pairs(ndt_map, pts, ndt_map.resolution)
    dist2 = ((pts[:, None, :] - ndt_map.means[None, :, :]) ** 2).sum(axis=2)
    brute_point, brute_voxel = np.nonzero(dist2 <= ndt_map.resolution**2)
    assert sorted(zip(point, voxel, strict=True)) == sorted(zip(brute_point, brute_voxel, strict=True))
    assert len(point) > 2 * len(pts)  # more than the own voxel: the neighbourhood matters


def test_radius_score_derivatives_match_finite_differences(world):
    ndt_map, source, _ = world
    pose = TRUTH + np.array([0.05, -0.04, 0.02, 0.01, -0.01, 0.02])
    ref = radius_score_derivatives(ndt_map, source[:1000], pose)
    h = 1e-6  # central differences; the pair set is fixed for steps this small (no mean crosses the radius)
    for i in range(6):
        step = np.zeros(6)
        step[i] = h
        plus = radius_score_derivatives(ndt_map, source[:1000], pose + step)
        minus = radius_score_derivatives(ndt_map, source[:1000], pose - step)
        assert (plus.value - minus.value) / (2 * h) == pytest.approx(ref.gradient[i], rel=1e-5, abs=1e-4)
        np.testing.assert_allclose((plus.gradient - minus.gradient) / (2 * h), ref.hessian[i], rtol=1e-4,
                                   atol=1e-4 * np.abs(ref.hessian).max())  # fmt: skip


@pytest.mark.parametrize("neighbours", [1, 7, 27])
@pytest.mark.parametrize("convention", ["rpy", "xyz"])
def test_numba_kernel_matches_the_numpy_reference(world, neighbours, convention):
    pytest.importorskip("numba")
    from prism_loc.ndt.score_numba import FusedScore

    ndt_map, source, _ = world
    pose = TRUTH + np.array([0.05, -0.04, 0.02, 0.01, -0.01, 0.02])
    if neighbours == 27:
        ref = radius_score_derivatives(ndt_map, source, pose, convention=convention)
    else:
        ref = score_derivatives(ndt_map, source, pose, neighbours=neighbours, convention=convention)
    rot, d_rot, d2_rot = rotation_derivatives(pose[3:], convention)
    d1, d2 = gauss_constants(ndt_map.resolution)
    value, grad, hess, pairs = FusedScore(ndt_map, neighbours)(
        np.ascontiguousarray(source), rot, pose[:3].copy(), d_rot, d2_rot, d1, d2, 2
    )
    assert pairs == ref.pairs > 0.9 * len(source) * (1 if neighbours == 1 else 1.5)  # 7, 27: more than 1 a point
    assert value == pytest.approx(ref.value, rel=1e-12)
    np.testing.assert_allclose(grad, ref.gradient, rtol=1e-9, atol=1e-9 * np.abs(ref.gradient).max())
    np.testing.assert_allclose(hess, ref.hessian, rtol=1e-9, atol=1e-9 * np.abs(ref.hessian).max())


@pytest.mark.parametrize("convention", ["rpy", "xyz"])
def test_compiled_rotation_derivatives_are_numpys_to_the_bit(convention):
    pytest.importorskip("numba")
    from prism_loc.ndt import euler_numba
    from prism_loc.ndt.registration import _rotation_derivatives

    assert not (euler_numba.products_match(True) and euler_numba.products_match(False))  # the probe tells them apart
    rng = np.random.default_rng(31)
    angles = rng.normal(0.0, 1.0, (300, 3)) * rng.choice([1e-6, 0.01, 1.0, 3.0], (300, 1))
    angles[::7, 1] = 0.0  # sin 0 = 0 and -sin 0 = -0.0 among the entries: the signs of zero sums
    angles[::11, 2] = -0.0
    for a in angles:
        for ours, numpys in zip(_rotation_derivatives(a, convention), rotation_derivatives(a, convention), strict=True):
            np.testing.assert_array_equal(ours, numpys)
            np.testing.assert_array_equal(np.signbit(ours), np.signbit(numpys))


def test_chunk_totals_are_numpys_sum_and_mirror():
    pytest.importorskip("numba")
    from prism_loc.ndt.score_numba import chunk_totals

    rng = np.random.default_rng(32)
    sums = rng.normal(size=(16, 43)) * 10.0 ** rng.uniform(-6, 6, (16, 43))
    sums[:, 8] = -0.0  # H[0, 1] a sum of -0.0: numpy's mirror adds +0.0, so +0.0 both sides
    pairs = rng.integers(0, 100, 16)
    value, gradient, hessian, count = chunk_totals(sums, pairs)
    total = sums.sum(axis=0)
    upper = total[7:].reshape(6, 6)
    expected = np.triu(upper) + np.triu(upper, 1).T
    assert value == total[0] and count == pairs.sum()
    np.testing.assert_array_equal(gradient, total[1:7])
    np.testing.assert_array_equal(hessian, expected)
    np.testing.assert_array_equal(np.signbit(hessian), np.signbit(expected))
    assert not np.signbit(hessian[1, 0])


@pytest.mark.parametrize("neighbours", [1, 27])
def test_numba_and_numpy_registrations_agree(world, neighbours):
    pytest.importorskip("numba")
    ndt_map, source, _ = world
    a = register(ndt_map, source[:2000], None, NdtRegistrationParams(backend="numpy", neighbours=neighbours))
    b = register(ndt_map, source[:2000], None, NdtRegistrationParams(backend="numba", neighbours=neighbours))
    assert a.iterations == b.iterations and a.evaluations == b.evaluations
    np.testing.assert_allclose(a.transform, b.transform, atol=1e-9)


def test_a_map_builds_its_kernel_tables_once_and_a_rebuilt_map_its_own(world, monkeypatch):
    pytest.importorskip("numba")
    from prism_loc.ndt import score_numba

    _, source, _ = world
    builds = []
    real = score_numba.FusedScore

    def counting(*args):
        builds.append(args[1])
        return real(*args)

    monkeypatch.setattr(score_numba, "FusedScore", counting)
    twin = NdtVoxelMap.build(room(np.random.default_rng(7), 40_000), 1.0)  # the same map, another object
    params = NdtRegistrationParams(backend="numba", neighbours=7)
    first = register(twin, source[:1000], None, params)
    again = register(twin, source[:1000], None, params)
    assert builds == [7]  # the second registration reused the first's tables
    np.testing.assert_array_equal(first.transform, again.transform)
    register(twin, source[:1000], None, NdtRegistrationParams(backend="numba", neighbours=1))
    assert builds == [7, 1]  # one table set per neighbourhood


# ---- accuracy and covariance ------------------------------------------------------------------------------


@pytest.mark.parametrize("search", ["more-thuente", "backtracking"])
def test_recovers_a_known_transform_of_a_structured_cloud(world, search):
    ndt_map, source, truth = world
    result = register(ndt_map, source, None, NdtRegistrationParams(line_search=search))
    metres, degrees = pose_error(result.transform, truth)
    # the bound: 1 cm, 0.1 deg (the optimum sits within ~1 mm: both clouds sample the same surfaces)
    assert metres < 0.01 and degrees < 0.1, (metres, degrees)
    assert result.converged and result.iterations < 35


def test_covariance_is_symmetric_positive_definite_and_shrinks_with_more_points(world):
    ndt_map, source, truth = world
    params = NdtRegistrationParams()
    few = register(ndt_map, source[:1500], truth, params)
    many = register(ndt_map, source, truth, params)
    for cov in (few.covariance, many.covariance):
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0
    # Laplace: information adds up point by point, so 4x the points gives ~1/4 the variance in every direction
    ratio = np.diag(many.covariance) / np.diag(few.covariance)
    assert np.all((ratio > 0.15) & (ratio < 0.4)), ratio
    assert np.sqrt(many.covariance[0, 0]) < 0.01  # m: thousands of planar points pin x to millimetres


def test_the_step_cap_bounds_the_iterations():
    # from 0.5 m off, steps of at most step_size 0.1 need >= 5 iterations; max_iterations 3 stops unconverged
    rng = np.random.default_rng(1)
    target = room(rng, 20_000)
    ndt_map = NdtVoxelMap.build(target, 1.0)
    source = room(rng, 3000) - [0.5, 0.0, 0.0]
    capped = register(ndt_map, source, None, NdtRegistrationParams(max_iterations=3))
    assert capped.iterations == 3 and not capped.converged
    # three steps of length 0.1 (norm over m and rad), nearly all along x
    assert np.linalg.norm(pose_vector(capped.transform)) <= 0.3 + 1e-12
    assert capped.transform[0, 3] == pytest.approx(0.3, abs=1e-4)
    full = register(ndt_map, source, None)
    assert full.converged and abs(full.transform[0, 3] - 0.5) < 0.01


def test_real_velodyne_pair_within_1cm_and_0_1deg_of_small_gicp(shared_data):
    folder = shared_data / "ndt-omp-scans"
    target = read_pcd(folder / "251370668.pcd").xyz.astype(float)
    scan = read_pcd(folder / "251371071.pcd").xyz.astype(float)
    reference = np.loadtxt(folder / "T_target_source_from_small_gicp.txt")
    source = scan[voxel_downsample(scan, 0.1)]
    # resolution 2 m (the benchmark's, as ndt_omp's example), PCL's radius neighbourhood (the default). Measured
    # 4.8 mm, 0.085 deg, as PCL 1.13 (4.8 mm, 0.090 deg): NDT's own optimum here, not a loose convergence (the
    # 7-voxel neighbourhood gives 7.5 mm, 0.099 deg; 1 m voxels 14-18 mm, 0.22-0.26 deg; benchmarks/README.md)
    result = register(NdtVoxelMap.build(target, 2.0), source, np.eye(4))
    metres, degrees = pose_error(result.transform, reference)
    assert result.converged and metres < 0.01 and degrees < 0.1, (metres, degrees)


# ---- the command line -------------------------------------------------------------------------------------


def test_register_command_prints_one_json_line(world, tmp_path, capsys):
    ndt_map, source, truth = world
    rng = np.random.default_rng(5)
    write_pcd(tmp_path / "map.pcd", room(rng, 20_000).astype(np.float32))
    write_pcd(tmp_path / "scan.pcd", source.astype(np.float32))
    assert main(["register", "--target", str(tmp_path / "map.pcd"), "--source", str(tmp_path / "scan.pcd"),
                 "--json", "--leaf", "0.05"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out.strip())
    assert {"transform", "score", "iterations", "build_ms", "align_ms"} <= out.keys()
    metres, degrees = pose_error(np.array(out["transform"]).reshape(4, 4), truth)
    assert metres < 0.01 and degrees < 0.1 and out["score"] > 0 and out["build_ms"] > 0


def test_register_command_names_a_missing_file(tmp_path, capsys):
    write_pcd(tmp_path / "scan.pcd", np.zeros((10, 3), np.float32))
    missing = tmp_path / "absent.pcd"
    assert main(["register", "--target", str(missing), "--source", str(tmp_path / "scan.pcd")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(missing) in err and err.count("\n") == 0


def test_out_of_range_settings_are_refused_at_every_call_valid_ones_validated_once() -> None:
    # register() remembers the settings that passed validate() (they are frozen); a bad step_size is never
    # remembered, so it is refused on each call with the field named.
    from prism_loc.errors import UserError
    from prism_loc.ndt import registration as module
    from prism_loc.ndt.registration import NdtRegistrationParams, register
    from prism_loc.ndt.voxel_map import NdtVoxelMap

    ndt_map = NdtVoxelMap.build(np.random.default_rng(0).normal(size=(500, 3)), 1.0)
    bad = NdtRegistrationParams(step_size=-1.0)
    for _ in range(2):
        with pytest.raises(UserError, match=r"^NDT registration: step_size: -1.0 is outside \[0.0001, 10.0\]"):
            register(ndt_map, np.zeros((5, 3)), None, bad)
    assert bad not in module._VALID_PARAMS
    good = NdtRegistrationParams(max_iterations=7)
    register(ndt_map, np.random.default_rng(1).normal(size=(50, 3)), None, good)
    assert good in module._VALID_PARAMS
