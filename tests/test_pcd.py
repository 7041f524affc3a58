"""PCD reading and writing: the three DATA kinds, LZF, NaN points, real files and the error messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.maps.lzf import lzf_compress, lzf_decompress
from prism_loc.maps.pcd import read_pcd, write_pcd


def sample_cloud(m: int = 200):
    rng = np.random.default_rng(5)
    xyz = rng.normal(scale=10.0, size=(m, 3)).astype(np.float32)
    fields = {
        "intensity": rng.uniform(0, 255, m).astype(np.float32),
        "ring": rng.integers(0, 32, m).astype(np.uint16),
        "label": rng.integers(-5, 5, m).astype(np.int32),
        "time": rng.uniform(0, 0.1, m),  # float64
        "normal": rng.normal(size=(m, 3)).astype(np.float32),  # COUNT 3
    }
    return xyz, fields


@pytest.mark.parametrize("kind", ["ascii", "binary", "binary_compressed"])
def test_round_trip_keeps_every_value_and_dtype(tmp_path, kind):
    xyz, fields = sample_cloud()
    path = write_pcd(tmp_path / f"{kind}.pcd", xyz, fields, data_format=kind)
    cloud = read_pcd(path)
    assert cloud.data_format == kind and cloud.dropped_nan == 0 and len(cloud) == 200
    np.testing.assert_array_equal(cloud.xyz, xyz)
    assert list(cloud.fields) == ["x", "y", "z", "intensity", "ring", "label", "time", "normal"]
    for name, values in fields.items():
        assert cloud.fields[name].dtype == values.dtype, name
        np.testing.assert_array_equal(cloud.fields[name], values, err_msg=name)
    assert cloud.fields["normal"].shape == (200, 3)
    header = path.read_bytes().split(b"DATA")[0].decode()
    assert "SIZE 4 4 4 4 2 4 8 4\nTYPE F F F F U I F F\nCOUNT 1 1 1 1 1 1 1 3\n" in header


def test_nan_points_are_dropped_and_counted(tmp_path):
    xyz, fields = sample_cloud(10)
    xyz[[2, 7], 1] = np.nan
    xyz[4, 0] = np.inf
    cloud = read_pcd(write_pcd(tmp_path / "nan.pcd", xyz, fields))
    assert cloud.dropped_nan == 3 and len(cloud) == 7
    keep = [0, 1, 3, 5, 6, 8, 9]
    np.testing.assert_array_equal(cloud.xyz, xyz[keep])
    np.testing.assert_array_equal(cloud.fields["ring"], fields["ring"][keep])


def test_bounds(tmp_path):
    xyz = np.array([[1, -2, 3], [-4, 5, 0.5], [0, 0, -6]], np.float32)
    low, high = read_pcd(write_pcd(tmp_path / "b.pcd", xyz, data_format="ascii")).bounds
    np.testing.assert_array_equal(low, [-4, -2, -6])
    np.testing.assert_array_equal(high, [1, 5, 3])


def test_lzf_decodes_a_hand_built_stream():
    # 0x02: 3 literal bytes "abc"; 0x80 0x02: length code 4 -> 6 bytes, offset 2 -> from 3 bytes back,
    # overlapping its own output: "abc" + "abcabc"
    assert lzf_decompress(b"\x02abc\x80\x02", 9) == b"abcabcabc"
    # 0xE0 0x05 0x00: length code 7 + 5 = 12 -> 14 bytes of the last byte repeated
    assert lzf_decompress(b"\x00z\xe0\x05\x00", 15) == b"z" * 15
    with pytest.raises(ValueError, match="expands to 9 bytes, header says 10"):
        lzf_decompress(b"\x02abc\x80\x02", 10)
    with pytest.raises(ValueError, match="back reference outside the output"):
        lzf_decompress(b"\x02abc\x80\x09", 9)


def test_lzf_round_trip_and_compression():
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()
    repetitive = b"0123456789" * 1000 + noise[:300] + b"\x00" * 2000
    for data in (b"", b"x", noise, repetitive):
        assert lzf_decompress(lzf_compress(data), len(data)) == data
    assert len(lzf_compress(repetitive)) < len(repetitive) / 20


def write_header(path: Path, kind: str, points: int, fields: str = "x y z", body: bytes = b"") -> Path:
    n = len(fields.split())
    header = (
        f"VERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * n)}\nTYPE {' '.join(['F'] * n)}\n"
        f"COUNT {' '.join(['1'] * n)}\nWIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA {kind}\n"
    )
    path.write_bytes(header.encode() + body)
    return path


def test_errors_name_the_file(tmp_path):
    cases = [
        (
            write_header(tmp_path / "a.pcd", "binary", 10, body=bytes(100)),
            "DATA binary truncated: 100 bytes, expected 10 points x 12 bytes",
        ),
        (
            write_header(tmp_path / "b.pcd", "ascii", 3, body=b"1 2 3\n4 5 6\n"),
            "DATA ascii truncated: 6 values, expected 3 points x 3",
        ),
        (
            write_header(tmp_path / "c.pcd", "binary_scaled", 1),
            "DATA 'binary_scaled': expected one of ascii, binary, binary_compressed",
        ),
        (
            write_header(tmp_path / "d.pcd", "ascii", 1, "x y intensity", b"1 2 3\n"),
            "FIELDS x y intensity: expected scalar fields x, y and z",
        ),
        (
            write_header(tmp_path / "e.pcd", "binary_compressed", 2, body=b"\x05\x00\x00\x00\x18\x00\x00\x00ab"),
            "DATA binary_compressed truncated: 2 of 5 compressed bytes",
        ),
        (tmp_path / "missing.pcd", "PCD file not found"),
    ]
    for path, message in cases:
        with pytest.raises(UserError) as caught:
            read_pcd(path)
        assert str(caught.value) == f"{path}: {message}"


def test_truncated_compressed_file(tmp_path):
    xyz, _ = sample_cloud(500)
    blob = write_pcd(tmp_path / "full.pcd", xyz, data_format="binary_compressed").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(blob[:-100])
    with pytest.raises(UserError, match=r"cut\.pcd: DATA binary_compressed truncated"):
        read_pcd(tmp_path / "cut.pcd")


REAL_FILES = {
    "hdl-501-map/hdl_501_filtered_map.pcd": (62863, "binary", ["x", "y", "z", "intensity"]),
    "ndt-omp-scans/251370668.pcd": (69088, "binary", ["x", "y", "z", "intensity"]),
    "ndt-omp-scans/251371071.pcd": (69792, "binary", ["x", "y", "z", "intensity"]),
    "pcl-room-scans/room_scan1.pcd": (112586, "binary_compressed", ["x", "y", "z"]),
    "pcl-room-scans/room_scan2.pcd": (112624, "binary_compressed", ["x", "y", "z"]),
}


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_real_files(shared_data, name):
    points, kind, fields = REAL_FILES[name]
    cloud = read_pcd(shared_data / name)
    assert (len(cloud), cloud.data_format, list(cloud.fields), cloud.dropped_nan) == (points, kind, fields, 0)
    assert np.isfinite(cloud.xyz).all()


def test_real_map_bounds(shared_data):
    low, high = read_pcd(shared_data / "hdl-501-map/hdl_501_filtered_map.pcd").bounds
    np.testing.assert_allclose(low, [-36.535027, -25.44653, -6.546379], rtol=0, atol=1e-5)
    np.testing.assert_allclose(high, [20.064976, 24.053473, 12.203621], rtol=0, atol=1e-5)


def test_lzf_agrees_with_open3d_on_pcl_room_scan(shared_data):
    o3d = pytest.importorskip("open3d")
    path = shared_data / "pcl-room-scans/room_scan1.pcd"
    reference = np.asarray(o3d.io.read_point_cloud(str(path)).points).astype(np.float32)
    np.testing.assert_array_equal(read_pcd(path).xyz, reference)


def test_organized_ascii_cloud_with_nan_points(tmp_path):
    # a 2 x 2 organized cloud as PCL writes it for a depth camera: one point without a return
    body = b"1 2 3\nnan nan nan\n4 5 6\n7 8 9\n"
    cloud = read_pcd(write_header(tmp_path / "o.pcd", "ascii", 4, body=body))
    assert (len(cloud), cloud.dropped_nan) == (3, 1)
    np.testing.assert_array_equal(cloud.xyz, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    text = (tmp_path / "o.pcd").read_text().replace("WIDTH 4\nHEIGHT 1", "WIDTH 2\nHEIGHT 2")
    (tmp_path / "o.pcd").write_text(text)
    assert len(read_pcd(tmp_path / "o.pcd")) == 3
    (tmp_path / "o.pcd").write_text(text.replace("HEIGHT 2", "HEIGHT 3"))
    with pytest.raises(UserError, match=r"o\.pcd: POINTS 4 is not WIDTH x HEIGHT = 2 x 3"):
        read_pcd(tmp_path / "o.pcd")
