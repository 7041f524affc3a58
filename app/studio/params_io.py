"""Parameter files for the studio: load ours or nav2's, save ours or nav2's, as files or as bytes.

The formats themselves live in `prism_loc.params` (one declaration per parameter drives them); this module
only picks the backend's loader and turns uploads / downloads into files and bytes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from prism_loc import params as P
from prism_loc.errors import UserError

NAV2_NODE = "amcl"  # the node whose `ros__parameters` a nav2 params file holds for us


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
    """An uploaded parameter file: written to a temporary file so the loader's messages name it."""
    if not content:
        raise UserError(f"{name or 'upload'}: the uploaded file is empty")
    with tempfile.TemporaryDirectory(prefix="prism-loc-upload-") as folder:
        path = Path(folder) / (Path(name).name or "params.yaml")
        path.write_bytes(content)
        try:
            return load_params(backend, params_type, path)
        except UserError as exc:
            raise UserError(str(exc).replace(str(path), name or "upload")) from None


def save_params(params: Any, backend: str, path: str | Path, nav2: bool) -> Path:
    """Write ours (loads back equal) or nav2's `amcl:` file (only the parameters nav2 knows)."""
    path = Path(str(path).strip()).expanduser()
    if not path.name or path.is_dir():
        raise UserError(f"{path}: expected a file name to save the parameters to")
    if not path.parent.is_dir():
        raise UserError(f"{path}: folder {path.parent} does not exist")
    if nav2:
        P.dump_nav2_yaml(params, path, nav2_node=NAV2_NODE)
    else:
        P.dump_yaml(params, path, backend=backend)
    return path


def params_bytes(params: Any, backend: str) -> bytes:
    """Our YAML of `params`, for the download button."""
    with tempfile.TemporaryDirectory(prefix="prism-loc-download-") as folder:
        path = Path(folder) / "params.yaml"
        P.dump_yaml(params, path, backend=backend)
        return path.read_bytes()
