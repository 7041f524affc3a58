"""The 3D layers on a real viser server, without a browser: what each adds, at what precision, and when it redraws.

Frames are built by hand (a synthetic map cloud, a state with drawables), as a 3D backend would hand them over.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import viser
from scipy.spatial.transform import Rotation

from app.studio import drawing, drawing3d
from app.studio.capture import copy_state
from app.studio.cloud_layers import (
    MAX_ELLIPSOIDS,
    EllipsoidLayer,
    EstimatePath3dLayer,
    MapCloudLayer,
    PoseAxesLayer,
    RawCloudLayer,
    ScoredCloudLayer,
)
from app.studio.frame import Frame, history_from_arrays
from app.studio.layer_menu import LayerOffer, legend_rows
from app.studio.registry import LAYERS
from prism_loc.backend import EstimatorState


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def calls(server, monkeypatch):
    """Counts of the scene's add_* calls made during one test."""
    counts: Counter[str] = Counter()
    for name in ("add_point_cloud", "add_batched_meshes_simple", "add_frame", "add_line_segments"):
        original = getattr(server.scene, name)

        def counted(*args, _name=name, _original=original, **kwargs):
            counts[_name] += 1
            return _original(*args, **kwargs)

        monkeypatch.setattr(server.scene, name, counted)
    return counts


def map_cloud(n: int = 300_000, seed: int = 0) -> np.ndarray:
    """A 100 m x 100 m x 10 m box of points, with the lowest at z = -1 and the highest at z = 11."""
    rng = np.random.default_rng(seed)
    xyz = rng.uniform([0.0, 0.0, 0.0], [100.0, 100.0, 10.0], (n, 3)).astype(np.float32)
    xyz[0, 2], xyz[1, 2] = -1.0, 11.0
    return xyz


