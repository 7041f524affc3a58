"""Issue 8: bad map, cloud and parameter files are one UserError line each, refused quickly and before any
large allocation. Cases found by fuzzing (tests/test_file_fuzz.py); the minimised files are in tests/corpus/."""

from __future__ import annotations

import os
import struct
import time
import tracemalloc
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.commands.info import describe
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.laser2d.localizer import Laser2dLocalizer
from prism_loc.laser2d.params import Laser2dParams, load_laser2d_params
from prism_loc.maps.grid_message import grid_from_message, message_from_grid
from prism_loc.maps.load import load_map, load_occupancy_grid
from prism_loc.maps.map_image import DEFAULT_MAX_MAP_CELLS, read_map_image
from prism_loc.maps.nav2_yaml import load_map_yaml, occupancy_from_pixels
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.maps.pcd import MAX_CLOUD_POINTS, read_pcd, write_pcd
from prism_loc.replay.params_files import backend_params
from prism_loc.yaml_safe import MAX_YAML_BYTES, MAX_YAML_DEPTH, load_yaml_bytes

CORPUS = Path(__file__).parent / "corpus" / "files"


def refused(call, *args, **kwargs) -> str:
    with pytest.raises(UserError) as caught:
        call(*args, **kwargs)
    message = str(caught.value)
    assert "\n" not in message
    return message


def map_yaml(folder: Path, image: str, mode: str = "trinary", negate: int = 0) -> Path:
    path = folder / "map.yaml"
    path.write_text(
        f"image: {image}\nmode: {mode}\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: {negate}\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.25\n"
    )
    return path


def pcd_header(fields="x y z", size="4 4 4", kind="F F F", count="1 1 1", width="1", points=None, data="binary"):
    points = width if points is None else points
    return (
        f"VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {kind}\nCOUNT {count}\nWIDTH {width}\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    ).encode()


# ---------------------------------------------------------------------------------------------------------
# PCD headers


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (
            pcd_header(size="4 4 1", kind="F F F"),
            "field z: TYPE F SIZE 1 is not a PCD type (F 4 / 8, I or U 1 / 2 / 4 / 8)",
        ),
        (pcd_header(count="1 1 0"), "field z: COUNT 0: expected a count of at least 1"),
        (pcd_header(width="-3", points="-3"), "WIDTH -3: expected a count of points >= 0"),
        (pcd_header(width="2", points="-2"), "POINTS -2: expected a count of points >= 0"),
        (
            pcd_header().replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 zero 1 0 0 0"),
            "VIEWPOINT 0 0 zero 1 0 0 0: expected 7 numbers tx ty tz qw qx qy qz",
        ),
        (pcd_header().replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 0"), "VIEWPOINT 0 0 0: expected 7 numbers"),
        (
            pcd_header(size="4 4"),
            "FIELDS, SIZE, TYPE and COUNT must have one entry per field (3); got 2 SIZE, 3 TYPE, 3 COUNT",
        ),
        (
            pcd_header(count="1 1 1 1"),
            "FIELDS, SIZE, TYPE and COUNT must have one entry per field (3); got 3 SIZE, 3 TYPE, 4 COUNT",
        ),
        (pcd_header(count="1 1 99999999999"), "field z: COUNT 99999999999: expected a count of at least 1"),
        (
            pcd_header(width=str(MAX_CLOUD_POINTS + 1)),
            f"POINTS {MAX_CLOUD_POINTS + 1}: more than the cloud limit of {MAX_CLOUD_POINTS} points",
        ),
        (pcd_header(count="1 1 60000", kind="F F F"), "SIZE x COUNT: a point of more than 65536 bytes"),
    ],
)
def test_bad_pcd_headers_are_named(tmp_path, header, message):
    path = tmp_path / "bad.pcd"
    path.write_bytes(header + bytes(12))
    assert refused(read_pcd, path).startswith(f"{path}: {message}")


