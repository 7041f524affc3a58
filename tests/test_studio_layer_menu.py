"""The Layers folder and the legend offer what the open backend draws, judged from the frames it returns.

laser2d's frame comes from a real Session on the bundled sample; the 3D frames carry the drawables ndt3d and fusion3d
document in `EstimatorState.drawables` (a real 3D replay costs minutes of numba compilation on a loaded machine, and
tests/test_studio_3d_layers.py and the browser tests draw the real ones).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from app.studio.capture import FixedReplay, backend_capabilities, capture_frame
from app.studio.frame import Frame
from app.studio.layer_menu import LayerOffer, legend_html, legend_markdown, legend_rows
from app.studio.registry import LAYERS
from prism_loc.backend import EstimatorState

SAMPLE = Path(__file__).resolve().parents[1] / "maps" / "sample"
PLANAR = {"map", "grid", "likelihood", "particles", "scan", "candidates"}
CLOUD = {
    "map_cloud",
    "ellipsoids",
    "scored_cloud",
    "markers",
    "pose3d",
    "pose_covariance",
    "trajectory3d",
    "projection",
    "candidate_scans",
}
GHOSTS = {"ab/particles", "ab/estimate", "ab/trajectories"}


def offer() -> LayerOffer:
    return LayerOffer([cls(SimpleNamespace(scene=None)) for cls in LAYERS])  # `offered` never touches the scene


def keys(layers) -> set[str]:
    return {layer.key for layer in layers}


@pytest.fixture(scope="module")
def laser2d_frame() -> Frame:
    from prism_loc.replay.open_session import open_session

    if not (SAMPLE / "drive.mcap").exists():
        pytest.skip(f"{SAMPLE} not found")
    session = open_session(str(SAMPLE / "drive.mcap"), map_path=str(SAMPLE / "map.yaml"), backend="laser2d")
    session.run_until(session.start + 2.0)  # past the log's /initialpose and the first updates
    return capture_frame(session, FixedReplay())


def cloud_frame(backend: str, **drawables) -> Frame:
    """A 3D backend's frame: its map cloud, a full pose with its covariance, and `drawables`."""
    state = EstimatorState(
        pose=np.zeros(3),
        covariance=np.eye(3),
        position=np.zeros(3),
        orientation=np.array([0.0, 0.0, 0.0, 1.0]),
        pose_covariance=np.eye(6),
        drawables=drawables,
    )
    if backend == "ndt3d":
        state.particles, state.weights = np.zeros((5, 3)), np.full(5, 0.2)
    history = {"t": np.arange(2.0), "x": np.zeros(2), "y": np.zeros(2), "yaw": np.zeros(2), "z": np.ones(2)}
    frame = Frame(map_cloud=np.zeros((10, 3), np.float32), state=state, history=history)
    frame.estimate_path = np.zeros((2, 4))
    frame.capabilities = backend_capabilities(backend)
    return frame


def test_laser2d_offers_the_planar_layers_and_no_cloud_layer(laser2d_frame):
    offered = keys(offer().update(laser2d_frame))
    assert PLANAR <= offered, PLANAR - offered
    assert not offered & (CLOUD | GHOSTS), offered & (CLOUD | GHOSTS)
    assert {"trajectories", "estimate", "seeds"} <= offered  # every backend has an estimate and takes a seed


def test_ndt3d_offers_its_cloud_voxels_and_particles_and_no_occupancy_layer():
    cloud = {"points": np.zeros((4, 3)), "values": np.ones(4)}
    voxels = {"means": np.zeros((2, 3)), "covariances": np.tile(np.eye(3), (2, 1, 1)), "values": np.ones(2)}
    offered = keys(offer().update(cloud_frame("ndt3d", cloud=cloud, ellipsoids=voxels)))
    assert {"map_cloud", "ellipsoids", "scored_cloud", "particles", "pose3d", "trajectory3d"} <= offered
    # no grid, no GNSS markers; its global localization's candidates are 6-DoF ones, not the planar arrows
    assert not offered & {"map", "grid", "likelihood", "markers", "candidates", "scan"}
    assert "candidates3d" in offered


def test_the_search_projection_is_offered_and_explained_only_once_the_backend_hands_it_over():
    idle = cloud_frame("ndt3d")
    menu = offer()
    assert "projection" not in keys(menu.update(idle))  # global localization declared, no grid built yet
    grid = {"origin": np.zeros(2), "resolution": 0.2, "occupancy": np.zeros((3, 4), np.int8), "band": np.ones(2)}
    searching = cloud_frame("ndt3d", projection=grid)
    legend = legend_markdown(legend_rows(menu.update(searching), searching))
    assert "projection" in keys(menu.offered)
    assert "search projection: structure in its height band, on the ground" in legend
    assert "rgb(235,110,20)" in legend  # drawing.PROJECTION_RGB
    assert "ground a candidate may stand on" not in legend  # not drawn: it hid the map's height colours
    assert "projection" in keys(menu.update(idle))  # offered once, kept for the session (sticky)
    assert "search projection" not in legend_markdown(legend_rows(menu.offered, idle))  # nothing drawn: no row


