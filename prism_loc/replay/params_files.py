"""A backend's parameter file, ours or nav2's, read the same way by `evaluate`, the studio and the tests.

The format lives in `prism_loc.params` (one declaration per parameter drives it); this picks, from the
backend's registry entry, whether nav2 files apply (`nav2_node`, the ROS plumbing keys they carry), and names
the file in every error.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError


def load_params_file(backend: str, path: str | Path) -> Any:
    """Our parameter file (`backend:` + `params:`) or, for a backend with nav2 parameters, nav2's
    (`amcl: ros__parameters:`)."""
    spec = backend_spec(backend)
    path = Path(str(path).strip()).expanduser()
    try:
        return P.load_yaml(spec.Params, path, backend=backend, ignored=spec.nav2_ignored_keys, nav2_node=spec.nav2_node)
    except UserError as exc:
        # cross-field checks run in the dataclass and do not know the file: name it
        if str(path) in str(exc):
            raise
        raise UserError(f"{path}: {exc}") from None


def backend_params(backend: str, path: str | Path | None = None, overrides: Iterable[str] = ()) -> Any:
    """The backend's defaults or its parameter file, then `key=value` overrides (as `--set` gives them)."""
    params = backend_spec(backend).Params() if path is None else load_params_file(backend, path)
    overrides = list(overrides)
    return P.with_overrides(params, overrides) if overrides else params