def voxels(v: int, seed: int = 0, spread: float = 20.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.normal(scale=0.2, size=(v, 3, 3))
    return {
        "means": rng.uniform(-spread, spread, (v, 3)),
        "covariances": a @ np.swapaxes(a, 1, 2) + 1e-4 * np.eye(3),
        "values": rng.random(v),
    }


def frame_with(**drawables) -> Frame:
    return Frame(state=EstimatorState(pose=np.zeros(3), drawables=drawables))


# --- the map cloud --------------------------------------------------------------------------------------


def test_a_300k_point_map_is_drawn_as_200k_float32_points_coloured_by_height(server, calls):
    layer = MapCloudLayer(server)
    cloud = map_cloud()
    layer.update(Frame(map_cloud=cloud))
    handle = layer._handles["points"]
    assert handle.points.shape == (drawing3d.MAX_DISPLAY_POINTS, 3) == (200_000, 3)
    assert handle.points.dtype == np.float32 and handle.precision == "float32"
    # A subset of the map's own points, bit for bit (float16 would move a point at 100 m by up to 3 cm).
    index = drawing3d.display_subsample(cloud)
    np.testing.assert_array_equal(handle.points, cloud[index])
    # The lowest drawn point takes the map ramp's first colour (viridis halfway to white), the highest its last (beyond
    # the 1 / 99 percentiles).
    z = handle.points[:, 2]
    np.testing.assert_array_equal(handle.colors[np.argmin(z)], np.round(drawing.MAP_HEIGHT_STOPS[0]))
    np.testing.assert_array_equal(handle.colors[np.argmax(z)], np.round(drawing.MAP_HEIGHT_STOPS[-1]))
    assert calls["add_point_cloud"] == 1


def test_the_map_cloud_is_drawn_once_per_map_and_the_sample_is_the_same_every_time(server, calls):
    layer = MapCloudLayer(server)
    cloud = map_cloud()
    for _ in range(3):
        layer.update(Frame(map_cloud=cloud))
    assert calls["add_point_cloud"] == 1
    first = layer._handles["points"].points.copy()
    layer.update(Frame(map_cloud=cloud.copy()))  # another map object: drawn again, same points
    assert calls["add_point_cloud"] == 2
    np.testing.assert_array_equal(layer._handles["points"].points, first)
    layer.update(Frame(map_cloud=None))  # an occupancy map opened instead
    assert "points" not in layer._handles


def test_a_small_map_is_drawn_whole_and_a_hidden_layer_draws_it_only_when_shown(server, calls):
    layer = MapCloudLayer(server)
    layer.visible = False
    cloud = map_cloud(5000)
    layer.update(Frame(map_cloud=cloud))
    assert calls["add_point_cloud"] == 0
    layer.visible = True
    assert calls["add_point_cloud"] == 1 and layer.drawn == 5000


# --- the scored scan --------------------------------------------------------------------------------------


def test_the_scored_cloud_is_red_at_zero_green_at_one_float32_and_gone_when_absent(server, calls):
    layer = ScoredCloudLayer(server)
    points = np.array([[100.01, 0.0, 1.0], [100.02, 0.0, 1.0], [50.0, 50.0, 2.0]])
    layer.update(frame_with(cloud={"points": points, "values": np.array([0.0, 1.0, 0.5])}))
    handle = layer._handles["points"]
    assert handle.points.dtype == np.float32 and handle.precision == "float32"
    np.testing.assert_allclose(handle.points, points, atol=1e-5)  # the 1 cm apart at 100 m stay 1 cm apart
    np.testing.assert_array_equal(handle.colors[0], drawing.SCORE_STOPS[0])
    np.testing.assert_array_equal(handle.colors[1], drawing.SCORE_STOPS[-1])
    # A new scan of another size is an update of the same node.
    more = np.random.default_rng(1).uniform(0, 10, (3000, 3))
    layer.update(frame_with(cloud={"points": more, "values": np.ones(3000)}))
    assert layer._handles["points"].points.shape == (3000, 3) and calls["add_point_cloud"] == 1
    layer.update(frame_with())
    assert "points" not in layer._handles


def test_before_a_pose_ndt3d_s_raw_cloud_is_drawn_grey_and_after_one_its_scored_cloud_replaces_it(server, calls):
    """A real ndt3d on the synthetic world of tests/ndt3d_world.py: one sweep with odometry and no pose, then a pose
    and the same sweep (the forced first update)."""
    from ndt3d_world import lidar_sweep, mount_transform, sample_map, trajectory

    from app.studio.robot_layers import RAW_SCAN_LEGEND, RAW_SCAN_RGB
    from prism_loc.messages import Odometry
    from prism_loc.ndt3d import Ndt3dLocalizer, Ndt3dParams

    world = sample_map(20.0, np.random.default_rng(1))
    loc = Ndt3dLocalizer(Ndt3dParams(), world, seed=0)
    loc.add_transform(mount_transform(), static=True)
    x, y, yaw = trajectory(np.array([0.1]))[0]
    loc.add_odometry(Odometry(
        stamp=0.1, frame_id="odom", child_frame_id="base_link", position=np.array([x, y, 0.0]),
        orientation=np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]), pose_covariance=np.zeros((6, 6)),
        linear_velocity=np.zeros(3), angular_velocity=np.zeros(3), twist_covariance=np.zeros((6, 6)),
    ))  # fmt: skip
    sweep = lidar_sweep(0.1, np.random.default_rng(0))
    layers = [RawCloudLayer(server), ScoredCloudLayer(server)]
    raw, scored = layers
    offer = LayerOffer(layers)

    def draw() -> Frame:
        frame = Frame(map_cloud=world, state=copy_state(loc.state()), params=loc.params)
        for layer in layers:
            layer.update(frame)
        offer.update(frame)
        return frame

    loc.add_point_cloud(sweep.cloud)
    frame = draw()
    handle = raw._handles["points"]
    assert len(handle.points) == len(sweep.cloud.xyz) == 10_916 and handle.precision == "float32"
    assert np.all(handle.colors == RAW_SCAN_RGB) and "points" not in scored._handles
    assert [layer.key for layer in offer.offered] == ["raw_cloud"]
    assert [text for _, text in legend_rows(offer.offered, frame)] == [RAW_SCAN_LEGEND]  # in odom: RViz's way

    loc.set_initial_pose(None, np.array([x, y, yaw]), np.diag([0.01, 0.01, 0.003]))
    loc.add_point_cloud(sweep.cloud)
    frame = draw()
    cloud = frame.state.drawables["cloud"]
    assert "points" not in raw._handles and len(scored._handles["points"].points) == len(cloud["points"]) > 100
    assert calls["add_point_cloud"] == 2  # one node each: the raw cloud's, gone, then the scored cloud's
    assert [text for _, text in legend_rows(offer.offered, frame)] == ["scan by score, poor to good"]


