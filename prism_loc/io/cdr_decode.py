"""A fast CDR decoder for ROS 2 messages: the same objects mcap_ros2 decodes, with numpy views for numeric arrays.

mcap_ros2 reads CDR one value at a time through Python calls (`CdrReader._unpack`: align, unpack_from, one call
per float of a 720-beam scan); a profile of `evaluate` on a 190 s office log put 58 of its 170 s there (issue 22).
This module compiles each message definition once into straight-line Python (as genpy does for ROS 1): runs of
fixed-size fields whose alignment is known at compile time become one `struct.unpack_from`, a numeric array one
`np.frombuffer` view over the message bytes (read-only; the converters copy what they keep), and `uint8[]`
stays `bytes`.

The definitions are parsed by mcap_ros2 itself (`_for_each_msgdef`, its `TimeDefinition`), so the same schemas are
accepted and the same values come out: CDR alignment as `CdrReader._align` (relative to the byte after the 4-byte
encapsulation header, an empty array not aligned), strings as `CdrReader.string` (length <= 1 is empty), bool as
`!= 0`, unknown encapsulation kinds read by their endianness bit. What this compiler does not handle (a big-endian
message, a schema it cannot compile) is decoded by mcap_ros2 (`fallback`); `tests/test_cdr_decode.py` checks both
agree on every message of the bundled samples and on cut-short bytes.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np

# CDR primitive -> (struct code, size in bytes); mcap_ros2's FIELD_PARSERS: byte is uint8, char is int8.
PRIMITIVES = {
    "bool": ("B", 1),
    "byte": ("B", 1),
    "char": ("b", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
HEADER = 4  # bytes of CDR encapsulation header; alignment counts from the byte after it


class Unsupported(Exception):
    """A definition this compiler does not handle (wstring, an unknown type): mcap_ros2 decodes it."""


def _message_class(name: str, fields: list[str]) -> type:
    return type(name, (), {"__slots__": tuple(fields), "__repr__": _repr})


def _repr(self: Any) -> str:
    return f"{type(self).__name__}({', '.join(f'{k}={getattr(self, k, None)!r}' for k in self.__slots__)})"


class _Compiler:
    """Emits one function `_T(d, o) -> (obj, o)` per message type read as an array element, and the entry point."""

    def __init__(self, msgdefs: dict[str, Any]) -> None:
        self.msgdefs = msgdefs
        self.env: dict[str, Any] = {"np": np, "_U32": struct.Struct("<I").unpack_from}
        self.functions: dict[str, str] = {}  # type key -> function name
        self.sources: list[str] = []
        self.counter = 0

    def name(self, prefix: str) -> str:
        self.counter += 1
        return f"{prefix}{self.counter}"

    def msgdef(self, ftype: Any) -> Any:
        msgdef = self.msgdefs.get(f"{ftype.pkg_name}/{ftype.type}")
        if msgdef is None:
            raise Unsupported(f"no definition of {ftype.pkg_name}/{ftype.type}")
        return msgdef

    def function_for(self, msgdef: Any) -> str:
        key = str(msgdef.base_type)
        if key not in self.functions:
            fname = self.functions[key] = self.name("_T")
            body = _Body(self)
            obj = body.new_object(msgdef)
            body.fields(msgdef, obj)
            body.flush()
            self.sources.append(f"def {fname}(d, o):\n" + body.text() + f"    return {obj}, o\n")
        return self.functions[key]

    def entry(self, msgdef: Any) -> Callable[[bytes], Any]:
        body = _Body(self, modulus=8)  # the entry starts right after the header: offset 0 of the stream
        obj = body.new_object(msgdef)
        body.fields(msgdef, obj)
        body.flush()
        source = "\n".join(self.sources) + "\ndef _decode(d):\n    o = 4\n" + body.text() + f"    return {obj}\n"
        exec(compile(source, f"<cdr {msgdef.base_type}>", "exec"), self.env)  # noqa: S102 (our own generated code)
        return self.env["_decode"]


class _Body:
    """Straight-line code of one function; tracks (o - HEADER) mod `modulus` == `residue` to align statically."""

    def __init__(self, compiler: _Compiler, modulus: int = 1) -> None:
        self.c = compiler
        self.lines: list[str] = []
        self.modulus, self.residue = modulus, 0
        self.run: list[tuple[str, str, int]] = []  # pending fixed-layout reads: (target, struct code, offset)
        self.run_size = 0
        self.bools: list[str] = []

    def text(self) -> str:
        return "".join(f"    {line}\n" for line in self.lines)

    def new_object(self, msgdef: Any) -> str:
        cls = self.c.name("C")
        self.c.env[cls] = _message_class(msgdef.msg_name, [f.name for f in msgdef.fields])
        var = self.c.name("v")
        self.lines.append(f"{var} = {cls}()")
        return var

    def align(self, size: int) -> None:
        """Pad to `size` bytes: at compile time when the offset's residue is known that far, else at run time."""
        if size == 1:
            return
        if self.modulus >= size:
            pad = -self.residue % size
            self.run_size += pad
            self.residue = (self.residue + pad) % self.modulus
            return
        self.flush()
        self.lines.append(f"o += -(o - {HEADER}) & {size - 1}")
        self.modulus, self.residue = size, 0

    def scalar(self, target: str, type_name: str) -> None:
        code, size = PRIMITIVES[type_name]
        self.align(size)
        self.run.append((target, code, self.run_size))
        self.run_size += size
        self.residue = (self.residue + size) % self.modulus
        if type_name == "bool":
            self.bools.append(target)

    def flush(self) -> None:
        """Emit the pending fixed-layout reads as one unpack_from, and move o past them (and their padding)."""
        if self.run:
            fmt, at = "<", 0
            for _, code, offset in self.run:
                fmt += "x" * (offset - at) + code
                at = offset + struct.calcsize("<" + code)
            unpack = self.c.name("_S")
            self.c.env[unpack] = struct.Struct(fmt).unpack_from
            targets = ", ".join(t for t, _, _ in self.run)
            self.lines.append(f"{targets}{',' if len(self.run) == 1 else ''} = {unpack}(d, o)")
            self.lines.extend(f"{t} = {t} != 0" for t in self.bools)
        if self.run_size:
            self.lines.append(f"o += {self.run_size}")
        self.run, self.run_size, self.bools = [], 0, []

    def unknown(self) -> None:
        self.flush()
        self.modulus, self.residue = 1, 0

    def length(self, ftype: Any) -> str:
        if ftype.is_fixed_size_array() and ftype.array_size is not None:
            return str(int(ftype.array_size))
        var = self.c.name("n")
        self.scalar(var, "uint32")
        self.flush()
        return var

    def fields(self, msgdef: Any, obj: str) -> None:
        if not msgdef.fields:
            self.scalar(self.c.name("_pad"), "uint8")  # ROS 2's structure_needs_at_least_one_member
        for field in msgdef.fields:
            ftype, target = field.type, f"{obj}.{field.name}"
            if not ftype.is_primitive_type():
                nested = self.c.msgdef(ftype)
                if ftype.is_array:
                    n = self.length(ftype)
                    function = self.c.function_for(nested)
                    self.unknown()
                    item = self.c.name("x")
                    self.lines += [f"{target} = []", f"for _ in range({n}):"]
                    self.lines += [f"    {item}, o = {function}(d, o)", f"    {target}.append({item})"]
                else:
                    child = self.new_object(nested)
                    self.lines.append(f"{target} = {child}")
                    self.fields(nested, child)
            elif ftype.type == "string":
                self.string(target, ftype)
            elif ftype.type not in PRIMITIVES:
                raise Unsupported(f"field {field.name}: type {ftype.type}")
            elif ftype.is_array:
                self.array(target, ftype)
            else:
                self.scalar(target, ftype.type)

    def string(self, target: str, ftype: Any) -> None:
        if ftype.is_array:
            n = self.length(ftype)
            self.unknown()
            item = self.c.name("s")
            self.lines += [f"{target} = []", f"for _ in range({n}):"]
            self.lines += [f"    {line}" for line in _string_lines(item)] + [f"    {target}.append({item})"]
            return
        n = self.c.name("n")
        self.scalar(n, "uint32")
        self.flush()
        self.lines += _string_lines(target, n)
        self.unknown()

    def array(self, target: str, ftype: Any) -> None:
        code, size = PRIMITIVES[ftype.type]
        n = self.length(ftype)
        self.unknown()
        if ftype.type in ("byte", "uint8"):  # mcap_ros2: a bytes slice, cut short at the end of the data
            self.lines += [f"{target} = d[o:o + {n}]", f"o += {n}"]
            return
        dtype = np.dtype("<" + code)
        self.c.env.setdefault(f"_dt{code}", dtype)
        convert = " != 0" if ftype.type == "bool" else ""
        align = f"o += -(o - {HEADER}) & {size - 1}; " if size > 1 else ""
        self.lines += [
            f"if {n}:",
            f"    {align}{target} = np.frombuffer(d, _dt{code}, {n}, o){convert}; o += {n} * {size}",
            "else:",
            f"    {target} = np.empty(0, _dt{code}){convert}",
        ]


