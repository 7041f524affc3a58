"""The studio as an attacker meets it: another site's page, a client without the token, hostile values.

A real guarded server (`start_studio`) on a free loopback port; raw websocket and HTTP clients speak to it
as a browser on another site would (any Origin, any Host, cookies or none).
"""

from __future__ import annotations

import http.client
import math
import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import viser
import websockets.exceptions
import websockets.sync.client
from polling import wait_until
from sim_fixtures import sim_world  # noqa: F401

from app.studio.data_roots import DataRoots
from app.studio.guard import ConnectionGuard
from app.studio.server import start_studio
from app.studio.studio import Source
from prism_loc.errors import UserError

SUBPROTOCOL = f"viser-v{viser.__version__}"  # what viser's own client offers; the server checks it too


@pytest.fixture(scope="module")
def guarded(sim_world, tmp_path_factory):  # noqa: F811
    cwd = tmp_path_factory.mktemp("studio-cwd")
    previous = os.getcwd()
    os.chdir(cwd)  # a relative path the page might name would land here: the tests look for it
    source = Source(log_path=str(sim_world.log_path), map_path=str(sim_world.map_yaml))
    server, studio = start_studio("127.0.0.1", 0, source)
    studio.controller.call(lambda s: s.run_until(s.start + 1.0))
    yield server, studio, cwd
    studio.close()
    server.stop()
    os.chdir(previous)


def _port(server) -> int:
    return server.get_port()


def _connect(port: int, origin: str | None, cookie: str | None, host: str | None = None):
    """A handshake to our port; `host` is the name the client believes it reached (the Host header)."""
    headers = {"Cookie": cookie} if cookie is not None else {}
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    return websockets.sync.client.connect(
        f"ws://{host or f'127.0.0.1:{port}'}",
        sock=sock,
        origin=origin,
        additional_headers=headers,
        subprotocols=[SUBPROTOCOL],
        open_timeout=10,
    )


def _refused_status(port: int, **kwargs) -> int:
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        _connect(port, **kwargs).close()
    return refused.value.response.status_code


def _cookie(studio) -> str:
    return f"{studio.guard.cookie_name}={studio.guard.token}"


def test_the_printed_link_carries_a_fresh_token_per_run(guarded):
    server, studio, _ = guarded
    assert studio.url == f"http://127.0.0.1:{_port(server)}/?token={studio.guard.token}"
    assert len(studio.guard.token) >= 32 and ConnectionGuard(1, True).token != studio.guard.token


def test_a_page_of_another_site_is_refused_even_with_the_token(guarded):
    server, studio, _ = guarded
    port = _port(server)
    for origin in ("http://evil.example", f"http://127.0.0.1:{port + 1}", "null", f"file://127.0.0.1:{port}"):
        assert _refused_status(port, origin=origin, cookie=_cookie(studio)) == 403, origin
    assert _refused_status(port, origin=None, cookie=_cookie(studio)) == 403  # no Origin: not a page of ours


def test_a_client_without_the_token_is_refused(guarded):
    server, studio, _ = guarded
    port = _port(server)
    own = f"http://127.0.0.1:{port}"
    assert _refused_status(port, origin=own, cookie=None) == 403
    assert _refused_status(port, origin=own, cookie=f"{studio.guard.cookie_name}=guess") == 403
    assert _refused_status(port, origin=own, cookie=f"prism_loc_token_1={studio.guard.token}") == 403  # other port's


def test_dns_rebinding_is_refused_on_a_loopback_server(guarded):
    server, studio, _ = guarded
    port = _port(server)
    rebound = f"evil.example:{port}"  # evil.example resolving to 127.0.0.1: same-origin by Host and Origin
    assert _refused_status(port, origin=f"http://{rebound}", cookie=_cookie(studio), host=rebound) == 403


def test_the_studios_own_page_with_the_token_connects(guarded):
    server, studio, _ = guarded
    port = _port(server)
    with _connect(port, origin=f"http://127.0.0.1:{port}", cookie=_cookie(studio)) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        assert len(ws.recv(timeout=10)) > 100  # the scene and GUI start arriving


