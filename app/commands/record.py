"""`record`: replay a log through a backend and write the studio's scene as DIR/<log>.viser and DIR/<log>.html.

The scene is the studio's: the LAYERS of `app/studio/registry.py` on a viser server nobody connects to, fed
Frames captured as the studio captures them (`app.studio.capture.capture_frame`), with the replay's status as
scene labels (a recording has no GUI panels). viser's serializer records every scene message; between frames
it sleeps the log time of a frame divided by `--speed`, so the player replays at that speed.

What keeps the file small (measured in the README's "Demo recording"): particles decimated to
`--max-particles` by a deterministic weighted subsample, `--fps` frames per second of playback, float16
particle poses and scan points (mm at map scale), and viser's own zstd over the whole recording plus its
deduplication of repeated buffers. The .html embeds the .viser bytes (base64: 4/3 of them) and viser's
client (~0.8 MB).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from app import arg_types
from app.backend_choice import BACKEND_HELP, backend_for
from prism_loc.io.output_folder import output_folder
from prism_loc.replay.open_session import open_session

HELP = "replay a log and write the studio's scene as a .viser recording and a standalone .html demo"
DEFAULT_FPS = 10.0  # frames per second of playback: smooth enough for a 10 Hz scan rate, half the 20 fps cost
DEFAULT_MAX_PARTICLES = 500  # drawn per frame; the cloud's shape survives (the heaviest are always kept)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", help="map.yaml (Nav2) or .pcd; default: the log's /map")
    parser.add_argument("--log", required=True, help="ROS 2 .mcap / rosbag2 folder / .db3 / ROS 1 .bag")
    parser.add_argument("--backend", default=None, help=BACKEND_HELP)
    parser.add_argument("--params", help="parameter YAML (ours or nav2's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter")
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--start", type=arg_types.non_negative_seconds, default=0.0, help="from this many s after the log's start"
    )
    parser.add_argument(
        "--end", type=arg_types.positive_seconds, default=None, help="up to this many s after the log's start"
    )
    parser.add_argument(
        "--speed", type=arg_types.positive_seconds, default=1.0, help="playback speed, x real time (default 1)"
    )
    parser.add_argument(
        "--fps",
        type=arg_types.positive_seconds,
        default=DEFAULT_FPS,
        help=f"frames per s of playback ({DEFAULT_FPS:g})",
    )
    parser.add_argument(
        "--max-particles",
        type=arg_types.positive_count,
        default=DEFAULT_MAX_PARTICLES,
        metavar="N",
        help=f"particles drawn per frame, a weighted subsample (default {DEFAULT_MAX_PARTICLES})",
    )
    parser.add_argument("--out", required=True, help="output folder (created)")
    arg_types.add_max_map_cells(parser)


def run(args: argparse.Namespace) -> int:
    viser_path, html_path = record(args)
    for path in (viser_path, html_path):
        print(f"{path}  {path.stat().st_size / 1e6:.2f} MB")
    return 0


def record(args: argparse.Namespace, progress: bool = True) -> tuple[Path, Path]:
    """Replay, record and write both files; returns (DIR/<name>.viser, DIR/<name>.html)."""
    import viser

    from app.studio.camera import extent_of, orbit, top_down
    from app.studio.capture import FixedReplay, capture_frame
    from app.studio.demo_page import DemoInfo, demo_html, params_rows, template_text
    from app.studio.layer_menu import LayerOffer, legend_rows
    from app.studio.panel import quietly
    from app.studio.registry import LAYERS
    from app.studio.status_labels import StatusLabels

    template_text()  # before the replay: a missing template fails now, not after minutes of recording
    if args.backend is None:  # the one the map and the log fit (app/backend_choice.py), named on the page
        args = argparse.Namespace(**{**vars(args), "backend": backend_for(None, args.map, args.log)})
    session = open_session(
        args.log,
        map_path=args.map,
        backend=args.backend,
        params_path=args.params,
        overrides=args.set,
        seed=args.seed,
        max_map_cells=args.max_map_cells,
    )
    out = output_folder(args.out)
    t_first = session.start + args.start
    t_last = session.end if args.end is None else min(session.end, session.start + args.end)
    if t_last <= t_first:
        from prism_loc.errors import UserError

        raise UserError(f"--start {args.start:g} / --end {args.end}: the log has {session.duration:.1f} s")
    step = args.speed / args.fps  # log s per frame
    session.run_until(t_first)

    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its URLs: nobody is to connect to this one
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        layers = [cls(server) for cls in LAYERS]
        offer, legend = LayerOffer(layers), {}  # the legend of what this backend drew, row by meaning
        labels = StatusLabels(server)
        serializer = server.get_scene_serializer()
        extent = extent_of(session.grid)
        if extent is not None:  # the studio's first view: top-down on a grid, oblique on a cloud
            view = top_down(*extent) if hasattr(session.grid, "data") else orbit(*extent)
            server.initial_camera.position, server.initial_camera.look_at = view.position, view.look_at
            server.initial_camera.fov = view.fov
        replay = FixedReplay(speed=args.speed)
        count = max(1, math.ceil((t_last - t_first) / step - 1e-9))  # frames after the first
        stamps = [min(t_first + k * step, t_last) for k in range(count + 1)]  # by index: no drift over a long log
        bar = tqdm(
            total=round(t_last - t_first, 3),
            desc="record",
            unit="s",
            file=sys.stderr,
            leave=False,
            disable=not progress,
        )
        with bar:
            for k, t in enumerate(stamps):
                if k:
                    serializer.insert_sleep((t - stamps[k - 1]) / args.speed)
                session.run_until(t)
                frame = capture_frame(session, replay)
                frame.state = decimated(frame.state, args.max_particles)
                with server.atomic(), quietly():
                    for layer in layers:
                        layer.update(frame)
                    labels.update(frame)
                for row in legend_rows(offer.update(frame), frame):
                    legend.setdefault(row[1], row)
                bar.update(round(t - t_first, 3) - bar.n)
        frames = len(stamps)
        scene = serializer.serialize()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()

    name = Path(args.log.rstrip("/")).stem or "recording"
    viser_path, html_path = out / f"{name}.viser", out / f"{name}.html"
    viser_path.write_bytes(scene)
    info = DemoInfo(
        title=f"prism_loc · {Path(args.log).name} · {args.backend}",
        summary=(
            f"{args.backend} localizing on {Path(args.map).name if args.map else 'the log’s /map'} over "
            f"{t_last - t_first:.1f} s of {Path(args.log).name} (from {args.start:g} s), played at {args.speed:g}x: "
            f"{frames} frames at {args.fps:g} fps, seed {args.seed}."
        ),
        backend=args.backend,
        params=params_rows(session.params),
        command=command_line(args),
        notes=[
            f"Particles: at most {args.max_particles} drawn per frame, a weighted subsample of the filter's "
            "(the heaviest always kept); the filter itself ran with all of them."
        ],
        legend=list(legend.values()),
    )
    html_path.write_text(demo_html(scene, info), encoding="utf-8")
    return viser_path, html_path


def decimated(state: Any, limit: int) -> Any:
    """The state with at most `limit` particles: a deterministic subsample weighted by weight.

    Systematic resampling with the fixed offset 1/2 (Thrun et al., table 4.4, with r = 1/(2 limit) instead of a
    random draw), duplicates merged: heavy particles are always kept, light ones in proportion to their weight,
    and the same state gives the same subsample. Poses are rounded to float16 (~1 cm at 25 m, 0.002 rad): the
    drawing's arrows are 25 cm long.
    """
    particles, weights = state.particles, state.weights
    if particles is None or len(particles) == 0:
        return state
    particles = np.asarray(particles, dtype=float)
    n = len(particles)
    w = np.full(n, 1.0 / n) if weights is None or len(weights) != n else np.asarray(weights, dtype=float)
    if n > limit:
        total = w.sum()
        cumulative = np.cumsum(w / total) if total > 0 else np.linspace(1.0 / n, 1.0, n)
        keep = np.unique(np.searchsorted(cumulative, (np.arange(limit) + 0.5) / limit).clip(0, n - 1))
        particles, w = particles[keep], w[keep]
    particles = particles.astype(np.float16).astype(float)  # fewer distinct bytes for zstd; drawn as float32
    changes = {"particles": particles, "weights": w}
    if state.scan_points is not None:
        changes["scan_points"] = np.asarray(state.scan_points, dtype=np.float16).astype(np.float32)
    return dataclasses.replace(state, **changes)


def command_line(args: argparse.Namespace) -> str:
    """The command that makes this recording again."""
    parts = ["python", "launch.py", "record"]
    if args.map:
        parts += ["--map", args.map]
    parts += ["--log", args.log, "--backend", args.backend]
    if args.params:
        parts += ["--params", args.params]
    for override in args.set:
        parts += ["--set", override]
    if args.seed:
        parts += ["--seed", str(args.seed)]
    if args.start:
        parts += ["--start", f"{args.start:g}"]
    if args.end is not None:
        parts += ["--end", f"{args.end:g}"]
    parts += ["--speed", f"{args.speed:g}", "--fps", f"{args.fps:g}", "--max-particles", str(args.max_particles)]
    parts += ["--out", args.out]
    return shlex.join(parts)
