"""The studio opens a log of PointCloud2 alone with lidar3d, takes a click's planar seed, and draws what the backend
hands over (the scored scan, the NDT voxels, the 6-DoF pose) through its layers by drawable kind, never its type."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import viser
from polling import wait_until

from app.studio.cloud_layers import ScoredCloudLayer
from app.studio.studio import Source, Studio
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"


@pytest.fixture(scope="module")
def points_log(tmp_path_factory):
    """The sample drive's first 2 s as /points and the lidar mount alone."""
    if not (SAMPLE3D / "drive.mcap").exists():
        pytest.skip("maps/sample3d is missing")
    path = tmp_path_factory.mktemp("studio_points") / "points.mcap"
    with Ros2McapWriter(path) as writer, open_log(SAMPLE3D / "drive.mcap") as reader:
        end = reader.index.start + 2.0
        for message in reader.messages(["/points", "/tf_static"]):
            if message.log_time <= end:
                writer.write(message.topic, message.msg, log_time=message.log_time)
    return path


def test_the_studio_tracks_a_pointcloud2_only_log_from_a_click(points_log):
    server = viser.ViserServer(host="127.0.0.1", port=18470, verbose=False)
    source = Source(log_path=str(points_log), map_path=str(SAMPLE3D / "map.pcd"), backend="lidar3d")
    studio = Studio(server, source).start()
    try:
        studio.open(source).result(60)
        studio.controller.playing = False
        studio.controller.call(lambda s: s.run_until(s.start + 0.55))
        # a click at the drive's start (-2.5, -7) facing +x, as the seed tool posts it: x y yaw
        studio.post_initial_pose(np.array([-2.45, -7.05, 0.02]), np.diag([0.25, 0.25, 0.07])).result(30)
        studio.controller.call(lambda s: s.run_until(s.start + 1.2))
        studio.controller.request_frame()
        frame = wait_until(
            lambda: f if (f := studio.renderer.last_frame) is not None and f.state.initialized else None,
            what="a frame with the tracked pose",
        )
        state = frame.state
        assert state.level == "OK", state.message
        # on the sample's ground at z 0, level, at the drive's start (within 2 cm; the seed was 7 cm off)
        assert np.linalg.norm(state.position - [-2.5, -7.0, 0.0]) < 0.02
        assert {"cloud", "ellipsoids", "ground"} <= set(state.drawables)  # the voxels' layer is off by default
        scan = next(
            layer for layer in studio.layers if isinstance(layer, ScoredCloudLayer) and layer.key == "scored_cloud"
        )
        wait_until(lambda: "points" in scan._handles, what="the scored scan drawn")
        assert frame.seeds and np.allclose(frame.seeds[-1], [-2.45, -7.05, 0.02])
    finally:
        studio.close()
        server.stop()
