"""The folder a command writes its files into (`simulate2d --out`, `evaluate --out`), created on demand.

A path that is a file, lies under a file, or cannot be created is the user's input, so it is a one-line
`UserError` naming the option and the path instead of an OSError traceback.
"""

from __future__ import annotations

from pathlib import Path

from prism_loc.errors import UserError


def output_folder(path: str | Path, option: str = "--out") -> Path:
    """`path` as an existing folder (created with its parents if missing); UserError naming `option` if it cannot be."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{option} {folder}: is a file, expected a folder (it is created if missing)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {folder}: cannot create the folder ({exc.strerror or exc})") from None
    return folder
