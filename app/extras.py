"""The optional extras of pyproject.toml and the one line that says which to install when a module of one is missing.

A command that needs an extra checks for it before it starts (`require`), so a missing package is one line and exit
2 (app/entry.py) before any file is written; `missing_extra` turns any other ModuleNotFoundError of an extra's module
into the same line, so no command shows a traceback for a package the user was never told to install.
"""

from __future__ import annotations

import importlib

from prism_loc.errors import UserError

# top-level module -> the extra of pyproject.toml's [project.optional-dependencies] that installs it
EXTRA_OF = {"open3d": "sim3d", "trimesh": "sim3d", "optuna": "tune"}


def install_hint(module: str) -> str:
    extra = EXTRA_OF[module]
    return f"the {extra} extra installs it: pip install -e '.[{extra}]'"


def require(command: str, *modules: str) -> None:
    """Import each module now; a UserError naming the first that does not import and the extra to install."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise _error(command, module, exc) from None


def missing_extra(exc: ImportError, command: str | None) -> UserError | None:
    """The one-line error for an ImportError of an extra's module (None for any other module: a bug, not a
    missing install, keeps its traceback)."""
    module = (getattr(exc, "name", None) or "").split(".")[0]
    if module not in EXTRA_OF:
        return None
    return _error(command or "prism-loc", module, exc)


def _error(command: str, module: str, exc: ImportError) -> UserError:
    if isinstance(exc, ModuleNotFoundError):
        return UserError(f"{command} needs {module}, which is not installed; {install_hint(module)}")
    # installed but broken (a missing system library): say why, in its words
    return UserError(f"{command} needs {module}, which does not import here ({exc}); {install_hint(module)}")