# --- the ellipsoids ---------------------------------------------------------------------------------------


def test_ellipsoids_are_one_batched_icosphere_per_voxel_coloured_by_value(server, calls):
    layer = EllipsoidLayer(server)
    layer.visible = True
    drawable = voxels(500)
    layer.update(frame_with(ellipsoids=drawable))
    handle = layer._handles["mesh"]
    vertices, faces = drawing3d.unit_icosphere(1)
    assert handle.vertices.shape == vertices.shape == (42, 3) and handle.faces.shape == faces.shape == (80, 3)
    assert handle.batched_positions.shape == (500, 3)  # drawn: 500 x 42 vertices, one mesh
    assert len(handle.batched_positions) * len(handle.vertices) == 500 * 42
    np.testing.assert_allclose(handle.batched_positions, drawable["means"], atol=1e-5)
    np.testing.assert_array_equal(handle.batched_colors, drawing.colormap(drawable["values"], drawing.PLANARITY_STOPS))
    # Each instance maps the sphere onto its covariance's 2-sigma surface: x^T C^-1 x = 4.
    rotation = Rotation.from_quat(np.asarray(handle.batched_wxyzs, float)[:, [1, 2, 3, 0]]).as_matrix()
    surface = np.einsum("vij,vkj->vki", rotation, vertices[None] * np.asarray(handle.batched_scales, float)[:, None])
    mahalanobis = np.einsum("vki,vij,vkj->vk", surface, np.linalg.inv(drawable["covariances"]), surface)
    np.testing.assert_allclose(mahalanobis, 4.0, rtol=1e-4)
    assert calls["add_batched_meshes_simple"] == 1


def test_ellipsoids_are_not_redrawn_when_unchanged_and_are_when_changed(server, calls):
    layer = EllipsoidLayer(server)
    layer.visible = True
    drawable = voxels(200)
    for _ in range(3):
        layer.update(frame_with(ellipsoids={k: v.copy() for k, v in drawable.items()}))  # new objects, same content
    assert calls["add_batched_meshes_simple"] == 1
    drawable["means"][0, 0] += 0.01  # refilled in place: still seen
    layer.update(frame_with(ellipsoids=drawable))
    assert calls["add_batched_meshes_simple"] == 2
    layer.update(frame_with())
    assert "mesh" not in layer._handles and layer.drawn == 0


def test_at_most_max_ellipsoids_are_drawn_the_nearest_the_estimate(server):
    layer = EllipsoidLayer(server)
    layer.visible = True
    drawable = voxels(MAX_ELLIPSOIDS + 2000, spread=50.0)
    state = EstimatorState(pose=np.zeros(3), position=np.array([10.0, -5.0, 1.0]), drawables={"ellipsoids": drawable})
    layer.update(Frame(state=state))
    drawn = np.asarray(layer._handles["mesh"].batched_positions, float)
    assert len(drawn) == MAX_ELLIPSOIDS == layer.drawn
    d_all = np.linalg.norm(drawable["means"] - [10.0, -5.0, 1.0], axis=1)
    d_drawn = np.linalg.norm(drawn - [10.0, -5.0, 1.0], axis=1)
    assert d_drawn.max() <= np.sort(d_all)[MAX_ELLIPSOIDS - 1] + 1e-4


