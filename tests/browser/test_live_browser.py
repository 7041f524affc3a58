"""The studio live (`--connect`) in Debian's chromium: foxglove-sdk's server (`tests/live_server.py`) serves three
seconds of the bundled 2D sample at its recorded pace; the page's Live panel says what the docs say it says
(docs/live.md): the connection, each topic's count, the recording, Pause view, and "reconnecting" once the
server is gone. Waits on what the page shows, never on a fixed time."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: live_server, polling
from browser_helpers import PAGE_TIMEOUT_S, free_port, new_page, wait_until  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]  # a page of its own over a live stream: CI's second stage

ROOT = Path(__file__).resolve().parents[2]
SLICE_S = 3.0  # s of the sample served: 30 scans


def test_the_live_panel_shows_the_stream_the_recording_a_paused_view_and_a_reconnect(chromium, tmp_path):
    from live_server import SliceServer, write_slice

    from app.entry import build_parser
    from app.studio.server import source_from_args, start_studio
    from app.studio.studio import open_source

    robot = SliceServer(write_slice(ROOT / "maps/sample/drive.mcap", tmp_path / "slice.mcap", SLICE_S))
    record_to = tmp_path / "live.mcap"
    argv = ["--connect", robot.url, "--map", str(ROOT / "maps/sample/map.yaml"), "--record-to", str(record_to)]
    source = source_from_args(build_parser().parse_args(argv))
    session = open_source(source)
    server, studio = start_studio("127.0.0.1", free_port(), source, opened=session)
    page = new_page(chromium, viewport={"width": 1280, "height": 800})
    timeout_ms = 1e3 * PAGE_TIMEOUT_S
    try:
        page.goto(studio.url)
        page.get_by_role("button", name="Pause view").wait_for(state="visible", timeout=timeout_ms)
        wait_until(lambda: session.counts["/scan"] == 30, timeout=PAGE_TIMEOUT_S, what="the slice's 30 scans")
        body = lambda: page.inner_text("body")  # noqa: E731
        wait_until(lambda: re.search(r"/scan\s+30\s", body()), timeout=PAGE_TIMEOUT_S, what="/scan 30 in the page")
        text = body()
        assert f"connected · {robot.url}" in text.replace("\n", " ")
        assert f"recording to {record_to}" in text.replace("\n", " ")
        assert "not publishing" not in text  # the server offers clientPublish: a seed would go to the robot
        page.screenshot(path=str(tmp_path / "live.png"))

        page.get_by_role("button", name="Pause view").click()
        page.get_by_role("button", name="Resume view").wait_for(state="visible", timeout=timeout_ms)
        page.get_by_text("paused (the estimator goes on)").first.wait_for(state="visible", timeout=timeout_ms)
        page.get_by_role("button", name="Resume view").click()
        page.get_by_role("button", name="Pause view").wait_for(state="visible", timeout=timeout_ms)

        robot.stop()  # the robot's bridge goes away: the page says the studio is reconnecting
        page.get_by_text(re.compile(r"reconnecting in")).first.wait_for(state="visible", timeout=timeout_ms)
        page.screenshot(path=str(tmp_path / "reconnecting.png"))
    finally:
        page.close()
        studio.close()
        server.stop()
        robot.stop()
