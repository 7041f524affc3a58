"""`python launch.py`: where the studio listens, what it prints, and that the cores never load viser."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from sim_fixtures import sim_world  # noqa: F401

import app.studio.server as studio_server
from app.entry import build_parser
from app.studio.server import SAMPLE_LOG, SAMPLE_MAP, SAMPLES, source_from_args
from prism_loc.errors import UserError


def test_defaults_are_the_bundled_sample_on_localhost():
    args = build_parser().parse_args([])
    assert (args.host, args.port, args.backend, args.studio_seed) == ("127.0.0.1", 8080, None, 0)
    source = source_from_args(args)
    assert source.log_path == str(SAMPLE_LOG) and source.map_path == str(SAMPLE_MAP) and source.backend == "laser2d"
    own = source_from_args(build_parser().parse_args(["--log", "drive.mcap", "--seed", "7"]))
    assert own.log_path == "drive.mcap" and own.map_path is None and own.seed == 7  # the log's /map then


def test_the_3d_sample_opens_with_its_backend_and_does_not_mix_with_a_log():
    source = source_from_args(build_parser().parse_args(["--sample", "3d"])) if SAMPLES["3d"][1].exists() else None
    if source is not None:
        assert (source.backend, Path(source.map_path).name, source.params_path) == ("ndt3d", "map.pcd", None)
        fusion = source_from_args(build_parser().parse_args(["--sample", "3d", "--backend", "fusion3d"]))
        assert Path(fusion.params_path).name == "fusion3d.yaml"  # the sample's GNSS datum comes with it
    with pytest.raises(UserError, match=r"--sample opens a bundled world; it cannot be combined with --log"):
        source_from_args(build_parser().parse_args(["--sample", "3d", "--log", "drive.mcap"]))


def test_topics_can_be_named_on_the_command_line():
    args = build_parser().parse_args(["--log", "drive.mcap", "--topic", "scan=/front/scan", "--topic", "odom=/wheel"])
    assert source_from_args(args).topics == {"scan": "/front/scan", "odom": "/wheel"}
    with pytest.raises(UserError, match=r"--topic 'lidar=/x': unknown role lidar; expected one of scan, "):
        source_from_args(build_parser().parse_args(["--topic", "lidar=/x"]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0"])
def test_serve_prints_the_port_it_got_and_says_when_it_listens_on_all_interfaces(host, sim_world, monkeypatch, capsys):  # noqa: F811
    port = _free_port()
    blocker = socket.socket()  # hold the asked port: viser moves to the next one, and we must print that one
    blocker.bind((host, port))
    blocker.listen()
    seen = {}

    def stop_at_once():
        seen["clients_can_connect"] = True
        raise KeyboardInterrupt

    monkeypatch.setattr(studio_server, "wait_until_interrupted", stop_at_once)
    argv = ["--host", host, "--port", str(port), "--log", str(sim_world.log_path), "--map", str(sim_world.map_yaml)]
    try:
        assert studio_server.serve(build_parser().parse_args(argv)) == 0
    finally:
        blocker.close()
    out = capsys.readouterr().out
    printed_port = int(re.search(r"http://[^/\s]+:(\d+)/\?token=", out).group(1))  # our link, the only one printed
    assert printed_port != port and seen["clients_can_connect"]
    assert ("listening on all interfaces" in out) == (host == "0.0.0.0")
    assert f"opening log {sim_world.log_path}" in out


def test_the_cores_never_import_viser_or_the_app():
    code = (
        "import sys, prism_loc.replay.session, prism_loc.backends, prism_loc.maps.load, prism_loc.params;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('viser', 'app')]; print(bad); assert not bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=studio_server.PROJECT_ROOT)