def _get(port: int, path: str, headers: dict | None = None) -> http.client.HTTPResponse:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    connection.request("GET", path, headers=headers or {})
    response = connection.getresponse()
    response.read()
    connection.close()
    return response


def test_the_page_is_served_only_from_the_link_then_by_its_cookie(guarded):
    server, studio, _ = guarded
    port = _port(server)
    refused = _get(port, "/")
    assert refused.status == 403
    assert _get(port, "/?token=wrong").status == 403
    entry = _get(port, f"/?token={studio.guard.token}&darkMode")
    assert entry.status == 303 and entry.getheader("Location") == "/?darkMode="  # the token leaves the address bar
    cookie = entry.getheader("Set-Cookie")
    assert cookie.startswith(f"{studio.guard.cookie_name}={studio.guard.token};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    page = _get(port, "/", {"Cookie": _cookie(studio)})
    assert page.status == 200 and page.getheader("Content-Type").startswith("text/html")
    assert _get(port, "/", {"Cookie": _cookie(studio), "Host": f"evil.example:{port}"}).status == 403


def test_all_interfaces_keeps_the_token_and_the_origin_check(sim_world):  # noqa: F811
    server, studio = start_studio("0.0.0.0", 0, None)
    try:
        port = _port(server)
        assert not studio.guard.loopback_only and studio.url.startswith(f"http://localhost:{port}/?token=")
        assert _refused_status(port, origin=f"http://127.0.0.1:{port}", cookie=None) == 403
        assert _refused_status(port, origin="http://evil.example", cookie=_cookie(studio)) == 403
        lan = f"192.0.2.7:{port}"  # a LAN name the user typed: allowed on 0.0.0.0, with the token
        with _connect(port, origin=f"http://{lan}", cookie=_cookie(studio), host=lan) as ws:
            assert ws.subprotocol == SUBPROTOCOL
    finally:
        studio.close()
        server.stop()


def _all_inputs(server) -> list:
    return list(server.gui._gui_input_handle_from_uuid.values())  # viser pinned at 1.1.1


HOSTILE_TEXT = ["/tmp/prism-loc-evil/evil.yaml", "../../evil.yaml", "evil.yaml", "$(touch evil)", "~/.bashrc"]


def test_no_control_of_the_page_creates_or_overwrites_a_file(guarded, tmp_path):
    server, studio, cwd = guarded
    target = Path("/tmp/prism-loc-evil")
    before = sorted(p for p in cwd.rglob("*"))
    for handle in _all_inputs(server):
        kind = type(handle).__name__
        for value in HOSTILE_TEXT:
            if kind in ("GuiTextHandle", "GuiDropdownHandle"):
                handle.value = value  # as viser stores what a client sent, before any callback
                for callback in handle._impl.update_cb:
                    callback(_event(handle, server))
        if kind == "GuiButtonHandle":
            for callback in handle._impl.update_cb:
                callback(_event(handle, server))
    studio.controller.call(lambda s: None)  # every posted action has run
    assert not target.exists()
    assert sorted(p for p in cwd.rglob("*")) == before
    assert not (Path.home() / "evil").exists()


class _Event:
    def __init__(self, handle, client):
        self.target, self.client, self.client_id = handle, client, None


def _event(handle, server):
    clients = list(server.get_clients().values())
    return _Event(handle, clients[0] if clients else None)


@pytest.mark.parametrize("value", [math.nan, math.inf, -1e300, 1e300])
def test_a_non_finite_or_out_of_range_slider_value_is_refused_and_named(guarded, value):
    server, studio, _ = guarded
    studio.clear_error()
    timeline = next(p for p in studio.panels if p.title == "Replay").timeline
    time_before = studio.controller.call(lambda s: s.time)
    handle_state = timeline._impl
    handle_state.value = value  # what viser does with a client's update: cast to float, stored, no check
    for callback in handle_state.update_cb:
        callback(_event(timeline, server))
    assert studio.error.startswith("Time (s): ")
    assert studio.controller.call(lambda s: s.time) == time_before  # nothing seeked


def test_a_dropdown_value_it_never_offered_is_refused(guarded):
    server, studio, _ = guarded
    studio.clear_error()
    speed = next(p for p in studio.panels if p.title == "Replay").speed
    speed._impl.value = "1e9x"
    for callback in speed._impl.update_cb:
        callback(_event(speed, server))
    assert studio.error == "Speed: '1e9x' is not one of its choices"
    assert studio.controller.speed == 1.0


def test_a_non_finite_click_ray_is_refused(guarded):
    server, studio, _ = guarded
    studio.clear_error()
    seeds = next(p for p in studio.panels if p.title == "Initial pose")

    class Click:
        ray_origin = (0.0, 0.0, math.nan)
        ray_direction = (0.0, 0.0, -1.0)

    seeds._click_callback(Click())
    assert studio.error == "click ray origin: expected finite coordinates within 1e+06 m"


def test_an_uploaded_yaml_alias_bomb_is_refused_quickly_and_the_replay_keeps_running(guarded):
    _, studio, _ = guarded
    studio.clear_error()
    layers = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    layers += [f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 9) + "]" for i in range(8)]
    bomb = ("\n".join(layers) + "\n").encode()
    assert len(bomb) < 1024  # 9^9 = 387 million leaves once expanded
    params_before = studio.params
    started = time.monotonic()
    studio.load_params_bytes("bomb.yaml", bomb)
    refused_in = time.monotonic() - started
    assert studio.error.startswith("bomb.yaml: ") and "alias" in studio.error
    assert refused_in < 30.0  # a guard against hanging, not a timing test (expansion would never finish)
    assert studio.params == params_before
    t0 = studio.controller.call(lambda s: s.time)
    studio.controller.speed = math.inf
    studio.controller.playing = True
    wait_until(lambda: studio.controller.call(lambda s: s.time) > t0 + 1.0, what="the replay to go on")
    studio.controller.playing = False