def test_compressed_file_claiming_4_gb_is_refused_before_allocating(tmp_path):
    # 1 field of 4 bytes x 1e9 points (within a raised limit) = 4e9 bytes claimed by 159 bytes of LZF.
    header = pcd_header(fields="x y z", width="333333333", data="binary_compressed")
    path = tmp_path / "bomb.pcd"
    path.write_bytes(header + struct.pack("<II", 160, 333333333 * 12) + bytes(160))
    assert len(path.read_bytes()) < 400
    tracemalloc.start()
    try:
        message = refused(read_pcd, path, max_points=10**9)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert message == (
        f"{path}: DATA binary_compressed: 160 compressed bytes cannot expand to the 3999999996 bytes of 333333333 "
        "points (LZF expands at most 88 times)"
    )
    assert peak < 5_000_000  # the header is read in 1 MiB; nothing near the claimed size
    # With the default limit the point count alone refuses it.
    assert "more than the cloud limit of 50000000 points" in refused(read_pcd, path)


def test_compressed_size_word_larger_than_the_file(tmp_path):
    path = tmp_path / "big.pcd"
    path.write_bytes(pcd_header(width="2", data="binary_compressed") + struct.pack("<II", 0xFFFFFFF0, 24) + b"ab")
    tracemalloc.start()
    try:
        message = refused(read_pcd, path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert message == f"{path}: DATA binary_compressed truncated: 2 of 4294967280 compressed bytes"
    assert peak < 5_000_000  # read(n) would allocate the 4 GB first: the read is bounded by the file size


@pytest.mark.parametrize(
    ("data", "body", "message"),
    [
        ("binary", bytes(20), "DATA binary truncated: 20 bytes, expected 2 points x 12 bytes"),
        ("ascii", b"1 2 3\n4 5\n", "DATA ascii truncated: 5 values, expected 2 points x 3"),
        ("ascii", b"1 2 3\n4 5 6\n7\n", "DATA ascii has extra values: 7 values, expected 2 points x 3"),
        ("ascii", b"1 2 3\n4 5 six\n", "field z: a value is not a number of TYPE F"),
    ],
)
def test_short_data_is_named(tmp_path, data, body, message):
    path = tmp_path / "short.pcd"
    path.write_bytes(pcd_header(width="2", data=data) + body)
    assert refused(read_pcd, path) == f"{path}: {message}"


def test_ascii_claiming_many_points_is_counted_not_split(tmp_path):
    path = tmp_path / "claim.pcd"
    path.write_bytes(pcd_header(width="40000000", data="ascii") + b"1 2 3\n")
    tracemalloc.start()
    try:
        message = refused(read_pcd, path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert message == f"{path}: DATA ascii truncated: 3 values, expected 40000000 points x 3"
    assert peak < 5_000_000  # 40 M points x 12 bytes were not allocated


def test_ascii_integer_out_of_range_is_named(tmp_path):
    path = tmp_path / "range.pcd"
    header = pcd_header(fields="x y z i", size="4 4 4 1", kind="F F F U", count="1 1 1 1")
    path.write_bytes(header.replace(b"DATA binary", b"DATA ascii") + b"1 2 3 300\n")
    assert refused(read_pcd, path) == f"{path}: field i: 300 does not fit TYPE U SIZE 1"


@pytest.mark.parametrize("kind", ["ascii", "binary", "binary_compressed"])
def test_round_trip_unchanged_and_memory_per_point(tmp_path, kind):
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(200_000 if kind == "binary" else 2000, 3)).astype(np.float32)
    path = write_pcd(tmp_path / "c.pcd", xyz, data_format=kind)
    tracemalloc.start()
    try:
        cloud = read_pcd(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(cloud.xyz, xyz)
    if kind == "binary":
        # file bytes 12 + field copies 12 + xyz 12 + finite mask 4 = 40 bytes a point, the figure in read_pcd
        assert peak / len(xyz) < 44, peak / len(xyz)


# ---------------------------------------------------------------------------------------------------------
# YAML


BOMB = b"a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + b"".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, "
    f"*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n".encode()
    for i in range(8)
)


def test_alias_bomb_is_refused_fast_through_the_studio_path(tmp_path):
    assert len(BOMB) < 1100  # 9^9 = 387 M strings once expanded
    path = tmp_path / "params.yaml"
    path.write_bytes(b"amcl:\n  ros__parameters:\n" + b"".join(b"    " + line + b"\n" for line in BOMB.splitlines()))
    started = time.perf_counter()
    message = refused(P.load_yaml, Laser2dParams, path, backend="laser2d", nav2_node="amcl")
    elapsed = time.perf_counter() - started
    assert message == (
        f"{path}: line 4: YAML aliases (*name) are not accepted in map and parameter files (ROS 2 refuses them "
        "too); write the value out"
    )
    assert elapsed < 5.0, elapsed  # a guard against a hang; measured about 2 ms
    map_path = tmp_path / "map.yaml"
    map_path.write_bytes(b"image: m.pgm\n" + BOMB + b"origin: *i\n")
    assert "YAML aliases (*name) are not accepted" in refused(load_map_yaml, map_path)


def test_anchors_without_aliases_still_load(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("backend: laser2d\nparams: &p\n  max_particles: 3000\n")
    assert load_laser2d_params(path).max_particles == 3000


@pytest.mark.parametrize(
    ("blob", "message"),
    [
        (b"a: 1\nb: caf\xe9\n", "not UTF-8 text: byte 11 is 0xe9"),
        (b"[" * 5000 + b"]" * 5000, f"line 1: nested deeper than {MAX_YAML_DEPTH} levels"),
        (b"a:\n" + b"".join(b"  " * i + b"b:\n" for i in range(1, 100)), "nested deeper than 64 levels"),
        (b"a: 2001-13-01\n", "not valid YAML (a value cannot be converted: month must be in 1..12)"),
        (
            b"a: \x07\n",
            "not valid YAML (ReaderError: character #x0007 at position 3: special characters are not allowed)",
        ),
        (b"? [1]\n: 2\n", "not valid YAML (ConstructorError: found unhashable key at line 1, column 3)"),
        (b"a: !!python/name:os.system x\n", "could not determine a constructor for the tag"),
        (b"a: 1\n" * (MAX_YAML_BYTES // 5 + 1), f"larger than {MAX_YAML_BYTES} bytes"),
    ],
    ids=["latin1", "deep-flow", "deep-block", "timestamp", "control", "unhashable", "python-tag", "too-big"],
)
def test_bad_yaml_is_one_line(tmp_path, blob, message):
    path = tmp_path / "f.yaml"
    path.write_bytes(blob)
    for load in (
        lambda: load_map_yaml(path),
        lambda: P.load_yaml(Laser2dParams, path, backend="laser2d"),
    ):
        got = refused(load)
        assert got.startswith(f"{path}: ") and message in got, got


def test_huge_integers_and_many_unknown_keys_are_named_briefly(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("max_particles: " + "9" * 400 + "\n")
    assert (
        refused(load_laser2d_params, path) == f"{path}: max_particles: expected an integer, got {'9' * 18}...{'9' * 19}"
    )
    path.write_text("".join(f"k{i}: 1\n" for i in range(5000)))
    message = refused(load_laser2d_params, path)
    assert message.startswith(f"{path}: unknown parameter(s) k0, k1, k10, k100") and message.endswith(
        " and 4990 more for Laser2dParams"
    )
    path.write_text('"a\\nb": 1\n')
    assert refused(load_laser2d_params, path) == f"{path}: unknown parameter(s) 'a\\nb' for Laser2dParams"
    yaml_path = tmp_path / "m.yaml"
    yaml_path.write_text("image: m.pgm\nresolution: 1" + "0" * 400 + "\n")
    assert f"resolution: expected a number, got 1{'0' * 17}...{'0' * 19}" in refused(load_map_yaml, yaml_path)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("9" * 5000, "not valid YAML (a value cannot be converted: Exceeds the limit (4300 digits) for integer"),
        ("[" * 10_000 + "]" * 10_000, f"line 1: nested deeper than {MAX_YAML_DEPTH} levels"),
        ("&a [1, *a]", "line 1: YAML aliases (*name) are not accepted in map and parameter files"),
    ],
    ids=["5000-digits", "10000-deep", "alias"],
)
def test_set_reads_values_with_the_checked_loader(value, message):
    # --set used plain yaml.safe_load: ValueError and RecursionError tracebacks, and aliases accepted (issue 20)
    for key in ("max_particles", "alpha1"):
        got = refused(backend_params, "laser2d", None, [f"{key}={value}"])
        assert got.startswith(f"--set {key}: {message}") and "\n" not in got, got
    assert refused(backend_params, "laser2d", None, ["alpha1=[1,"]).endswith("expected a number, got '[1,'")


def test_load_yaml_bytes_names_the_source():
    assert load_yaml_bytes(b"a: [1, 2]\n", "upload") == {"a": [1, 2]}
    assert refused(load_yaml_bytes, b"\xff", "upload") == "upload: not UTF-8 text: byte 0 is 0xff"


# ---------------------------------------------------------------------------------------------------------
# Images


def png_header_only(path: Path, width: int, height: int) -> Path:
    """A PNG whose IHDR claims width x height grey pixels, with a tiny (wrong) IDAT: only the header counts."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")
    )
    return path


def test_decompression_bomb_png_is_refused_from_its_header(tmp_path):
    png_header_only(tmp_path / "bomb.png", 20000, 20000)
    message = refused(load_map_yaml, map_yaml(tmp_path, "bomb.png"))
    assert message == (
        f"{tmp_path / 'bomb.png'}: image: 20000 x 20000 pixels = 400000000 cells, more than the map limit of "
        "100000000 cells (raise it with max_cells / --max-map-cells; reading takes about 2 bytes a cell)"
    )
    png_header_only(tmp_path / "big.png", 12000, 12000)  # 144 M cells: 7.5 GB before, refused now
    assert "144000000 cells, more than the map limit" in refused(load_map, map_yaml(tmp_path, "big.png"))


def test_max_cells_is_an_argument_everywhere(tmp_path):
    Image.fromarray(np.full((30, 40), 254, np.uint8)).save(tmp_path / "m.png")
    yaml_path = map_yaml(tmp_path, "m.png")
    for load in (load_map_yaml, load_map, lambda p, max_cells: load_occupancy_grid(p, "laser2d", max_cells)):
        assert "1200 cells, more than the map limit of 1199 cells" in refused(load, yaml_path, max_cells=1199)
        assert load(yaml_path, max_cells=1200).data.shape == (30, 40)
    (tmp_path / "m.pgm").write_bytes(b"P5\n40 30\n255\n" + bytes(1200))
    assert "1200 cells, more than the map limit of 1000" in refused(load_map_yaml, map_yaml(tmp_path, "m.pgm"), 1000)
    (tmp_path / "p.pgm").write_bytes(b"P2\n40 30\n255\n" + b"0 " * 1200)
    assert "1200 cells, more than the map limit of 1000" in refused(load_map_yaml, map_yaml(tmp_path, "p.pgm"), 1000)
    assert DEFAULT_MAX_MAP_CELLS == 100_000_000


MEMORY_SIDE = 3000  # 9 M cells: large enough that one block of rows (256 k cells) is noise


@pytest.fixture(scope="module")
def big_images(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """m.pgm, m-L.png and m-RGBA.png of the same random grey levels (RGBA: alpha 0 where grey <= 5)."""
    folder = tmp_path_factory.mktemp("big")
    grey = np.random.default_rng(8).integers(0, 256, size=(MEMORY_SIDE, MEMORY_SIDE), dtype=np.uint8)
    (folder / "m.pgm").write_bytes(f"P5\n{MEMORY_SIDE} {MEMORY_SIDE}\n255\n".encode() + grey.tobytes())
    Image.fromarray(grey, "L").save(folder / "m-L.png", compress_level=1)
    alpha = np.where(grey > 5, 255, 0).astype(np.uint8)
    Image.fromarray(np.stack([grey, grey, grey, alpha], axis=-1), "RGBA").save(folder / "m-RGBA.png", compress_level=1)
    return folder, grey


@pytest.mark.parametrize(
    ("image", "mode", "negate"),
    [
        ("m.pgm", mode, negate)
        for mode, negate in [("trinary", 0), ("trinary", 1), ("scale", 0), ("scale", 1), ("raw", 0)]
    ]
    + [("m-L.png", "scale", 1), ("m-RGBA.png", "scale", 0), ("m-RGBA.png", "trinary", 1)],
)
def test_reading_a_9_megacell_map_peaks_under_3_bytes_a_cell(big_images, image, mode, negate):
    folder, grey = big_images
    yaml_path = map_yaml(folder, image, mode, negate)
    tracemalloc.start()
    try:
        grid = load_map_yaml(yaml_path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # PGM: the file's bytes (1 a cell) + the grid (1) + one block of rows; PNG: the grid + a block (Pillow's
    # decoded image, 1 or 4 bytes a cell, is outside tracemalloc). Before: int64 / float copies, ~30 a cell.
    assert peak / grey.size <= 3.0, peak / grey.size
    # The cells of the whole-image computation (nav2's rules, tests/test_nav2_map.py); grey of (g, g, g) is g.
    alpha = np.where(grey > 5, 255, 0).astype(np.uint8) if "RGBA" in image else None
    np.testing.assert_array_equal(grid.data[::-1], occupancy_from_pixels(grey, alpha, mode, bool(negate)))


def test_plain_pgm_is_read_in_chunks_with_the_same_values(tmp_path):
    rng = np.random.default_rng(2)
    values = rng.integers(-5, 300, size=(700, 900))
    text = "\n".join(" ".join(str(v) for v in row) for row in values)
    (tmp_path / "p.pgm").write_bytes(b"P2\n# comment\n900 700\n200\n" + text.encode() + b"\n")
    grey, alpha = read_map_image(tmp_path / "p.pgm")
    expected = np.clip(np.rint(np.clip(values, 0, 200) * (255.0 / 200)), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(grey, expected)
    assert alpha is None


# ---------------------------------------------------------------------------------------------------------
# Paths that are not regular files


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda tmp: tmp / "folder", "is a directory, expected a file"),
        (lambda tmp: Path("/dev/null"), "is not a regular file (a device, pipe or socket)"),
    ],
)
def test_directories_and_devices_are_named(tmp_path, make, expected):
    target = make(tmp_path)
    (tmp_path / "folder").mkdir(exist_ok=True)
    assert refused(read_pcd, target) == f"{target}: PCD file: {expected}"
    assert refused(P.load_yaml, Laser2dParams, target, backend="laser2d") == f"{target}: parameter file: {expected}"
    assert refused(load_map_yaml, target) == f"{target}: map YAML file: {expected}"
    assert refused(load_map_yaml, map_yaml(tmp_path, str(target))) == f"{target}: image: {expected}"
    assert refused(load_map_yaml, tmp_path / "absent.yaml") == f"{tmp_path / 'absent.yaml'}: map YAML file not found"


def test_a_fifo_named_as_a_log_is_refused_not_read(tmp_path):
    # `mkfifo x.mcap; launch.py info x.mcap` blocked forever in open() (issue 20): logs get the check maps get
    fifo = tmp_path / "x.mcap"
    os.mkfifo(fifo)
    assert refused(open_log, fifo) == f"{fifo}: log: is not a regular file (a device, pipe or socket)"
    assert refused(describe, fifo) == f"{fifo}: log: is not a regular file (a device, pipe or socket)"


def test_image_name_with_a_nul_byte(tmp_path):
    path = tmp_path / "map.yaml"
    path.write_text(
        'image: "m\\0.pgm"\nmode: trinary\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n'
        "occupied_thresh: 0.65\nfree_thresh: 0.25\n"
    )
    assert refused(load_map_yaml, path).endswith("image: the path holds a NUL byte")


# ---------------------------------------------------------------------------------------------------------
# Map geometry no robot map has


def _geometry_yaml(folder: Path, resolution: str, origin: str) -> Path:
    Image.fromarray(np.full((20, 30), 254, np.uint8)).save(folder / "m.pgm")
    path = folder / "geometry.yaml"
    path.write_text(
        f"image: m.pgm\nresolution: {resolution}\norigin: {origin}\nnegate: 0\noccupied_thresh: 0.65\n"
        "free_thresh: 0.25\n"
    )
    return path


@pytest.mark.parametrize(
    ("resolution", "origin", "message"),
    [
        ("1e-300", "[0, 0, 0]", "resolution: expected a cell size in [0.001, 100] m, got 1e-300"),
        ("0.0009", "[0, 0, 0]", "resolution: expected a cell size in [0.001, 100] m, got 0.0009"),
        ("1000", "[0, 0, 0]", "resolution: expected a cell size in [0.001, 100] m, got 1000"),
        ("0.05", "[1e300, 0, 0]", "origin: x is 1e+300 m, expected |x| <= 1e+07 m"),
        ("0.05", "[0, -2e7, 0]", "origin: y is -2e+07 m, expected |y| <= 1e+07 m"),
        ("0.05", "[0, 0, 1e10]", "origin: yaw is 1e+10 rad, expected |yaw| <= 12.5664 rad"),
        # 30 x 20 cells of 100 m: 3606 m of diagonal past the origin's 9.9999e6 m
        ("100", "[9999900, 0, 0]", "origin: 30 x 20 cells of 100 m from [9.9999e+06, 0] reach 1e+07 m from 0"),
    ],
)
def test_map_geometry_no_robot_map_has_is_refused(tmp_path, resolution, origin, message):
    # 1e-300 m cells or an origin at 1e300 m were accepted: ERROR state and numpy RuntimeWarnings (issue 20)
    path = _geometry_yaml(tmp_path, resolution, origin)
    assert refused(load_map_yaml, path).startswith(f"{path}: {message}")


def test_the_edges_of_the_map_bounds_load_and_localize_without_runtime_warnings(tmp_path):
    for resolution, origin in (("0.001", "[-9999990, 9999990, -12.5]"), ("100", "[0, 0, 0]")):
        grid = load_map_yaml(_geometry_yaml(tmp_path, resolution, origin))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a RuntimeWarning here would reach the user's terminal
            localizer = Laser2dLocalizer(Laser2dParams(), grid, seed=0)
            pose = np.append(grid.cell_to_world(np.array([10, 15])), 0.0)  # the middle of the map
            localizer.set_initial_pose(0.0, pose, np.diag([0.1, 0.1, 0.05]))
            assert np.all(np.isfinite(localizer.state().pose))


def test_a_map_message_of_impossible_geometry_is_refused_naming_the_topic():
    msg = message_from_grid(OccupancyGrid(np.zeros((2, 2), np.int8), 0.05, np.zeros(3)), stamp=1.0)
    assert grid_from_message(msg, "/map").resolution == 0.05
    msg.resolution = 1e-300
    assert refused(grid_from_message, msg, "/map") == (
        "/map: OccupancyGrid resolution: expected a cell size in [0.001, 100] m, got 1e-300"
    )


# ---------------------------------------------------------------------------------------------------------
# The regression corpus: minimised fuzz finds, each with its exact message ({dir} is the corpus folder)


def corpus_cases() -> list[tuple[str, str]]:
    lines = (CORPUS / "expected.txt").read_text().splitlines()
    return [tuple(line.split(" | ", 1)) for line in lines if line and not line.startswith("#")]


@pytest.mark.parametrize(("name", "message"), corpus_cases())
def test_corpus_file_gives_its_message(name, message):
    path = CORPUS / name
    if path.suffix == ".pcd":
        got = refused(read_pcd, path)
    elif name.startswith("params"):
        got = refused(P.load_yaml, Laser2dParams, path, backend="laser2d", nav2_node="amcl")
    else:
        got = refused(load_map_yaml, path)
    assert got == message.replace("{dir}", str(CORPUS))