def test_hidden_ellipsoids_cost_nothing_and_show_the_latest_when_shown(server, calls):
    layer = EllipsoidLayer(server)  # off by default
    layer.update(frame_with(ellipsoids=voxels(100)))
    assert calls["add_batched_meshes_simple"] == 0
    layer.visible = True
    layer.update(frame_with(ellipsoids=voxels(100)))
    assert calls["add_batched_meshes_simple"] == 1


# --- the 6-DoF pose and the 3D path ----------------------------------------------------------------------


def test_the_6dof_axes_sit_at_the_full_pose_and_a_planar_state_draws_none(server):
    layer = PoseAxesLayer(server)
    layer.update(Frame(state=EstimatorState(pose=np.array([1.0, 2.0, 0.3]))))
    assert "frame" not in layer._handles  # laser2d: the planar estimate frame is the pose
    q = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_quat()  # x y z w
    state = EstimatorState(pose=np.array([1.0, 2.0, 0.3]), position=np.array([1.0, 2.0, 3.5]), orientation=q)
    layer.update(Frame(state=state))
    handle = layer._handles["frame"]
    np.testing.assert_allclose(handle.position, [1.0, 2.0, 3.5])
    np.testing.assert_allclose(handle.wxyz, [q[3], q[0], q[1], q[2]], atol=1e-12)


def test_the_3d_path_follows_the_history_z_and_a_planar_history_has_none(server):
    class Arrays:  # what Session.update_arrays() returns, plus the 3D column
        stamp = np.arange(5.0)
        pose = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
        particle_count = ess = update_ms = np.ones(5)
        position = np.column_stack([np.arange(5.0), np.zeros(5), 0.5 * np.arange(5.0)])

    history = history_from_arrays(Arrays)
    path = np.column_stack([history["t"], history["x"], history["y"], history["yaw"]])
    layer = EstimatePath3dLayer(server)
    layer.update(Frame(estimate_path=path, history=history))
    segments = layer._handles["path"].points
    assert segments.shape == (4, 2, 3)
    np.testing.assert_allclose(segments[:, 1, 2], [0.5, 1.0, 1.5, 2.0])
    Arrays.position = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])  # planar: z = 0
    planar = history_from_arrays(Arrays)
    assert "z" not in planar
    layer.update(Frame(estimate_path=path, history=planar))
    assert "path" not in layer._handles


def test_the_search_projection_is_its_structure_cells_laid_on_the_ground_under_each(server, monkeypatch):
    from app.studio.seed_layers import ProjectionLayer

    sent = []
    original = server.scene.add_point_cloud
    monkeypatch.setattr(server.scene, "add_point_cloud", lambda *a, **k: sent.append((a, k)) or original(*a, **k))
    occupancy = np.full((10, 20), -1, np.int8)  # 10 rows (y) x 20 columns (x) of 0.2 m from (-3, 1)
    occupancy[0, 11] = occupancy[0, 12] = 100  # two wall cells in the row at the origin: centres x -0.7, -0.5
    occupancy[4, 14] = 100  # centre (-0.1, 1.9)
    occupancy[5, 3] = 0  # ground a candidate may stand on: not drawn
    grid = {"origin": np.array([-3.0, 1.0]), "resolution": 0.2, "occupancy": occupancy, "band": np.array([0.5, 2.5])}
    # 0.5 m ground cells from (-1, 1): (-0.7, 1.1) in cell (0, 0), (-0.5, 1.1) in (0, 1), (-0.1, 1.9) in (1, 1);
    # unknown (NaN) ground counts as 0 m
    heights = np.array([[0.4, np.nan, 5.0], [0.5, 9.0, 0.7]])
    ground = {"origin": np.array([-1.0, 1.0]), "cell": 0.5, "heights": heights}
    state = EstimatorState(drawables={"projection": grid, "ground": ground})
    layer = ProjectionLayer(server)
    layer.update(Frame(state=copy_state(state)))
    (name, points, colors), kwargs = sent[-1]
    assert name == "/projection/structure" and colors == drawing.PROJECTION_RGB and points.dtype == np.float32
    np.testing.assert_allclose(points, [[-0.7, 1.1, 0.45], [-0.5, 1.1, 0.05], [-0.1, 1.9, 9.05]], atol=1e-6)
    assert kwargs["point_size"] == 0.2 and kwargs["point_shape"] == "square"
    layer.update(Frame(state=copy_state(state)))  # copied anew each frame, the same cells and ground: not resent
    assert len(sent) == 1
    heights[1, 1] = 3.0  # the backend's ground rebuilt: the cell over it follows
    layer.update(Frame(state=copy_state(state)))
    assert len(sent) == 2 and sent[-1][0][1][2, 2] == pytest.approx(3.05)
    grid["occupancy"] = np.zeros((10, 20), np.int8)  # a rebuilt grid with no structure: resent, empty
    layer.update(Frame(state=copy_state(state)))
    assert len(sent) == 3 and sent[-1][0][1].shape == (0, 3)
    layer.update(Frame(state=EstimatorState()))  # the search cancelled: its grid leaves the scene
    assert "structure" not in layer._handles


