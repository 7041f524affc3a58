"""`python launch.py`: start the viser server on the bundled sample (or the user's map and log) and serve.

viser binds 0.0.0.0 unless told otherwise and silently moves to the next free port: we pass the host
(127.0.0.1 by default), print the port it really got, and say so when the user chose to listen on all
interfaces. The printed link carries the run's token: only a page opened from it may drive the studio
(`app/studio/guard.py`). The page reads map and log files only under the data roots
(`app/studio/data_roots.py`: `--data-root`, default the folders of the map and log given) and writes none.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import secrets
import signal
import threading
from pathlib import Path
from typing import Any

from app.backend_choice import backend_for, backend_for_live, map_kind_of
from app.studio.client_limits import (
    MAX_MESSAGE_BYTES,
    install_short_log_lines,
    refuse_large_uploads,
    refuse_share_requests,
)
from app.studio.data_roots import DataRoots
from app.studio.guard import LOOPBACK_HOSTS, ConnectionGuard, guarded_startup
from app.studio.studio import Source, Studio, open_source
from app.topic_option import named_topics
from prism_loc.errors import UserError

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SAMPLE_MAP = PROJECT_ROOT / "maps" / "sample" / "map.yaml"
SAMPLE_LOG = PROJECT_ROOT / "maps" / "sample" / "drive.mcap"
# --sample NAME: the bundled worlds, each with the backend it was made for
SAMPLES = {
    "2d": (PROJECT_ROOT / "maps" / "sample" / "map.yaml", PROJECT_ROOT / "maps" / "sample" / "drive.mcap", "laser2d"),
    "3d": (PROJECT_ROOT / "maps" / "sample3d" / "map.pcd", PROJECT_ROOT / "maps" / "sample3d" / "drive.mcap", "ndt3d"),
}
ALL_INTERFACES = ("0.0.0.0", "::")


def source_from_args(args: argparse.Namespace) -> Source:
    """The map and log to open: the user's, else the bundled sample (its map only with its own log); or, with
    --connect, the robot's stream (`live_source_from_args`)."""
    if getattr(args, "connect", None):
        return live_source_from_args(args)
    for option in ("record_to", "publish"):
        if getattr(args, option, None):
            raise UserError(f"--{option.replace('_', '-')} goes with --connect (a live robot)")
    log = getattr(args, "log", None)
    map_path = getattr(args, "map", None)
    backend = getattr(args, "backend", None)
    sample = getattr(args, "sample", None)
    if sample is not None and log is not None:
        raise UserError("--sample opens a bundled world; it cannot be combined with --log")
    if log is None:
        sample_map, sample_log, sample_backend = SAMPLES[sample or "2d"]
        if not sample_log.exists():
            raise UserError(f"--sample {sample or '2d'}: {sample_log} is missing from this checkout")
        log, map_path, backend = str(sample_log), map_path or str(sample_map), backend or sample_backend
        # a sample may carry parameters for a backend (the 3D sample's GNSS datum for fusion3d)
        sample_params = sample_log.parent / f"{backend}.yaml"
        if getattr(args, "params", None) is None and sample_params.exists():
            args = argparse.Namespace(**{**vars(args), "params": str(sample_params)})
    topics = named_topics(getattr(args, "studio_topics", None) or [])
    return Source(
        log_path=str(log),
        map_path=map_path,
        backend=backend_for(backend, map_path, str(log), topics),
        params_path=getattr(args, "params", None),
        seed=int(getattr(args, "studio_seed", 0) or 0),
        topics=topics,
        max_map_cells=getattr(args, "max_map_cells", None) or Source.max_map_cells,
    )


def live_source_from_args(args: argparse.Namespace) -> Source:
    """`--connect URL --map MAP [--backend B] [--record-to FILE] [--publish]`: a live source. The URL and the
    recording's path come from here only; the page never names either (docs/security.md)."""
    from prism_loc.live.session import check_url

    if getattr(args, "log", None) or getattr(args, "sample", None):
        raise UserError("--connect localizes on a robot's stream; it cannot be combined with --log or --sample")
    map_path = getattr(args, "map", None)
    if not map_path:
        raise UserError("--connect needs --map (the robot's map.yaml or .pcd): a live session reads no /map")
    backend = getattr(args, "backend", None)
    topics = named_topics(getattr(args, "studio_topics", None) or [])
    if backend is None and map_kind_of(map_path) == "occupancy_grid":
        backend = backend_for(None, map_path, "")
    elif backend is None:  # a .pcd: the point-cloud backend the robot's advertised topics fit, as for a log
        backend = backend_for_live(check_url(args.connect), map_path, topics)
    return Source(
        log_path="",
        map_path=map_path,
        backend=backend,
        params_path=getattr(args, "params", None),
        seed=int(getattr(args, "studio_seed", 0) or 0),
        topics=topics,
        max_map_cells=getattr(args, "max_map_cells", None) or Source.max_map_cells,
        connect=check_url(args.connect),
        record_to=getattr(args, "record_to", None),
        publish=bool(getattr(args, "publish", False)),
    )


