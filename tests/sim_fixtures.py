"""`sim_world`: a generated world (map.yaml + drive.mcap + truth) for the tests that need one.

In a test module: `from sim_fixtures import sim_world  # noqa: F401` (pytest puts tests/ on sys.path), then
- `def test_x(sim_world)`: the default world, DEFAULTS below;
- another world: `@pytest.mark.parametrize("sim_world", [{"layout": "twin_rooms", "stand_still": 5.0}],
  indirect=True)`; any of the keys of DEFAULTS may be given;
- several worlds in one test: `make_sim_world(tmp_path_factory, duration=20.0, ...)`.
Worlds are generated once per session into tmp_path_factory and shared by every test asking for the
same arguments (a 30 s world takes about 1.5 s).
"""

from __future__ import annotations

from typing import Any

import pytest

from prism_loc.sim.simulate import SimWorld, simulate2d

DEFAULTS: dict[str, Any] = {"seed": 0, "duration": 30.0, "layout": "rooms", "scan_gap": None, "stand_still": 0.0}
_WORLDS: dict[tuple, SimWorld] = {}


def make_sim_world(tmp_path_factory: pytest.TempPathFactory, **kwargs: Any) -> SimWorld:
    """The world for DEFAULTS updated with `kwargs`, generated on first use in this session."""
    unknown = set(kwargs) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"sim_world: unknown argument(s) {sorted(unknown)}; expected some of {sorted(DEFAULTS)}")
    args = {**DEFAULTS, **kwargs}
    if args["scan_gap"] is not None:
        args["scan_gap"] = tuple(float(v) for v in args["scan_gap"])
    key = (str(tmp_path_factory.getbasetemp()), *(args[name] for name in DEFAULTS))
    if key not in _WORLDS:
        _WORLDS[key] = simulate2d(tmp_path_factory.mktemp("sim_world"), **args)
    return _WORLDS[key]


@pytest.fixture(scope="session")
def sim_world(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> SimWorld:
    return make_sim_world(tmp_path_factory, **getattr(request, "param", {}))
