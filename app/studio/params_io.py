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
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.replay.params_files import load_params_file

MAX_UPLOAD_BYTES = 1 << 20  # a full nav2 params file is ~20 kB; anything near 1 MiB is not a parameter file
MAX_NAME_CHARS = 120


def display_name(name: str) -> str:
    """An uploaded file's name as the browser gave it, reduced to a safe base name for messages."""
    base = Path(str(name or "").replace("\\", "/")).name
    base = "".join(c for c in base if c.isprintable())[:MAX_NAME_CHARS]
    return base or "upload"


def load_params_bytes(backend: str, name: str, content: bytes) -> Any:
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
            return load_params_file(backend, path)
        except UserError as exc:
            raise UserError(str(exc).replace(str(path), shown)) from None


def params_bytes(params: Any, backend: str, nav2: bool = False) -> bytes:
    """Ours (loads back equal) or nav2's `amcl:` YAML (only the parameters nav2 knows), for a download."""
    nav2_node = backend_spec(backend).nav2_node
    if nav2 and nav2_node is None:
        raise UserError(f"backend {backend} has no nav2 parameter file; save ours instead")
    with tempfile.TemporaryDirectory(prefix="prism-loc-download-") as folder:
        path = Path(folder) / "params.yaml"
        if nav2:
            P.dump_nav2_yaml(params, path, nav2_node=nav2_node)
        else:
            P.dump_yaml(params, path, backend=backend)
        return path.read_bytes()