def test_the_projection_without_a_ground_field_lies_on_z_zero():
    occupancy = np.zeros((2, 3), np.int8)
    occupancy[1, 2] = 100
    points = drawing3d.projection_structure(occupancy, np.array([1.0, 2.0]), 0.5, None, 0.05)
    np.testing.assert_allclose(points, [[2.25, 2.75, 0.05]])


def test_every_3d_layer_is_registered_once():
    from app.studio.seed_layers import Candidate3dLayer, ProjectionLayer

    layers = (MapCloudLayer, RawCloudLayer, ScoredCloudLayer, EllipsoidLayer, PoseAxesLayer, EstimatePath3dLayer)
    for cls in (*layers, Candidate3dLayer, ProjectionLayer):
        assert LAYERS.count(cls) == 1
    assert len({cls.key for cls in LAYERS}) == len(LAYERS)


# --- the geometry behind them -----------------------------------------------------------------------------


@pytest.mark.parametrize("subdivisions, count", [(0, 12), (1, 42), (2, 162)])
def test_the_icosphere_is_closed_unit_and_outward_wound(subdivisions, count):
    vertices, faces = drawing3d.unit_icosphere(subdivisions)
    assert len(vertices) == count and len(faces) == 20 * 4**subdivisions
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 1.0, rtol=1e-6)
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    assert np.all(np.einsum("ij,ij->i", normals, vertices[faces].mean(axis=1)) > 0)
    # Closed: every edge is shared by exactly two faces (Euler: V - E + F = 2).
    edges = np.unique(np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1), axis=0)
    assert len(vertices) - len(edges) + len(faces) == 2


def test_quaternions_from_matrices_agree_with_scipy_including_half_turns():
    rotations = Rotation.concatenate(
        [Rotation.random(2000, random_state=3), Rotation.from_rotvec(np.pi * np.eye(3)), Rotation.identity(1)]
    )
    expected = rotations.as_quat()[:, [3, 0, 1, 2]]
    expected *= np.where(expected[:, :1] < 0, -1.0, 1.0)
    got = drawing3d.wxyz_from_matrices(rotations.as_matrix())
    # A half turn has w = 0 and two equal signs; compare as rotations there.
    np.testing.assert_allclose(Rotation.from_quat(got[:, [1, 2, 3, 0]]).as_matrix(), rotations.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(got[:2000], expected[:2000], atol=1e-12)


def test_a_flat_covariance_gives_a_flat_ellipsoid_along_its_axes():
    # diag(0.04, 0.01, 0) m^2: 2-sigma radii 0.4 and 0.2 m, and 0 across (a plane); eigh sorts them ascending.
    wxyz, scales = drawing3d.ellipsoid_instances(np.diag([0.04, 0.01, 0.0])[None])
    np.testing.assert_allclose(scales[0], [0.0, 0.2, 0.4], atol=1e-12)
    axes = Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]).as_matrix()[0]
    np.testing.assert_allclose(np.abs(axes), [[0, 0, 1], [0, 1, 0], [1, 0, 0]], atol=1e-12)