def _string_lines(target: str, n: str | None = None) -> list[str]:
    """CdrReader.string: a uint32 length counting the NUL; 0 or 1 is the empty string."""
    lines = [] if n is not None else [f"o += -(o - {HEADER}) & 3", "n_, = _U32(d, o)", "o += 4"]
    n = n or "n_"
    return lines + [
        f"if {n} <= 1:",
        f"    {target} = ''; o += {n}",
        "else:",
        f"    {target} = d[o:o + {n} - 1].decode('utf-8'); o += {n}",
    ]


def compile_decoder(schema_name: str, schema_text: str, fallback: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """A decoder of `schema_name` messages (ros2msg `schema_text`); `fallback` (mcap_ros2's) decodes what it cannot.

    Raises Unsupported when the definition cannot be compiled (the caller then uses `fallback` alone)."""
    try:
        from mcap_ros2._dynamic import TimeDefinition, _for_each_msgdef
    except ImportError as exc:  # another mcap_ros2 layout: decode with it as it is
        raise Unsupported(f"mcap_ros2 without its message parser ({exc})") from exc
    msgdefs: dict[str, Any] = {"builtin_interfaces/Time": TimeDefinition, "builtin_interfaces/Duration": TimeDefinition}

    def keep(name: str, short_name: str, msgdef: Any) -> None:
        msgdefs[name] = msgdefs[short_name] = msgdef

    _for_each_msgdef(schema_name, schema_text, keep)
    if schema_name not in msgdefs:
        raise Unsupported(f"no definition of {schema_name} in its schema")
    fast = _Compiler(msgdefs).entry(msgdefs[schema_name])

    def decode(data: bytes) -> Any:
        if len(data) >= HEADER and data[1] & 1:  # little-endian: every ROS 2 middleware on x86 and ARM
            return fast(data)
        return fallback(data)  # big-endian, or too short for a header: mcap_ros2 reads (or refuses) it

    return decode
