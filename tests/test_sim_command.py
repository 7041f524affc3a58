"""`python launch.py simulate2d`, and the bundled sample it generated (maps/sample)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from app.commands import simulate2d as command
from prism_loc.errors import UserError
from prism_loc.sim.simulate import simulate2d

SAMPLE = Path(__file__).resolve().parents[1] / "maps" / "sample"


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(argv)


def test_command_writes_the_world_and_a_summary(tmp_path, capsys):
    out = tmp_path / "world"
    args = parse(
        [
            "--out",
            str(out),
            "--seed",
            "3",
            "--duration",
            "4",
            "--layout",
            "twin_rooms",
            "--scan-gap",
            "1:2",
            "--stand-still",
            "1",
        ]
    )
    assert command.run(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["drive.mcap", "map.pgm", "map.yaml"]
    printed = capsys.readouterr()
    assert "twin_rooms world, seed 3" in printed.out
    assert "/scan 20, " in printed.out  # 4 s at 10 Hz = 40 scans, of which 0.0..3.9: 1.0-2.9 s removed
    assert "20 scans removed by the gap" in printed.out
    assert "ray casting" in printed.err  # the progress bars go to stderr


@pytest.mark.parametrize("text", ["20", "a:5", "5:"])
def test_bad_scan_gap_is_a_user_error(tmp_path, text):
    with pytest.raises(UserError, match=f"--scan-gap '{text}': expected START:LEN in seconds"):
        command.run(parse(["--out", str(tmp_path), "--scan-gap", text]))


def test_an_out_path_that_is_a_file_is_a_user_error(tmp_path):
    taken = tmp_path / "taken"
    taken.write_text("not a folder")
    with pytest.raises(UserError, match=r"^--out .*taken: is a file, expected a folder"):
        command.run(parse(["--out", str(taken), "--duration", "2"]))
    with pytest.raises(UserError, match=r"^--out .*taken/world: cannot create the folder"):
        command.run(parse(["--out", str(taken / "world"), "--duration", "2"]))
    assert taken.read_text() == "not a folder"


def test_bundled_sample_is_what_the_readme_command_generates(tmp_path):
    # maps/README.md: python launch.py simulate2d --out maps/sample --seed 0 --duration 60 --layout rooms.
    # The map must match byte for byte; the log is compared by content (the scans), so that a change in
    # the MCAP writer's metadata alone does not call for a new sample.
    if not (SAMPLE / "drive.mcap").is_file():
        pytest.fail(f"{SAMPLE} is missing; generate it with the command in maps/README.md")
    world = simulate2d(tmp_path, seed=0, duration=60.0, layout="rooms")
    for name in ("map.yaml", "map.pgm"):
        assert (SAMPLE / name).read_bytes() == (tmp_path / name).read_bytes(), f"regenerate maps/sample: {name} differs"
    with AnyReader([SAMPLE / "drive.mcap"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        scans = [c for c in reader.connections if c.topic == "/scan"]
        ranges = np.array(
            [reader.deserialize(raw, c.msgtype).ranges for c, _t, raw in reader.messages(connections=scans)]
        )
    assert counts == world.counts
    with AnyReader([world.log_path]) as reader:
        scans = [c for c in reader.connections if c.topic == "/scan"]
        fresh = np.array(
            [reader.deserialize(raw, c.msgtype).ranges for c, _t, raw in reader.messages(connections=scans)]
        )
    np.testing.assert_array_equal(ranges, fresh, err_msg="regenerate maps/sample: the scans differ")
    assert (SAMPLE / "drive.mcap").stat().st_size < 4_000_000  # a few MB at most


def test_command_options_for_real_buildings(tmp_path, capsys):
    out = tmp_path / "world"
    argv = ["--out", str(out), "--duration", "3", "--layout", "corridor", "--boxes", "2", "--people", "2"]
    argv += ["--glass", "0.3", "--wheel-slip", "10", "--odom-noise", "2", "--lidar-rate", "5", "--lidar-beams", "360"]
    assert command.run(parse(argv)) == 0
    printed = capsys.readouterr().out
    assert "corridor world" in printed and "/scan 15, " in printed  # 3 s at 5 Hz
    assert "2 people" in printed and "odometry noise x2" in printed and "lidar 5 Hz, 360 beams" in printed
