"""The folders the page may open maps and logs from, and the choices it is offered there.

The page never sends a server path. It picks from a list the server made by looking under the data roots
(`--data-root`, repeated; default: the folders of the map and log given on the command line), and the
server maps the picked label back to the path it listed. A label it did not list is refused, and every
listed path is resolved (symlinks followed) and must stay under its root, so a link inside a root that
points elsewhere is not offered either. What a picked file points to is confined the same way when it is
opened: a map.yaml's `image` and the files a rosbag2 `metadata.yaml` lists (`map_files`, `log_files`) must
resolve under a root too (`image: /etc/x.pgm` or `../outside/x.mcap` is refused). Only regular files are
offered: a FIFO named x.mcap would block the reader forever.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prism_loc.errors import UserError
from prism_loc.io.log_reader import log_files
from prism_loc.maps.load import map_files

MAP_SUFFIXES = (".yaml", ".yml", ".pcd")
LOG_SUFFIXES = (".mcap", ".db3", ".bag")
MAX_DEPTH = 3  # folders below a root that are searched
MAX_CHOICES = 500  # per kind; a root like $HOME must not make the page list a million files
MAP_YAML_PROBE_BYTES = 4096  # a Nav2 map.yaml names its image near the top; parameter YAMLs do not


def _is_map_yaml(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(MAP_YAML_PROBE_BYTES)
    except OSError:
        return False
    return b"image:" in head and b"resolution:" in head


def _is_rosbag2_folder(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


@dataclass(frozen=True)
class DataRoots:
    folders: tuple[Path, ...]
    _maps: dict[str, Path] = field(default_factory=dict, compare=False, repr=False)
    _logs: dict[str, Path] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_args(cls, data_roots: Iterable[str], source: Any) -> DataRoots:
        """`--data-root` folders as given (each must exist), else the folders of the source's map and log."""
        folders = []
        for given in data_roots:
            folder = Path(given).expanduser()
            if not folder.is_dir():
                raise UserError(f"--data-root {given}: not a folder")
            folders.append(folder)
        return cls.of(folders) if folders else cls.around(source)

    @classmethod
    def around(cls, source: Any) -> DataRoots:
        """The folders holding the source's map and log (a rosbag2 folder's parent)."""
        folders = []
        for path in (getattr(source, "map_path", None), getattr(source, "log_path", None)):
            if path:
                folders.append(Path(path).expanduser().resolve().parent)
        return cls.of(folders)

    @classmethod
    def of(cls, folders: Iterable[Path]) -> DataRoots:
        unique = tuple(dict.fromkeys(Path(f).expanduser().resolve() for f in folders))
        roots = cls(unique)
        roots.rescan()
        return roots

    # --- what the page is offered --------------------------------------------------------------------
    def rescan(self) -> None:
        maps: dict[str, Path] = {}
        logs: dict[str, Path] = {}
        for root in self.folders:
            for path in self._walk(root):
                label = self._label(root, path)
                if path.is_dir():
                    if _is_rosbag2_folder(path) and len(logs) < MAX_CHOICES:
                        logs[label] = path
                elif not path.is_file():
                    continue  # a FIFO, socket or device
                elif path.suffix.lower() in LOG_SUFFIXES and len(logs) < MAX_CHOICES:
                    logs[label] = path
                elif path.suffix.lower() in MAP_SUFFIXES and len(maps) < MAX_CHOICES:
                    if path.suffix.lower() == ".pcd" or _is_map_yaml(path):
                        maps[label] = path
        self._maps.clear()
        self._maps.update(sorted(maps.items()))
        self._logs.clear()
        self._logs.update(sorted(logs.items()))

    @property
    def map_labels(self) -> tuple[str, ...]:
        return tuple(self._maps)

    @property
    def log_labels(self) -> tuple[str, ...]:
        return tuple(self._logs)

    def map_path(self, label: str) -> Path:
        path = self._pick(self._maps, label, "Map")
        self._confine(map_files(path), label, "Map")
        return path

    def log_path(self, label: str) -> Path:
        path = self._pick(self._logs, label, "Log")
        self._confine(log_files(path), label, "Log")
        return path

    def label_of(self, path: str | None) -> str | None:
        """The label of a path given on the command line, if it is one of the listed choices."""
        if not path:
            return None
        resolved = Path(path).expanduser().resolve()
        for choices in (self._maps, self._logs):
            for label, listed in choices.items():
                if listed == resolved:
                    return label
        return None

    # --- internals --------------------------------------------------------------------------------------
    def _pick(self, choices: dict[str, Path], label: str, what: str) -> Path:
        path = choices.get(str(label))
        if path is None:
            raise UserError(f"{what}: {str(label)[:200]!r} is not one of the files under the data roots")
        if not self._inside(path):
            raise UserError(f"{what}: {label} is no longer under the data roots")
        return path

    def _confine(self, files: list[Path], label: str, what: str) -> None:
        """Every file that opening `label` reads must be under the roots too (what it names, symlinks followed)."""
        for path in files[1:]:
            if not self._inside(path):
                raise UserError(f"{what}: {label} names {self.shown(path)}, which is not under the data roots")

    def shown(self, path: str | Path) -> str:
        """`path` as the page may show it: relative to its data root (as labelled), else only its file name;
        the server's absolute paths stay on the server."""
        try:
            resolved = Path(path).expanduser().resolve()
        except (OSError, RuntimeError, ValueError):
            return Path(path).name
        for root in self.folders:
            if resolved == root or resolved.is_relative_to(root):
                return self._label(root, resolved)
        return Path(path).name

    def redacted(self, text: str) -> str:
        """`text` (an error line, a command) with each data root's absolute path replaced by its label prefix:
        the page shows paths relative to their root, never where the server keeps them."""
        for root in sorted(self.folders, key=lambda f: len(str(f)), reverse=True):
            prefix = f"{root.name}/" if len(self.folders) > 1 else ""
            text = text.replace(f"{root}/", prefix).replace(str(root), root.name)
        return text

    def _inside(self, path: Path) -> bool:
        resolved = path.resolve()
        return any(resolved == root or resolved.is_relative_to(root) for root in self.folders)

    def _label(self, root: Path, path: Path) -> str:
        relative = path.relative_to(root).as_posix()
        return f"{root.name}/{relative}" if len(self.folders) > 1 else relative

    def _walk(self, root: Path) -> Iterable[Path]:
        """Files and folders under `root`, MAX_DEPTH deep, hidden ones skipped, symlinks out of it dropped."""
        base_depth = len(root.parts)
        for folder, dirs, files in os.walk(root, followlinks=False):
            here = Path(folder)
            depth = len(here.parts) - base_depth
            dirs[:] = sorted(d for d in dirs if not d.startswith(".")) if depth < MAX_DEPTH else []
            for name in sorted(dirs) + sorted(files):
                if name.startswith("."):
                    continue
                path = here / name
                if self._inside(path):
                    yield path
