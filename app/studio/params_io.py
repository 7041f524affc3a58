"""Parameter files for the studio: the command line's file, uploads from the page, downloads to it.

The formats themselves live in `prism_loc.params` (one declaration per parameter drives them); this module
only picks the backend's loader and turns uploads / downloads into bytes. The page never names a server
path: it uploads a file (at most MAX_UPLOAD_BYTES, parsed by the same loader as a file on disk, with its
limits on YAML aliases and nesting) and downloads ours or nav2's YAML; nothing here writes a user's file.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from prism_loc import params as P
from prism_loc.errors import UserError

NAV2_NODE = "amcl"  # the node whose `ros__parameters` a nav2 params file holds for us
MAX_UPLOAD_BYTES = 1 << 20  # a full nav2 params file is ~20 kB; anything near 1 MiB is not a parameter file
MAX_NAME_CHARS = 120


def display_name(name: str) -> str:
    """An uploaded file's name as the browser gave it, reduced to a safe base name for messages."""
    base = Path(str(name or "").replace("\\", "/")).name
    base = "".join(c for c in base if c.isprintable())[:MAX_NAME_CHARS]
    return base or "upload"


def _plumbing_keys() -> frozenset[str]:
    """ROS node plumbing (use_sim_time, ...) that nav2 files carry; the list lives with laser2d's params."""
    from prism_loc.laser2d.params import NAV2_IGNORED_KEYS

    return NAV2_IGNORED_KEYS


def load_params(backend: str, params_type: type, path: str | Path) -> Any:
    """Our parameter file (`backend:` + `params:`) or a nav2 params file (`amcl: ros__parameters:`)."""
    path = Path(str(path).strip()).expanduser()
    try:
        return P.load_yaml(params_type, path, backend=backend, ignored=_plumbing_keys(), nav2_node=NAV2_NODE)
    except UserError as exc:
        # cross-field checks run in the dataclass and do not know the file: name it
        if str(path) in str(exc):
            raise
        raise UserError(f"{path}: {exc}") from None


def load_params_bytes(backend: str, params_type: type, name: str, content: bytes) -> Any:
    """An uploaded parameter file: written to a private temporary file so the loader's messages name it."""
    shown = display_name(name)
    if not content:
        raise UserError(f"{shown}: the uploaded file is empty")
    if len(content) > MAX_UPLOAD_BYTES:
        raise UserError(f"{shown}: {len(content)} bytes uploaded; a parameter file is at most {MAX_UPLOAD_BYTES} bytes")
    with tempfile.TemporaryDirectory(prefix="prism-loc-upload-") as folder:
        path = Path(folder) / "params.yaml"  # never the browser's name: it only labels messages
        path.write_bytes(content)
        try:
            return load_params(backend, params_type, path)
        except UserError as exc:
            raise UserError(str(exc).replace(str(path), shown)) from None


def params_bytes(params: Any, backend: str, nav2: bool = False) -> bytes:
    """Ours (loads back equal) or nav2's `amcl:` YAML (only the parameters nav2 knows), for a download."""
    with tempfile.TemporaryDirectory(prefix="prism-loc-download-") as folder:
        path = Path(folder) / "params.yaml"
        if nav2:
            P.dump_nav2_yaml(params, path, nav2_node=NAV2_NODE)
        else:
            P.dump_yaml(params, path, backend=backend)
        return path.read_bytes()