def test_the_page_opens_only_what_the_server_listed_under_its_roots(guarded, tmp_path):
    _, studio, _ = guarded
    roots = studio.data_roots
    assert roots.log_labels and all(not label.startswith("/") for label in roots.log_labels)
    with pytest.raises(UserError, match=r"Log: '/etc/passwd' is not one of the files under the data roots"):
        roots.log_path("/etc/passwd")
    with pytest.raises(UserError, match=r"is not one of the files under the data roots"):
        roots.map_path("../" + roots.map_labels[0])


def test_a_symlink_out_of_a_root_is_not_offered(tmp_path):
    inside, outside = tmp_path / "data", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    (outside / "secret.mcap").write_bytes(b"x")
    (inside / "drive.mcap").write_bytes(b"x")
    (inside / "link.mcap").symlink_to(outside / "secret.mcap")
    (inside / "params.yaml").write_text("backend: laser2d\nparams: {}\n")  # not a map
    (inside / "map.yaml").write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    roots = DataRoots.of([inside])
    assert roots.log_labels == ("drive.mcap",)
    assert roots.map_labels == ("map.yaml",)
    assert roots.log_path("drive.mcap") == (inside / "drive.mcap").resolve()


def test_a_fifo_in_a_root_is_not_offered(tmp_path):
    os.mkfifo(tmp_path / "x.mcap")  # opening it would block the reader forever
    os.mkfifo(tmp_path / "m.pcd")
    (tmp_path / "drive.mcap").write_bytes(b"x")
    roots = DataRoots.of([tmp_path])
    assert roots.log_labels == ("drive.mcap",) and roots.map_labels == ()


def _pgm(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"P5\n2 2\n255\n" + bytes([254, 0, 254, 254]))
    return path