def test_colormap_clips_and_interpolates():
    stops = np.array([[0, 0, 0], [200, 100, 50]], float)
    np.testing.assert_array_equal(
        drawing.colormap(np.array([-1.0, 0.5, 2.0, np.nan]), stops),
        [[0, 0, 0], [100, 50, 25], [200, 100, 50], [0, 0, 0]],
    )
    assert drawing.height_colors(np.zeros(0)).shape == (0, 3)
    np.testing.assert_array_equal(drawing.height_colors(np.full(3, 2.0)), np.tile(drawing.HEIGHT_STOPS[0], (3, 1)))


def test_markers_draw_accepted_fixes_green_and_rejected_ones_red(server):
    from app.studio.cloud_layers import MarkerLayer

    layer = MarkerLayer(server)
    points = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]], dtype=np.float32)
    frame = Frame(state=EstimatorState(drawables={"markers": {"points": points, "values": np.array([1.0, 0.0, 1.0])}}))
    layer.update(frame)
    handle = layer._handles["points"]
    colors = np.asarray(handle.colors).reshape(-1, 3)
    assert colors[0][1] > colors[0][0] and colors[1][0] > colors[1][1]  # green accepted, red rejected
    assert handle.point_size == 0.25 and np.asarray(handle.points).dtype == np.float32
    layer.update(Frame(state=EstimatorState()))
    assert "points" not in layer._handles