def test_the_candidates_scans_are_offered_and_explained_only_once_the_backend_hands_a_scan_over():
    menu = offer()
    candidates = {"transforms": np.tile(np.eye(4), (2, 1, 1)), "posteriors": np.array([0.7, 0.3])}
    axes_only = cloud_frame("ndt3d", candidates3d=candidates)
    assert "candidate_scans" not in keys(menu.update(axes_only))  # candidates, but no scan handed over
    searching = cloud_frame("ndt3d", candidates3d={**candidates, "scan": np.ones((50, 3), np.float32)})
    legend = legend_markdown(legend_rows(menu.update(searching), searching))
    assert "candidate_scans" in keys(menu.offered)
    assert "candidate scans by rank" in legend
    assert "rgb(230,25,75)" in legend and "rgb(60,180,75)" in legend  # the palette's first two, one per candidate
    assert "rgb(0,130,200)" not in legend  # no third candidate, no third swatch


def test_fusion3d_offers_its_fixes_and_no_particles():
    markers = {"points": np.zeros((3, 3)), "values": np.array([1.0, 0.0, 1.0])}
    offered = keys(offer().update(cloud_frame("fusion3d", markers=markers, track={"points": np.zeros((3, 3))})))
    assert {"map_cloud", "markers", "pose3d"} <= offered
    assert not offered & {"particles", "map", "candidates", "ellipsoids"}  # an ESKF: no particles, no voxels yet


def test_b_layers_come_and_go_with_a_b_and_a_layer_once_offered_stays(laser2d_frame):
    menu = offer()
    with_b = Frame(**{**laser2d_frame.__dict__, "b": laser2d_frame})
    assert GHOSTS <= keys(menu.update(with_b))
    assert not GHOSTS & keys(menu.update(laser2d_frame))  # B cleared: its layers leave the folder
    empty = Frame(capabilities=laser2d_frame.capabilities)  # e.g. the frame of a seek back to before the first scan
    assert PLANAR <= keys(menu.update(empty))  # what was offered stays for the session
    menu.reset()  # another data set opened
    assert not {"map", "scan"} & keys(menu.update(empty))


def test_the_legend_lists_the_offered_layers_colours_only(laser2d_frame):
    planar = legend_markdown(legend_rows(offer().update(laser2d_frame), laser2d_frame))
    for text in (
        "free",
        "occupied",
        "unknown",
        "estimate path",
        "odometry",
        "2-sigma position",
        "scan at the estimate",
    ):
        assert text in planar, text
    assert "rgb(0,175,230)" in planar  # the scan's own colour constant, robot_layers.SCAN_RGB
    assert "map cloud" not in planar and "NDT voxels" not in planar and "GNSS" not in planar
    markers = {"points": np.zeros((1, 3)), "values": np.ones(1)}
    fusion3d = cloud_frame("fusion3d", markers=markers)
    fusion = legend_markdown(legend_rows(offer().update(fusion3d), fusion3d))
    assert "map cloud by height" in fusion and "GNSS fix fused" in fusion and "occupied" not in fusion
    assert fusion.count("robot axes") == 1  # the planar frame and the 6-DoF axes mean the same: one row
    # a recording's legend: a gradient swatch for a ramp, a plain one for a colour
    page = legend_html(legend_rows(offer().update(fusion3d), fusion3d))
    assert (
        "linear-gradient(90deg,rgb(162,128,170)," in page
    )  # MAP_HEIGHT_STOPS[0]: viridis (68, 1, 84) halfway to white, rounded
    assert 'style="background:rgb(26,170,65)"></span>GNSS fix fused' in page


def test_before_any_pose_the_raw_scan_is_drawn_at_the_odometry_pose_and_fits_the_walls_there():
    from prism_loc.geometry import compose, inverse, transform_points
    from prism_loc.replay.open_session import open_session

    if not (SAMPLE / "drive.mcap").exists():
        pytest.skip(f"{SAMPLE} not found")
    session = open_session(str(SAMPLE / "drive.mcap"), map_path=str(SAMPLE / "map.yaml"), backend="laser2d")
    session.run_until(session.start + 0.3)  # scans, and the log's /initialpose not yet
    frame = capture_frame(session, FixedReplay())
    assert not frame.state.initialized and frame.state.scan_points is None
    raw = frame.state.drawables["raw_scan"]["points"]
    assert raw.shape[1] == 2 and len(raw) > 100  # every valid beam, not max_beams
    offered = offer().update(frame)
    legend = legend_markdown(legend_rows(offered, frame))
    assert "scan" in keys(offered) and "click where it fits" in legend
    # only what is on screen: no estimate, particles or scan-at-the-estimate yet; the likelihood field is off
    assert not any(text in legend for text in ("2-sigma", "particles", "scan at the estimate", "likelihood")), legend
    # Placed with the true map -> odom (the reference at the scan (-) odometry), the endpoints land on the walls:
    # the points are where the robot sees walls relative to its odometry pose, which is what the user matches.
    t = float(frame.state.diagnostics["last_scan_stamp"])
    reference = session.reference_path()
    truth = np.array([np.interp(t, reference[:, 0], reference[:, k]) for k in (1, 2, 3)])
    map_to_odom = compose(truth, inverse(session.odom_at(t)))
    on_map = transform_points(map_to_odom, raw)
    grid = session.grid
    cells = np.floor((on_map - grid.origin[:2]) / grid.resolution).astype(int)
    near_wall = [
        np.any(grid.data[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] > 50)
        for c, r in cells
        if 0 <= r < grid.data.shape[0] and 0 <= c < grid.data.shape[1]
    ]
    # within 2 cells (10 cm) of an occupied cell: the simulated lidar's returns are on walls, up to its noise and
    # the reference interpolated between 10 Hz poses; measured 0.976
    assert np.mean(near_wall) > 0.9, np.mean(near_wall)
