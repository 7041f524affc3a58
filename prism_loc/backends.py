"""The registry of estimator backends: a name on the command line or in a params file -> its class."""

from __future__ import annotations

from prism_loc.errors import UserError
from prism_loc.laser2d.localizer import Laser2dLocalizer

BACKENDS: dict[str, type] = {"laser2d": Laser2dLocalizer}


def get_backend(name: str) -> type:
    """The Estimator class registered as `name`; a UserError lists the known ones."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise UserError(f"backend {name!r} is unknown; known backends: {', '.join(sorted(BACKENDS))}") from None