@pytest.mark.parametrize("image", ["ABSOLUTE", "../outside/secret.pgm", "link.pgm"])
def test_what_a_listed_map_yaml_names_is_confined_to_the_roots_too(tmp_path, image):
    # The map.yaml is under the root, its image is not: it opened and drew the outside image (issue 20)
    root, secret = tmp_path / "data", _pgm(tmp_path / "outside" / "secret.pgm")
    _pgm(root / "inside.pgm")
    (root / "link.pgm").symlink_to(secret)
    image = str(secret) if image == "ABSOLUTE" else image
    body = "resolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
    (root / "leak.yaml").write_text(f"image: {image}\n{body}")
    (root / "good.yaml").write_text(f"image: inside.pgm\n{body}")
    roots = DataRoots.of([root])
    assert roots.map_labels == ("good.yaml", "leak.yaml")  # listed (a YAML is what it is); refused at opening
    assert roots.map_path("good.yaml") == (root / "good.yaml").resolve()
    with pytest.raises(UserError) as caught:
        roots.map_path("leak.yaml")
    # the page is told the file name as the YAML writes it, never the server's absolute path
    assert str(caught.value) == f"Map: leak.yaml names {Path(image).name}, which is not under the data roots"


def test_what_a_rosbag2_metadata_lists_is_confined_to_the_roots_too(tmp_path, sim_world):  # noqa: F811
    root, outside = tmp_path / "data", tmp_path / "outside"
    outside.mkdir()
    (outside / "x.mcap").write_bytes(Path(sim_world.log_path).read_bytes())
    for name, listed in (("leak", "../../outside/x.mcap"), ("good", "x.mcap")):
        bag = root / name
        bag.mkdir(parents=True)
        (bag / "x.mcap").write_bytes(b"")
        (bag / "metadata.yaml").write_text(
            f"rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: [{listed}]\n"
        )
    roots = DataRoots.of([root])
    assert {"good", "leak"} <= set(roots.log_labels)
    assert roots.log_path("good") == (root / "good").resolve()
    with pytest.raises(UserError) as caught:  # data/leak/../../outside/x.mcap
        roots.log_path("leak")
    assert str(caught.value) == "Log: leak names x.mcap, which is not under the data roots"


def test_data_roots_default_to_the_folders_of_the_map_and_log(sim_world):  # noqa: F811
    roots = DataRoots.around(Source(log_path=str(sim_world.log_path), map_path=str(sim_world.map_yaml)))
    assert roots.folders == (Path(sim_world.log_path).resolve().parent,)
    assert roots.label_of(str(sim_world.log_path)) == Path(sim_world.log_path).name
    with pytest.raises(UserError, match=r"--data-root /nowhere/at/all: not a folder"):
        DataRoots.from_args(["/nowhere/at/all"], None)


def test_the_share_button_is_hidden_unless_asked_for(guarded):
    server, _, _ = guarded
    theme = [m for m in server._websock_server._broadcast_buffer.message_from_id.values() if _is_theme(m)]
    assert theme and theme[-1].show_share_button is False


def _is_theme(message) -> bool:
    return type(message).__name__ == "ThemeConfigurationMessage"


def test_a_client_value_check_leaves_good_values_alone(guarded):
    server, studio, _ = guarded
    studio.clear_error()
    sigma = next(p for p in studio.panels if p.title == "Tuning").controls["sigma_hit"]
    sigma.value = 0.25
    assert studio.error == "" and np.isclose(studio.params.sigma_hit, 0.25)
    sigma.value = 0.2


# -- issue 20: redirects, framing, the share tunnel, message and upload sizes, log lines -----------------------


@pytest.mark.parametrize("path", ["/\\evil.example.com", "//evil.example.com", "/\\/evil.example.com/x"])
def test_the_token_link_redirects_only_to_this_servers_page(guarded, path):
    # "/\evil.example.com?token=T" answered Location: /\evil.example.com, which browsers read as another host
    server, studio, _ = guarded
    entry = _get(_port(server), f"{path}?token={studio.guard.token}")
    assert entry.status == 303 and entry.getheader("Location") == "/"


def test_no_other_site_may_frame_the_studio(guarded):
    server, studio, _ = guarded
    port = _port(server)
    for response in (
        _get(port, "/", {"Cookie": _cookie(studio)}),
        _get(port, f"/?token={studio.guard.token}"),
        _get(port, "/"),  # the refusal too
    ):
        assert response.getheader("X-Frame-Options") == "DENY"
        assert response.getheader("Content-Security-Policy") == "frame-ancestors 'none'"


