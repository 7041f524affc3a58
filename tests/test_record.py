"""`record` and the studio's Record panel: the files they write, their format (viser's own), their size.

The .viser layout is viser 1.1.1's `StateSerializer.serialize` (viser/infra/_infra.py): 8 bytes little-endian
uncompressed size, then one zstd frame holding 8 bytes msgpack length, the msgpack header (durationSeconds,
messages as (time, message) pairs, viserVersion, binaryBufferLengths) and the aligned binary buffers.
"""

from __future__ import annotations

import html
import re
import time
from pathlib import Path
from types import SimpleNamespace

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from polling import wait_until

from app.commands.record import decimated
from app.entry import main
from prism_loc.backend import EstimatorState
from prism_loc.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MAP, SAMPLE_LOG = ROOT / "maps/sample/map.yaml", ROOT / "maps/sample/drive.mcap"
# 10 s of the sample at the defaults (10 fps, 500 particles) measured 0.10 MB .viser / 0.96 MB .html, of which
# 0.82 MB is viser's client; the bounds leave room for other layers, not for a 10x regression.
MAX_VISER_10S = 1.0e6  # bytes
MAX_HTML_10S = 0.82e6 + 4 / 3 * MAX_VISER_10S + 0.2e6  # client + base64 scene + our page


def read_viser(blob: bytes) -> dict:
    """The msgpack header of a .viser file, with the binary buffers' total size checked against the file."""
    inner_size = int.from_bytes(blob[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(blob[8:], max_output_size=inner_size)
    assert len(inner) == inner_size
    header_len = int.from_bytes(inner[:8], "little")
    header = msgspec.msgpack.decode(inner[8 : 8 + header_len])
    assert sum(header["binaryBufferLengths"]) <= inner_size - 8 - header_len
    return header


def message_types(header: dict) -> list[str]:
    return [message["type"] for _, message in header["messages"]]


def network_urls(page: str) -> list[str]:
    """http(s) URLs the page could fetch: in src / href / url(...) / import / fetch, not XML namespace names."""
    pattern = r"""(?:src|href|action|poster)\s*=\s*["']?\s*(https?://[^"'\s>]+)|url\(\s*["']?(https?://[^"')]+)"""
    pattern += r"""|(?:import|fetch)\s*\(?\s*["'](https?://[^"']+)"""
    return [next(g for g in m.groups() if g) for m in re.finditer(pattern, page)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    if not SAMPLE_LOG.exists():
        pytest.skip("the bundled sample is not in this checkout")
    out = tmp_path_factory.mktemp("record")
    argv = ["record", "--map", str(SAMPLE_MAP), "--log", str(SAMPLE_LOG), "--end", "10", "--out", str(out)]
    assert main(argv) == 0
    return out


def test_record_writes_both_files_named_after_the_log_within_size_bounds(recorded):
    viser_file, html_file = recorded / "drive.viser", recorded / "drive.html"
    assert sorted(p.name for p in recorded.iterdir()) == ["drive.html", "drive.viser"]
    assert 10_000 < viser_file.stat().st_size < MAX_VISER_10S
    assert html_file.stat().st_size < MAX_HTML_10S


def test_the_viser_file_is_viser_s_format_with_the_log_s_timing_and_the_studio_s_layers(recorded):
    header = read_viser((recorded / "drive.viser").read_bytes())
    assert header["viserVersion"] == viser.__version__
    # 10 s at 10 fps and speed 1: 100 sleeps of 0.1 s between 101 frames
    assert header["durationSeconds"] == pytest.approx(10.0, abs=1e-6)
    times = [t for t, _ in header["messages"]]
    assert times == sorted(times) and times[-1] == pytest.approx(10.0, abs=1e-6)
    types = message_types(header)
    assert len(types) > 500  # every frame moves particles, the estimate, the scan and the labels
    for kind in ("ImageMessage", "BatchedMeshesMessage", "PointCloudMessage", "LabelMessage", "LineSegmentsMessage"):
        assert kind in types, kind
    assert not any(t.startswith("Gui") for t in types)  # the panels are not part of a scene recording
    names = {m.get("name") for _, m in header["messages"] if m["type"] == "LabelMessage"}
    assert {"/status/corner", "/status/robot"} <= names


def test_the_labels_carry_time_level_and_the_position_error(recorded):
    header = read_viser((recorded / "drive.viser").read_bytes())
    texts = []
    for _, m in header["messages"]:
        props = m.get("props") or m.get("updates") or {}
        if isinstance(props, dict) and isinstance(props.get("text"), str):
            texts.append(props["text"])
    last_corner = [t for t in texts if t.startswith("t ")][-1]
    assert last_corner.startswith("t 0:10.0 / 1:00.0")
    assert "OK" in last_corner and "position error" in last_corner  # the sample has /ground_truth


def test_the_html_embeds_the_scene_and_fetches_nothing_from_a_network(recorded):
    # the player is the iframe's srcdoc, HTML-escaped: read it as the browser does
    page = html.unescape((recorded / "drive.html").read_text(encoding="utf-8"))
    assert "__VISER_EMBED_DATA__" in page and "<table>" in page and "python launch.py record" in page
    assert network_urls(page) == []
    # the only absolute URLs in it are XML namespace names, which are never fetched
    assert set(re.findall(r"https?://[^\s\"'<>)]+", page)) <= {"http://www.w3.org/2000/svg"}
    # the legend is what this laser2d recording drew: the occupancy map's and the particles', no 3D rows
    legend = page[page.index('<ul class="legend">') : page.index("</ul>", page.index('<ul class="legend">'))]
    for text in ("occupied", "unknown", "particles and candidates by weight", "estimate path", "scan at the estimate"):
        assert text in legend, text
    assert "map cloud" not in legend and "NDT voxels" not in legend and "GNSS" not in legend


def test_decimation_is_deterministic_weighted_and_keeps_the_heaviest():
    rng = np.random.default_rng(0)
    particles = rng.normal(size=(5000, 3))
    weights = rng.random(5000)
    weights[1234] = 500.0  # ~17 % of the total weight
    state = EstimatorState(particles=particles, weights=weights)
    a, b = decimated(state, 500), decimated(state, 500)
    assert len(a.particles) <= 500 and np.array_equal(a.particles, b.particles)
    assert np.any(np.all(np.abs(a.particles - particles[1234]) < 2e-3, axis=1))  # float16 of the heaviest
    light = np.argsort(weights)[:2500]  # the lighter half is drawn less than in proportion to its count
    kept_light = sum(np.any(np.all(np.abs(a.particles - particles[i]) < 1e-9 + 4e-3, axis=1)) for i in light[:200])
    assert kept_light < 0.1 * 200 * 2  # at most ~ its weight share, far below its 50 % share of the count
    small = EstimatorState(particles=particles[:100], weights=weights[:100])
    assert len(decimated(small, 500).particles) == 100


def test_the_record_panel_records_the_scene_as_it_plays_and_offers_both_downloads(tmp_path):
    from app.studio.record_panel import RecordPanel
    from app.studio.studio import Source, Studio

    if not SAMPLE_LOG.exists():
        pytest.skip("the bundled sample is not in this checkout")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    studio = Studio(server, Source(log_path=str(SAMPLE_LOG), map_path=str(SAMPLE_MAP))).start()
    try:
        studio.open(studio.source).result(60)
        panel = next(p for p in studio.panels if isinstance(p, RecordPanel))
        panel.start()
        assert "press Play" in panel.status.content  # paused, a recording would hold one frame over and over
        studio.controller.speed = 5.0
        studio.controller.playing = True
        wait_until(lambda: panel._frames >= 15, timeout=60, what="15 recorded frames")
        assert "press Play" not in panel.status.content
        studio.controller.playing = False
        panel.stop()
        assert not panel.recording and panel.button.label == "Record"
        header = read_viser(panel.files[".viser"])
        assert header["durationSeconds"] > 0.5  # wall time between frames, ~1/15 s each
        assert "LabelMessage" in message_types(header) and "BatchedMeshesMessage" in message_types(header)
        assert b"__VISER_EMBED_DATA__" in panel.files[".html"]
        assert b"occupied</li>" in panel.files[".html"] and b"map cloud" not in panel.files[".html"]
        assert not list(tmp_path.iterdir())  # and nothing anywhere else either: the bytes stay in memory
        sent = []
        client = SimpleNamespace(send_file_download=lambda name, content, **kw: sent.append((name, len(content))))
        panel._send(SimpleNamespace(client=client), ".viser")
        panel._send(SimpleNamespace(client=client), ".html")
        assert [name for name, _ in sent] == ["drive-studio.viser", "drive-studio.html"]
        # the status labels are gone from the live scene once stopped
        time.sleep(0.1)
        assert panel._labels is None
    finally:
        studio.close()
        server.stop()


def test_a_missing_page_template_is_named_before_anything_is_recorded(tmp_path):
    from app.studio.demo_page import TEMPLATE, template_text

    assert "$player" in template_text()  # the checkout's static/demo.html
    with pytest.raises(UserError) as caught:
        template_text(tmp_path / "static" / "demo.html")
    assert str(caught.value).startswith(f"the recording page's template {tmp_path / 'static' / 'demo.html'} is missing")
    assert "pip install -e ." in str(caught.value) and TEMPLATE.name == "demo.html"
