"""Nav2 map.yaml reading and writing, checked cell by cell against nav2_map_server's rules."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from prism_loc.errors import UserError
from prism_loc.maps.load import load_map
from prism_loc.maps.nav2_yaml import load_map_yaml, save_map_yaml
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.maps.pcd import PcdCloud, write_pcd

# A 3 x 4 image, row 0 at the top. p = 1 - v / 255:
#   0 -> 1.000   50 -> 0.804  205 -> 0.196  254 -> 0.004
# 255 -> 0.000  128 -> 0.498   89 -> 0.651   90 -> 0.647
# 191 -> 0.251  192 -> 0.247  100 -> 0.608  230 -> 0.098
PIXELS = np.array([[0, 50, 205, 254], [255, 128, 89, 90], [191, 192, 100, 230]], dtype=np.uint8)


def write_pgm(path: Path, pixels: np.ndarray, plain: bool = False) -> Path:
    h, w = pixels.shape
    if plain:
        rows = "\n".join(" ".join(str(v) for v in row) for row in pixels)
        path.write_text(f"P2\n# a comment, as GIMP writes\n{w} {h}\n255\n{rows}\n")
    else:
        path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())
    return path


def write_yaml(folder: Path, image: str = "map.pgm", **fields) -> Path:
    doc = {
        "image": image,
        "resolution": 0.5,
        "origin": "[-1.0, 2.0, 0.0]",
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    doc.update(fields)
    lines = [f"{key}: {value}" for key, value in doc.items() if value is not None]
    path = folder / "map.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def tiny(tmp_path) -> Path:
    write_pgm(tmp_path / "map.pgm", PIXELS)
    return tmp_path


def image_rows(grid: OccupancyGrid) -> np.ndarray:
    """Grid cells in image order (row 0 at the top) for comparing with PIXELS."""
    return grid.data[::-1]


def test_trinary_thresholds_are_inclusive(tiny):
    grid = load_map_yaml(write_yaml(tiny))
    expected = [
        [100, 100, 0, 0],  # p 1.0 and 0.804 >= 0.65; 0.196 and 0.004 <= 0.25
        [0, -1, 100, -1],  # 0.0 free; 0.498 between; 0.651 >= 0.65; 0.647 between
        [-1, 0, -1, 0],  # 0.251 > 0.25; 0.247 free; 0.608 between; 0.098 free
    ]
    np.testing.assert_array_equal(image_rows(grid), expected)
    assert grid.data.dtype == np.int8 and grid.resolution == 0.5


@pytest.mark.parametrize(("occupied", "free", "expected"), [(0.6, 0.25, 100), (0.9, 0.6, 0)])
def test_a_pixel_exactly_on_a_threshold_counts_as_beyond_it(tmp_path, occupied, free, expected):
    # v = 102: p = 1 - 102/255 = 0.6 exactly (float32 0.60000002 = float32(0.6), float64 also equal): current
    # nav2 compares p >= occupied_thresh and p <= free_thresh (the ROS 1 map_server used strict > and <)
    write_pgm(tmp_path / "map.pgm", np.full((1, 1), 102, np.uint8))
    assert load_map_yaml(write_yaml(tmp_path, occupied_thresh=occupied, free_thresh=free)).data[0, 0] == expected


def test_mode_defaults_to_trinary(tiny):
    np.testing.assert_array_equal(
        load_map_yaml(write_yaml(tiny, mode="trinary")).data, load_map_yaml(write_yaml(tiny)).data
    )


def test_scale_mode_interpolates_between_the_thresholds(tiny):
    grid = load_map_yaml(write_yaml(tiny, mode="scale"))
    expected = [
        [100, 100, 0, 0],
        [0, 62, 100, 99],  # (0.498 - 0.25) / 0.4 * 100 = 62.0; (0.647 - 0.25) / 0.4 * 100 = 99.3
        [0, 0, 89, 0],  # (0.251 - 0.25) / 0.4 * 100 = 0.2 -> 0; (0.608 - 0.25) / 0.4 * 100 = 89.5 -> 89 (89.46)
    ]
    np.testing.assert_array_equal(image_rows(grid), expected)


def test_raw_mode_uses_the_value_and_ignores_negate(tiny):
    expected = [[0, 50, -1, -1], [-1, -1, 89, 90], [-1, -1, 100, -1]]  # v itself when 0 <= v <= 100
    np.testing.assert_array_equal(image_rows(load_map_yaml(write_yaml(tiny, mode="raw"))), expected)
    np.testing.assert_array_equal(image_rows(load_map_yaml(write_yaml(tiny, mode="raw", negate=1))), expected)


def test_negate_swaps_black_and_white(tiny):
    grid = load_map_yaml(write_yaml(tiny, negate="true"))  # p = v / 255; negate may be a bool
    expected = [
        [0, 0, 100, 100],  # 0.0, 0.196 free; 0.804, 0.996 occupied
        [100, -1, -1, -1],  # 1.0; 0.502, 0.349, 0.353 between
        [100, 100, -1, 100],  # 0.749, 0.753; 0.392 between; 0.902
    ]
    np.testing.assert_array_equal(image_rows(grid), expected)


@pytest.mark.parametrize(("free_thresh", "expected"), [(0.25, 0), (0.196, -1)])
def test_map_saver_grey_205_follows_free_thresh(tmp_path, free_thresh, expected):
    # p(205) = 50/255 = 0.19608 (0.19607842 in float32): <= 0.25 is free; > 0.196 is unknown
    write_pgm(tmp_path / "map.pgm", np.full((2, 2), 205, np.uint8))
    grid = load_map_yaml(write_yaml(tmp_path, free_thresh=free_thresh))
    assert (grid.data == expected).all()


def test_image_row_zero_is_the_top_of_the_map(tmp_path):
    pixels = np.full((5, 3), 254, np.uint8)
    pixels[0, 1] = 0  # top row, middle column
    grid = load_map_yaml(write_yaml(tmp_path, image=write_pgm(tmp_path / "map.pgm", pixels).name))
    assert grid.height == 5 and grid.width == 3
    assert grid.data[4, 1] == 100 and np.count_nonzero(grid.data == 100) == 1
    # its centre: x = -1 + 1.5 * 0.5 = -0.25, y = 2 + 4.5 * 0.5 = 4.25 (the top edge of the map is at y = 4.5)
    np.testing.assert_allclose(grid.cell_to_world(np.array([4, 1])), [-0.25, 4.25])


def test_origin_places_the_lower_left_cell(tiny):
    grid = load_map_yaml(write_yaml(tiny))
    np.testing.assert_array_equal(grid.origin, [-1.0, 2.0, 0.0])
    np.testing.assert_allclose(grid.cell_to_world(np.array([0, 0])), [-0.75, 2.25])  # origin + half a cell
    # (0.1, 3.4): col floor((0.1 + 1) / 0.5) = 2, row floor((3.4 - 2) / 0.5) = 2
    np.testing.assert_array_equal(grid.world_to_cell(np.array([0.1, 3.4])), [2, 2])
    assert grid.extent == (2.0, 1.5)


def test_p2_p5_and_png_give_the_same_grid(tmp_path):
    p5 = load_map_yaml(write_yaml(tmp_path, image=write_pgm(tmp_path / "a.pgm", PIXELS).name))
    p2 = load_map_yaml(write_yaml(tmp_path, image=write_pgm(tmp_path / "b.pgm", PIXELS, plain=True).name))
    Image.fromarray(PIXELS, mode="L").save(tmp_path / "c.png")
    png = load_map_yaml(write_yaml(tmp_path, image="c.png"))
    np.testing.assert_array_equal(p2.data, p5.data)
    np.testing.assert_array_equal(png.data, p5.data)


def test_absolute_image_path(tmp_path):
    image = write_pgm(tmp_path / "elsewhere.pgm", PIXELS)
    folder = tmp_path / "maps"
    folder.mkdir()
    assert load_map_yaml(write_yaml(folder, image=str(image.resolve()))).data.shape == (3, 4)


def test_colour_is_rec601_luma_and_transparency_is_unknown(tmp_path):
    rgba = np.zeros((1, 4, 4), np.uint8)
    rgba[0, :, 3] = 255
    rgba[0, 0, :3] = (255, 0, 0)  # grey (306 * 255 * 257 >> 10) // 257 = 76: p = 0.702 -> occupied
    rgba[0, 1, :3] = (0, 255, 0)  # grey 149: p = 0.416 -> unknown (a plain average, 85, would be occupied)
    rgba[0, 2, :3] = (0, 0, 255)  # grey 29: p = 0.886 -> occupied
    rgba[0, 3] = (255, 255, 255, 128)  # white but half transparent -> unknown in trinary and scale modes
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "colour.png")
    for mode in ("trinary", "scale"):
        grid = load_map_yaml(write_yaml(tmp_path, image="colour.png", mode=mode))
        np.testing.assert_array_equal(grid.data, [[100, -1 if mode == "trinary" else 41, 100, -1]])
    # scale: green p = 1 - 149/255 = 0.41569 -> (0.41569 - 0.25) / 0.4 * 100 = 41.4 -> 41


def test_save_then_load_gives_back_the_grid(tmp_path):
    rng = np.random.default_rng(3)
    data = rng.choice(np.array([-1, 0, 100], np.int8), size=(37, 53))
    grid = OccupancyGrid(data=data, resolution=0.025, origin=np.array([-12.3456, 7.8125, 0.3]))
    yaml_path = save_map_yaml(grid, tmp_path / "saved.yaml")
    assert yaml_path == tmp_path / "saved.yaml"
    assert (tmp_path / "saved.pgm").read_bytes().startswith(b"P5\n53 37\n255\n")
    text = yaml_path.read_text()
    assert "image: saved.pgm\nmode: trinary\n" in text and "occupied_thresh: 0.65\nfree_thresh: 0.196\n" in text
    back = load_map_yaml(yaml_path)
    np.testing.assert_array_equal(back.data, grid.data)
    np.testing.assert_array_equal(back.origin, grid.origin)
    assert back.resolution == grid.resolution


def test_save_writes_map_saver_grey_levels(tmp_path):
    # map_saver, trinary: cells <= rint(100 * 0.25) = 25 -> 254, >= 65 -> 0, the rest and -1 -> 205
    grid = OccupancyGrid(data=np.array([[-1, 0, 25, 26, 64, 65, 100]]), resolution=1.0, origin=np.zeros(3))
    save_map_yaml(grid, tmp_path / "m.yaml", image_name="m_image.pgm")
    assert (tmp_path / "m_image.pgm").read_bytes()[-7:] == bytes([205, 254, 254, 205, 205, 0, 0])
    np.testing.assert_array_equal(load_map_yaml(tmp_path / "m.yaml").data, [[-1, 0, 0, -1, -1, 100, 100]])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"image": None}, "image: expected the image file name, got None"),
        ({"resolution": None}, "missing field resolution"),
        ({"origin": None}, "origin: expected 3 numbers [x, y, yaw], got None"),
        ({"origin": "[1.0, 2.0]"}, "origin: expected 3 numbers [x, y, yaw], got [1.0, 2.0]"),
        ({"resolution": -0.05}, "resolution: expected a cell size in [0.001, 100] m, got -0.05"),
        ({"occupied_thresh": 1.5}, "occupied_thresh: expected a value in [0, 1], got 1.5"),
        ({"free_thresh": -0.1}, "free_thresh: expected a value in [0, 1], got -0.1"),
        ({"free_thresh": 0.7}, "free_thresh 0.7 must be below occupied_thresh 0.65"),
        ({"mode": "ternary"}, "mode: expected one of trinary, scale, raw, got 'ternary'"),
        ({"negate": None}, "missing field negate"),
        ({"image": "absent.pgm"}, "absent.pgm: image: file not found"),
    ],
)
def test_bad_yaml_fields_are_named(tiny, fields, message):
    path = write_yaml(tiny, **fields)
    with pytest.raises(UserError) as caught:
        load_map_yaml(path)
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)
    if "absent" not in message:
        assert str(path) in str(caught.value)


def test_missing_yaml_and_unreadable_images(tmp_path):
    with pytest.raises(UserError, match=r"nowhere\.yaml: map YAML file not found"):
        load_map_yaml(tmp_path / "nowhere.yaml")
    (tmp_path / "broken.png").write_bytes(b"this is not an image")
    with pytest.raises(UserError, match=r"broken\.png: image: cannot be read"):
        load_map_yaml(write_yaml(tmp_path, image="broken.png"))
    (tmp_path / "short.pgm").write_bytes(b"P5\n4 3\n255\n" + bytes(5))
    with pytest.raises(UserError, match=r"short\.pgm: image: PGM truncated: 5 bytes for 4 x 3 pixels"):
        load_map_yaml(write_yaml(tmp_path, image="short.pgm"))


def test_load_map_dispatches_on_the_suffix(tiny, tmp_path):
    assert isinstance(load_map(write_yaml(tiny)), OccupancyGrid)
    cloud = write_pcd(tmp_path / "cloud.pcd", np.zeros((2, 3), np.float32))
    assert isinstance(load_map(cloud), PcdCloud)
    with pytest.raises(
        UserError, match=r"map\.txt: unknown map kind '\.txt': expected a Nav2 map \.yaml / \.yml or a \.pcd"
    ):
        load_map(tmp_path / "map.txt")


# Pixel histograms of the real maps (0 / 205 / 254 / 255): with free_thresh 0.25 grey 205 counts as free,
# with 0.196 (tb3_sandbox) or 0.1 (warehouse) it is unknown; 0 is always occupied, 254 and 255 always free.
REAL_MAPS = {
    "nav2-maps/depot.yaml": ((307, 604), 179481, 5947, 0),  # 205: 8894 + 254: 170587 free
    "nav2-maps/tb3_sandbox.yaml": ((384, 384), 7903, 870, 138683),  # 205: 138683 unknown
    "nav2-maps/warehouse.yaml": ((1674, 1006), 1422292, 30951, 230801),  # 254: 1318485 + 255: 103807 free
    "olin-mac-turtlebot4/gauntlet.yaml": ((76, 71), 4868, 528, 0),  # 205: 537 + 254: 4331
    "olin-mac-turtlebot4/mac_1st_floor_9_23.yaml": ((1433, 530), 742820, 16670, 0),  # 205: 504109 + 254: 238711
    "olin-mac-turtlebot4/mac_1st_floor_final.yaml": ((1706, 903), 1523647, 16871, 0),  # 205: 1220114 + 303533
}


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_real_maps(shared_data, name):
    shape, free, occupied, unknown = REAL_MAPS[name]
    grid = load_map_yaml(shared_data / name)
    assert grid.data.shape == shape
    assert grid.counts() == {"free": free, "occupied": occupied, "unknown": unknown}


def test_pgm_with_another_maxval_is_scaled_to_8_bits(tmp_path):
    # maxval 15 (P2) and 65535 (P5, 2 bytes big-endian): 15/15 and 65535/65535 are white (254.9... -> 255),
    # 0 is black, 6/15 = 0.4 of white -> v = 102 -> p = 0.6: unknown under 0.65 / 0.25
    (tmp_path / "low.pgm").write_text("P2\n3 1\n15\n0 6 15\n")
    grid = load_map_yaml(write_yaml(tmp_path, image="low.pgm"))
    np.testing.assert_array_equal(grid.data, [[100, -1, 0]])
    wide = np.array([[0, 26214, 65535]], dtype=">u2")  # 26214 / 65535 = 0.4
    (tmp_path / "wide.pgm").write_bytes(b"P5\n3 1\n65535\n" + wide.tobytes())
    np.testing.assert_array_equal(load_map_yaml(write_yaml(tmp_path, image="wide.pgm")).data, [[100, -1, 0]])