def test_a_share_request_from_the_page_is_refused_without_share(guarded, caplog):
    # the button was hidden, but viser still opened the public tunnel on the page's ShareUrlRequest (issue 20)
    from viser import _messages

    server, _, _ = guarded
    handlers = server._websock_server._incoming_handlers[_messages.ShareUrlRequest]
    assert len(handlers) == 1
    with caplog.at_level("WARNING", logger="prism_loc.studio"):
        handlers[0](7, _messages.ShareUrlRequest())
    assert server._share_tunnel is None
    assert "refused a share request from client 7: the studio was started without --share" in caplog.text


def test_a_message_larger_than_a_mebibyte_closes_its_connection(guarded):
    server, studio, _ = guarded
    port = _port(server)
    with _connect(port, origin=f"http://127.0.0.1:{port}", cookie=_cookie(studio)) as ws:
        ws.send(b"\x00" * ((1 << 20) + 1))  # viser accepted 50 MiB a message
        with pytest.raises(websockets.exceptions.ConnectionClosedError) as closed:
            while True:
                ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1009  # message too big


def test_an_upload_declared_larger_than_the_limit_is_dropped_at_its_start(guarded):
    # viser held every part (a 40 MB upload cost +80 MB) before the studio's 1 MiB limit applied (issue 20)
    from viser import _messages

    from app.studio.client_limits import MAX_UPLOAD_PARTS

    server, studio, _ = guarded
    studio.clear_error()
    button = next(p for p in studio.panels if p.title == "A/B").load
    states = server.gui._current_file_upload_states

    def start(transfer: str, size: int, parts: int) -> None:
        message = _messages.FileTransferStartUpload(button._impl.uuid, transfer, "big.yaml", "", parts, size)
        for handler in server._websock_server._incoming_handlers[_messages.FileTransferStartUpload]:
            handler(1, message)

    start("small", 2000, 1)
    assert "small" in states
    states.pop("small")
    start("big", 40_000_000, 77)
    start("many-parts", 2000, MAX_UPLOAD_PARTS + 1)  # a declared size that lies: the parts are counted too
    assert "big" not in states and "many-parts" not in states
    assert studio.error.startswith("big.yaml: ") and "a parameter file is at most 1048576 bytes" in studio.error


def test_log_records_of_hostile_values_are_cut_to_a_line(guarded):
    import logging

    from app.studio.client_limits import MAX_LOG_LINE, NOISY_LOGGERS, ShortLogLines

    for name in NOISY_LOGGERS:
        assert any(isinstance(f, ShortLogLines) for f in logging.getLogger(name).filters)
    try:
        float("x" * 1_000_000)  # what viser does with a client's slider value
    except ValueError:
        import sys

        record = logging.LogRecord("asyncio", logging.ERROR, __file__, 1, "Task exception: %s", ("t",), sys.exc_info())
    ShortLogLines().filter(record)
    text = logging.Formatter().format(record)
    assert len(text) < MAX_LOG_LINE + 100 and "characters cut" in text and text.startswith("Task exception: t")


def test_the_page_shows_paths_relative_to_their_data_root(guarded):
    # The Data panel, error lines and the .html recording's command showed the server's absolute paths (issue 20)
    _, studio, _ = guarded
    (root,) = studio.data_roots.folders
    studio.show_error(f"{root}/sub/map.yaml: resolution: expected a cell size in [0.001, 100] m, got 0")
    assert studio.error == "sub/map.yaml: resolution: expected a cell size in [0.001, 100] m, got 0"
    studio.clear_error()
    data = next(p for p in studio.panels if p.title == "Data")
    assert data.roots.content.startswith(f"Files under: `{root.name}`") and str(root) not in data.roots.content
    record = next(p for p in studio.panels if p.title == "Record")
    command = record._info(1.0, 1).command
    assert str(root) not in command and "--log drive.mcap" in command and "--map map.yaml" in command