def test_the_full_pose_covariance_is_a_2_sigma_ellipsoid_at_the_pose(server):
    from app.studio.cloud_layers import PoseCovarianceLayer

    layer = PoseCovarianceLayer(server)
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.diag([0.04, 0.01, 0.0025])  # sigmas 0.2, 0.1, 0.05 m
    state = EstimatorState(
        pose=np.array([1.0, 2.0, 0.0]), position=np.array([1.0, 2.0, 0.5]), orientation=np.array([0, 0, 0, 1.0]),
        pose_covariance=cov,
    )  # fmt: skip
    layer.update(Frame(state=state))
    handle = layer._handles["mesh"]
    np.testing.assert_allclose(np.asarray(handle.batched_positions).reshape(3), [1.0, 2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(np.sort(np.asarray(handle.batched_scales).reshape(3)), [0.1, 0.2, 0.4], rtol=1e-5)
    moved = EstimatorState(**{**state.__dict__, "position": np.array([3.0, 2.0, 0.5])})
    layer.update(Frame(state=moved))
    assert layer._handles["mesh"] is handle  # updated in place, not re-sent whole
    np.testing.assert_allclose(np.asarray(handle.batched_positions).reshape(3), [3.0, 2.0, 0.5], atol=1e-6)
    layer.update(Frame(state=EstimatorState(pose=np.zeros(3), covariance=np.eye(3))))  # planar: not drawn
    assert "mesh" not in layer._handles


def test_3d_candidates_are_axes_at_their_full_pose_sized_and_labelled_by_posterior(server):
    from app.studio.seed_layers import Candidate3dLayer, CandidateLayer

    rotation = Rotation.from_euler("xyz", [0.05, -0.1, 1.2])
    transforms = np.tile(np.eye(4), (2, 1, 1))
    transforms[0, :3, :3], transforms[0, :3, 3] = rotation.as_matrix(), [4.0, -2.0, 1.3]
    transforms[1, :3, 3] = [30.0, 5.0, 0.0]
    state = EstimatorState(
        candidates=np.array([[4.0, -2.0, 1.2], [30.0, 5.0, 0.0]]),
        candidate_scores=np.array([0.91, 0.55]),
        drawables={"candidates3d": {"transforms": transforms, "posteriors": np.array([0.97, 0.03])}},
    )
    layer = Candidate3dLayer(server)
    assert layer.offered(Frame(state=state)) and layer.shows(Frame(state=state))
    layer.update(Frame(state=state))
    first, second = layer._handles["axes_0"], layer._handles["axes_1"]
    np.testing.assert_allclose(first.position, [4.0, -2.0, 1.3])
    x, y, z, w = rotation.as_quat()
    np.testing.assert_allclose(first.wxyz, [w, x, y, z], atol=1e-9)
    assert first.axes_length == pytest.approx(0.5 + 1.5 * 0.97) and second.axes_length == pytest.approx(0.545)
    assert layer._handles["label_0"].text == "1: score 0.91 p 0.97"
    np.testing.assert_allclose(layer._handles["label_1"].position, [30.0, 5.0, 1.0])
    planar = CandidateLayer(server)  # the planar arrows leave a 3D search's candidates to the 6-DoF layer
    planar.update(Frame(state=state))
    assert not planar._handles
    state.drawables["candidates3d"] = {"transforms": np.zeros((0, 4, 4)), "posteriors": np.zeros(0)}
    layer.update(Frame(state=state))
    assert not layer._handles and not layer.shows(Frame(state=state))


def test_each_candidates_scan_is_a_cloud_at_its_pose_in_its_colour_larger_the_likelier(server, calls):
    from app.studio.seed_layers import Candidate3dLayer, CandidateScanLayer

    rotation = Rotation.from_euler("xyz", [0.02, 0.04, -2.0])
    transforms = np.tile(np.eye(4), (3, 1, 1))
    transforms[1, :3, :3], transforms[1, :3, 3] = rotation.as_matrix(), [12.5, -3.25, 0.75]
    transforms[2, :3, 3] = [-40.0, 7.0, 0.0]
    scan = np.random.default_rng(4).uniform(-20.0, 20.0, (700, 3)).astype(np.float32)
    posteriors = np.array([0.1, 0.85, 0.05])
    drawn = {"transforms": transforms, "posteriors": posteriors, "scan": scan}
    frame = Frame(state=EstimatorState(drawables={"candidates3d": drawn}))
    layer = CandidateScanLayer(server)
    assert layer.offered(frame) and layer.shows(frame)
    layer.update(frame)
    assert calls["add_point_cloud"] == 3
    clouds = [layer._handles[f"scan_{i}"] for i in range(3)]
    np.testing.assert_array_equal(clouds[1].points, scan)  # the base-frame scan once; the scene places it
    np.testing.assert_allclose(clouds[1].position, [12.5, -3.25, 0.75])
    x, y, z, w = rotation.as_quat()
    np.testing.assert_allclose(clouds[1].wxyz, [w, x, y, z], atol=1e-9)
    sizes = [c.point_size for c in clouds]
    assert int(np.argmax(sizes)) == 1 and sizes[1] == pytest.approx(0.03 + 0.12 * 0.85)
    axes = Candidate3dLayer(server)
    axes.update(frame)
    for i, cloud in enumerate(clouds):  # a scan's colour is its candidate's axes origin's, a palette entry each
        assert tuple(np.asarray(cloud.colors).reshape(-1, 3)[0]) == drawing.CANDIDATE_PALETTE[i]
        assert tuple(axes._handles[f"axes_{i}"].origin_color) == drawing.CANDIDATE_PALETTE[i]
    assert len(set(drawing.CANDIDATE_PALETTE[:3])) == 3
    assert layer.legend_rows(frame) == ((drawing.CANDIDATE_PALETTE[:3], CandidateScanLayer.LEGEND_TEXT),)
    layer.update(Frame(state=EstimatorState(drawables={"candidates3d": dict(drawn)})))
    assert calls["add_point_cloud"] == 3  # the same scan and hypotheses: nothing resent
    moved = {**drawn, "scan": scan[:100]}
    layer.update(Frame(state=EstimatorState(drawables={"candidates3d": moved})))
    assert calls["add_point_cloud"] == 6 and layer._handles["scan_0"].points.shape == (100, 3)
    without = Frame(
        state=EstimatorState(drawables={"candidates3d": {"transforms": transforms, "posteriors": posteriors}})
    )
    layer.update(without)
    assert not layer._handles and not layer.offered(without) and layer.legend_rows(without) == ()