def start_studio(
    host: str = "127.0.0.1",
    port: int = 8080,
    source: Source | None = None,
    verbose: bool = False,
    share: bool = False,
    data_roots: DataRoots | None = None,
    opened: Any = None,
):
    """Start a guarded server and a studio on it; returns (server, studio). `studio.url` is the link to open
    (with the token). The studio opens `source` in the background (`opened`: its Session, already open)."""
    import viser

    token = secrets.token_urlsafe(24)
    loopback_only = host in LOOPBACK_HOSTS
    install_short_log_lines()
    # viser prints a banner with the link without the token (a page opened from it is refused): ours only
    with (
        guarded_startup(lambda p: ConnectionGuard(p, loopback_only, token), MAX_MESSAGE_BYTES) as guards,
        quiet_stdout(),
    ):
        server = viser.ViserServer(host=host, port=port, label="prism_loc studio", verbose=verbose)
    if not share:
        refuse_share_requests(server)  # hiding the button is not enough: the page can still send the request
    guard = guards[-1]  # the bound server's: viser tries ports upwards until one binds
    guard.port = server.get_port()  # port 0 asks the OS for one; the cookie is named after the real one
    # the share button opens a public tunnel to this machine: only when the user asked for it
    server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False, show_share_button=share)
    server.scene.set_up_direction("+z")
    roots = data_roots or DataRoots.around(source)
    studio = Studio(server, source or Source(log_path=""), data_roots=roots).start()
    refuse_large_uploads(server, notify=studio.show_error)
    studio.guard = guard
    studio.url = guard.url("localhost" if host in ALL_INTERFACES else host)
    if source is not None and (source.log_path or source.connect):
        studio.open(source, opened=opened)
    return server, studio


def quiet_stdout() -> contextlib.AbstractContextManager:
    """What viser prints on stdout while it starts (rich.print writes to sys.stdout as it is at the call)."""
    return contextlib.redirect_stdout(io.StringIO())


def wait_until_interrupted() -> None:
    threading.Event().wait()


def stop_on_sigterm() -> None:
    """SIGTERM (`timeout`, `docker stop`, systemd) ends the studio as Ctrl+C does, through the same cleanup: a live
    recording gets its summary and the session closes, instead of dying with a truncated file."""

    def terminated(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, terminated)


def serve(args: argparse.Namespace) -> int:
    source = source_from_args(args)
    # The command line's own mistakes (a missing map or log, a map of the wrong kind, a bad --params) end the
    # command here, as one line and exit 2 (app/entry.py), before any server starts: the page's error banner is
    # for what the page chose. The session opened here is the one the studio then replays.
    stop_on_sigterm()
    opened = open_source(source)
    server = studio = None
    try:
        roots = DataRoots.from_args(getattr(args, "data_root", None) or [], source)
        server, studio = start_studio(
            args.host, args.port, source, share=bool(getattr(args, "share", False)), data_roots=roots, opened=opened
        )
        announce(args, source, studio, opened, roots)
        wait_until_interrupted()
    except KeyboardInterrupt:
        pass
    finally:
        if studio is not None:
            studio.close()  # closes the session it replays
        elif callable(getattr(opened, "close", None)):
            opened.close()
        if server is not None:
            server.stop()
    return 0


def announce(args: argparse.Namespace, source: Any, studio: Any, opened: Any, roots: DataRoots) -> None:
    """The link, what is opened, and what the page may open, on stdout."""
    print(f"prism_loc studio: {studio.url}  (Ctrl+C to stop)", flush=True)
    if args.host in ALL_INTERFACES:
        print(
            f"listening on all interfaces ({args.host}), as asked with --host: anyone on the network can open it",
            flush=True,
        )
    elif args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"listening on {args.host}, as asked with --host", flush=True)
    with_map = f" with map {source.map_path}" if source.map_path else ""
    if source.connect:
        from prism_loc.live.status import live_status

        link = opened.live
        print(
            f"live from {source.connect}{with_map}, backend {source.backend}: {', '.join(link.subscribed)}", flush=True
        )
        if source.record_to:
            print(f"recording the stream to {source.record_to}", flush=True)
        published = ", ".join(live_status(link).publishing)
        print(f"a seed in the page is published as /initialpose; we publish: {published}", flush=True)
    else:
        print(f"opening log {source.log_path}{with_map}, backend {source.backend}", flush=True)
    print(f"the page may open maps and logs under: {', '.join(str(f) for f in roots.folders)}", flush=True)
