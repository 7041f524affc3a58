"""Property-based fuzzing of the file loaders (issue 8): whatever the bytes, a loader returns its object or
raises one `UserError` line; nothing else escapes, nothing hangs. Derandomized (the same examples every run),
no example database. Finds are minimised into tests/corpus/files/ with their exact messages."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.laser2d.params import NAV2_IGNORED_KEYS, Laser2dParams
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.maps.pcd import PcdCloud, read_pcd, write_pcd

FUZZ = settings(
    max_examples=600,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FEWER = settings(FUZZ, max_examples=300)  # the YAML cases are slower each (pure-Python PyYAML)
SMALL_LIMIT = 10_000  # cells / points: a mutated size word beyond this is refused, not read


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory(prefix="prism-fuzz-") as name:
        yield Path(name)


def loads_or_refuses(call, expected_type):
    try:
        result = call()
    except UserError as exc:
        assert str(exc) and "\n" not in str(exc), repr(str(exc))
        return None
    assert isinstance(result, expected_type)
    return result


# Byte mutations: flip / insert / delete / truncate at positions given as fractions of the length.
mutation = st.tuples(st.sampled_from(["set", "insert", "delete", "cut"]), st.floats(0, 1), st.integers(0, 255))


def mutate(blob: bytes, mutations) -> bytes:
    data = bytearray(blob)
    for op, where, value in mutations:
        at = min(int(where * len(data)), max(len(data) - 1, 0))
        if op == "set" and data:
            data[at] = value
        elif op == "insert":
            data[at:at] = bytes([value]) * (1 + value % 4)
        elif op == "delete" and data:
            del data[at : at + 1 + value % 8]
        elif op == "cut":
            del data[at:]
    return bytes(data)


# Header words a mutation puts in place of one number or name: the values fuzzing found harmful.
odd_words = st.sampled_from(
    ["-1", "0", "1", "2", "3", "7", "65535", "99999999999", "1e9", "nan", "inf", "abc", "F", "U", "I", "_", "x", ""]
)


def replace_word(blob: bytes, where: float, word: str) -> bytes:
    words = blob.split(b" ")
    at = min(int(where * len(words)), len(words) - 1)
    words[at] = word.encode()
    return b" ".join(words)


# ---------------------------------------------------------------------------------------------------------
# PCD: three encodings, mutated headers and bodies


def _cloud_blobs() -> dict[str, bytes]:
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(6, 3)).astype(np.float32)
    fields = {"intensity": rng.integers(0, 255, 6).astype(np.uint8), "normal": rng.normal(size=(6, 3))}
    blobs = {}
    with tempfile.TemporaryDirectory() as name:
        for kind in ("ascii", "binary", "binary_compressed"):
            blobs[kind] = write_pcd(Path(name) / f"{kind}.pcd", xyz, fields, data_format=kind).read_bytes()
    return blobs


PCD_BLOBS = _cloud_blobs()


@FUZZ
@given(
    kind=st.sampled_from(sorted(PCD_BLOBS)),
    words=st.lists(st.tuples(st.floats(0, 1), odd_words), max_size=3),
    mutations=st.lists(mutation, max_size=4),
)
def test_mutated_pcd_files(folder, kind, words, mutations):
    blob = PCD_BLOBS[kind]
    header_end = blob.index(b"DATA")
    header, body = blob[:header_end], blob[header_end:]
    for where, word in words:
        header = replace_word(header, where, word)
    path = folder / "fuzz.pcd"
    path.write_bytes(mutate(header + body, mutations))
    loads_or_refuses(lambda: read_pcd(path, max_points=SMALL_LIMIT), PcdCloud)


# ---------------------------------------------------------------------------------------------------------
# PGM / PNG: mutated bytes of small valid images, random header values


def _image_blobs() -> dict[str, bytes]:
    grey = np.arange(48, dtype=np.uint8).reshape(6, 8) * 5
    blobs = {
        "p5.pgm": b"P5\n# comment\n8 6\n255\n" + grey.tobytes(),
        "p5-16.pgm": b"P5\n8 6\n1000\n" + (grey.astype(">u2") * 3).tobytes(),
        "p2.pgm": b"P2\n8 6\n255\n" + " ".join(str(v) for v in grey.ravel()).encode() + b"\n",
    }
    rgba = np.stack([grey, grey[::-1], grey, np.where(grey > 20, 255, 0).astype(np.uint8)], axis=-1)
    for name, img in {
        "l.png": Image.fromarray(grey, "L"),
        "rgba.png": Image.fromarray(rgba, "RGBA"),
        "p.png": Image.fromarray(grey, "L").convert("P"),
        "i16.png": Image.fromarray(grey.astype(np.uint16) * 200),
    }.items():
        stream = io.BytesIO()
        img.save(stream, format="PNG")
        blobs[name] = stream.getvalue()
    return blobs


IMAGE_BLOBS = _image_blobs()
MAP_YAML = "image: {image}\nmode: {mode}\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
MAP_YAML += "occupied_thresh: 0.65\nfree_thresh: 0.25\n"


@FUZZ
@given(
    name=st.sampled_from(sorted(IMAGE_BLOBS)),
    mode=st.sampled_from(["trinary", "scale", "raw"]),
    words=st.lists(st.tuples(st.floats(0, 1), odd_words), max_size=2),
    mutations=st.lists(mutation, max_size=4),
)
def test_mutated_map_images(folder, name, mode, words, mutations):
    blob = IMAGE_BLOBS[name]
    if name.endswith(".pgm"):  # header words: P5 / P2 text up to the pixels
        head_end = blob.index(b"255\n") + 4 if b"255\n" in blob[:40] else blob.index(b"1000\n") + 5
        head = blob[:head_end].replace(b"\n", b" ")
        for where, word in words:
            head = replace_word(head, where, word)
        blob = head + blob[head_end:]
    (folder / name).write_bytes(mutate(blob, mutations))
    yaml_path = folder / "map.yaml"
    yaml_path.write_text(MAP_YAML.format(image=name, mode=mode))
    loads_or_refuses(lambda: load_map_yaml(yaml_path, max_cells=SMALL_LIMIT), OccupancyGrid)


# ---------------------------------------------------------------------------------------------------------
# map.yaml and parameter files: random keys, values and types, deep nesting, random bytes

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=10**300, max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=8),
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
MAP_KEYS = ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"]
PARAM_NAMES = sorted({name for info in P.spec(Laser2dParams) for name in info.names})


def _dump(document) -> bytes:
    return yaml.safe_dump(document, allow_unicode=True).encode()


@FEWER
@given(
    doc=st.dictionaries(st.sampled_from(MAP_KEYS) | st.text(max_size=6), values, max_size=8),
    base=st.booleans(),
)
def test_random_map_yaml(folder, doc, base):
    (folder / "l.png").write_bytes(IMAGE_BLOBS["l.png"])
    full = {"image": "l.png", "resolution": 0.05, "origin": [0, 0, 0], "negate": 0}
    full.update({"occupied_thresh": 0.65, "free_thresh": 0.25})
    path = folder / "map.yaml"
    path.write_bytes(_dump({**full, **doc} if base else doc))
    loads_or_refuses(lambda: load_map_yaml(path, max_cells=SMALL_LIMIT), OccupancyGrid)


def _load_params(path: Path):
    return P.load_yaml(Laser2dParams, path, backend="laser2d", ignored=NAV2_IGNORED_KEYS, nav2_node="amcl")


@FEWER
@given(
    params=st.dictionaries(st.sampled_from(PARAM_NAMES) | st.text(max_size=8), values, max_size=6),
    layout=st.sampled_from(["flat", "ours", "nav2", "nav2-wild"]),
)
def test_random_parameter_files(folder, params, layout):
    document = {
        "flat": params,
        "ours": {"backend": "laser2d", "params": params},
        "nav2": {"amcl": {"ros__parameters": params}},
        "nav2-wild": {"/**": {"ros__parameters": params}, "amcl": params},
    }[layout]
    path = folder / "params.yaml"
    path.write_bytes(_dump(document))
    loads_or_refuses(lambda: _load_params(path), Laser2dParams)


@settings(FUZZ, max_examples=200)
@given(
    depth=st.integers(1, 200),  # > MAX_YAML_DEPTH (64) in two thirds of the cases; 5000 deep is in test_file_robustness
    opener=st.sampled_from([b"[", b"{a: ", b"- "]),
    blob=st.binary(max_size=200),
    prefix=st.sampled_from(
        [b"", b"amcl:\n  ros__parameters:\n    ", b"max_particles: ", b"backend: laser2d\nparams: "]
    ),
)
def test_deep_and_random_parameter_bytes(folder, depth, opener, blob, prefix):
    path = folder / "params.yaml"
    nested = opener * depth if opener != b"- " else b"".join(b"  " * i + b"- " for i in range(depth))
    for text in (prefix + nested + b"1", prefix + blob):
        path.write_bytes(text)
        loads_or_refuses(lambda: _load_params(path), Laser2dParams)
        loads_or_refuses(lambda: load_map_yaml(path), OccupancyGrid)
