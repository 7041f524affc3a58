"""Reading user files safely: a regular-file check, and one YAML loader for map.yaml and parameter files.

Map and parameter files are small, hand-written or tool-written mappings of scalars. The loader refuses,
with one `UserError` line naming the file, anything that would crash, hang or exhaust memory:
- more than `MAX_YAML_BYTES` (nav2's full nav2_params.yaml is about 12 kB, a map.yaml under 200 bytes);
- bytes that are not UTF-8 (the message gives the byte offset);
- nesting deeper than `MAX_YAML_DEPTH` (PyYAML's composer recurses once per level: RecursionError);
- aliases (`*name`). An alias bomb ("billion laughs": a 1 kB file whose anchors expand to 10^9 nodes) is
  composed by PyYAML as shared references in no time, but every walk over it (flattening parameter names,
  printing a value in an error message) never ends. ROS 2 refuses aliases in parameter files altogether
  (rcl_yaml_param_parser/src/parse.c, `YAML_ALIAS_EVENT`: "Will not support aliasing"), and map_saver
  never writes them, so we refuse them too rather than count their expansion. Anchors alone are harmless.

The checks run while PyYAML composes the document, before any object is built, so each refusal costs one
pass over at most `MAX_YAML_BYTES`.
"""

from __future__ import annotations

import os
import reprlib
import stat
from pathlib import Path
from typing import Any, BinaryIO

import yaml

from prism_loc.errors import UserError

MAX_YAML_BYTES = 1 << 20  # 1 MiB
MAX_YAML_DEPTH = 64  # nested mappings / sequences; nav2 parameter files nest 4 deep


def regular_file(path: Path, what: str, missing: str | None = None) -> Path:
    """`path` if it is a regular file (after symlinks); else a UserError: not found / is a directory / is not
    a regular file (a device, a FIFO, a socket). `what` names the file's role ("PCD file", "image");
    `missing` replaces "<what> not found" when the file does not exist."""
    try:
        mode = path.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        raise UserError(f"{path}: {missing or what + ' not found'}") from None
    except ValueError:  # an embedded NUL byte
        raise UserError(f"{shown(str(path))}: {what}: the path holds a NUL byte") from None
    except OSError as exc:  # name too long, permission denied on a folder, a symlink loop, ...
        raise UserError(f"{path}: {what}: cannot be opened ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise UserError(f"{path}: {what}: is a directory, expected a file")
    if not stat.S_ISREG(mode):
        raise UserError(f"{path}: {what}: is not a regular file (a device, pipe or socket)")
    return path


def read_bytes(path: Path, what: str, max_bytes: int | None = None, missing: str | None = None) -> bytes:
    """The bytes of a regular file; more than `max_bytes` is refused without reading the rest."""
    regular_file(path, what, missing)
    try:
        with path.open("rb") as stream:
            if max_bytes is None:
                return stream.read()
            blob = stream.read(max_bytes + 1)  # st_size may lie (procfs); read one byte more to be sure
    except OSError as exc:
        raise UserError(f"{path}: {what}: cannot be read ({exc.strerror or exc})") from None
    if len(blob) > max_bytes:
        raise UserError(f"{path}: {what}: larger than {max_bytes} bytes; this is not a {what}")
    return blob


def read_at_most(stream: BinaryIO, size: int) -> bytes:
    """Up to `size` bytes from a regular file's stream, never asking for more than the file holds:
    read(n) allocates n bytes before reading, so a header claiming 4 GB would allocate them."""
    left = os.fstat(stream.fileno()).st_size - stream.tell()
    return stream.read(max(0, min(size, left)))


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxlevel = 3
_REPR.maxlong = 40


def shown(value: Any) -> str:
    """repr(value) cut to about 60 characters per item and a few items per level, for one-line messages."""
    return _REPR.repr(value)


class _CheckedLoader(yaml.SafeLoader):
    """SafeLoader that refuses aliases and deep nesting while composing (before recursion can run away)."""

    def __init__(self, stream: str, source: str) -> None:
        super().__init__(stream)
        self.source = source
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            line = self.peek_event().start_mark.line + 1
            raise UserError(
                f"{self.source}: line {line}: YAML aliases (*name) are not accepted in map and parameter files "
                "(ROS 2 refuses them too); write the value out"
            )
        self.depth += 1
        if self.depth > MAX_YAML_DEPTH:
            line = self.peek_event().start_mark.line + 1
            raise UserError(f"{self.source}: line {line}: nested deeper than {MAX_YAML_DEPTH} levels")
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """'ParserError: expected ..., but found ... at line 2, column 1', one line."""
    name = type(exc).__name__
    if isinstance(exc, yaml.MarkedYAMLError) and (exc.problem or exc.context):
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        return f"{name}: {_one_line(exc.problem or exc.context)}{where}"
    if isinstance(exc, yaml.reader.ReaderError):
        character = exc.character if isinstance(exc.character, int) else ord(exc.character)
        return f"{name}: character #x{character:04x} at position {exc.position}: {exc.reason}"
    return f"{name}: {_one_line(str(exc))}"


def load_yaml_bytes(blob: bytes, source: str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The document in `blob` (None when empty); `source` names the file in every error."""
    if len(blob) > max_bytes:
        raise UserError(f"{source}: {len(blob)} bytes, more than {max_bytes} for a YAML map or parameter file")
    try:
        text = blob.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{source}: not UTF-8 text: byte {exc.start} is 0x{blob[exc.start]:02x}") from None
    try:
        return _load(text, source)
    except yaml.YAMLError as exc:
        raise UserError(f"{source}: not valid YAML ({_yaml_problem(exc)})") from None


def load_yaml_value(text: str, source: str) -> Any:
    """One value as a command line gives it (`--set key=VALUE`), read by the same checked loader: aliases, deep
    nesting and unconvertible numbers are a UserError naming `source`; text that is not YAML at all is returned
    as it is (the parameter's own check then says what it expected)."""
    if len(text) > MAX_YAML_BYTES:
        raise UserError(f"{source}: {len(text)} characters, more than {MAX_YAML_BYTES} for one value")
    try:
        return _load(text, source)
    except yaml.YAMLError:
        return text


def _load(text: str, source: str) -> Any:
    """The document in `text` through `_CheckedLoader`; YAMLError for text that is not YAML."""
    loader = None
    try:
        loader = _CheckedLoader(text, source)  # the reader refuses control characters here
        return loader.get_single_data()
    except (ValueError, OverflowError) as exc:  # a bad !!timestamp / !!int / !!float, a 5000-digit integer
        raise UserError(f"{source}: not valid YAML (a value cannot be converted: {_one_line(str(exc))})") from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml_file(path: str | Path, what: str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The YAML document of a file; `what` names its role in errors ("map YAML file", "parameter file")."""
    path = Path(path)
    return load_yaml_bytes(read_bytes(path, what, max_bytes), str(path), max_bytes)
