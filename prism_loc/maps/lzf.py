"""LZF, the compression of PCD's binary_compressed data (Lehmann's liblzf, lzf_d.c / lzf_c.c).

A control byte c < 32 starts a run of c + 1 literal bytes; otherwise the top 3 bits are a length (7 = read
one more length byte), the low 5 bits and the next byte an offset back into the output; the copy is
length + 2 bytes and may overlap what it writes.
"""

from __future__ import annotations

MAX_EXPANSION = 88  # a 3-byte LZF back reference expands to at most 264 bytes (lzf_d.c), literals less


def lzf_decompress(data: bytes, raw_size: int) -> bytes:
    """Decompress an LZF stream that must expand to exactly `raw_size` bytes (ValueError otherwise)."""
    out = bytearray(raw_size)
    ip = op = 0
    end = len(data)
    try:
        while ip < end:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:
                length = ctrl + 1
                if ip + length > end or op + length > raw_size:
                    raise ValueError("literal run past the end")
                out[op : op + length] = data[ip : ip + length]
                ip += length
                op += length
                continue
            length = ctrl >> 5
            if length == 7:
                length += data[ip]
                ip += 1
            ref = op - ((ctrl & 0x1F) << 8) - data[ip] - 1
            ip += 1
            length += 2
            if ref < 0 or op + length > raw_size:
                raise ValueError("back reference outside the output")
            if ref + length <= op:
                out[op : op + length] = out[ref : ref + length]
            else:  # the copy overlaps its source: it repeats the last (op - ref) bytes
                pattern = bytes(out[ref:op])
                out[op : op + length] = (pattern * (length // len(pattern) + 1))[:length]
            op += length
    except IndexError:
        raise ValueError("stream ends inside a back reference") from None
    if op != raw_size:
        raise ValueError(f"stream expands to {op} bytes, header says {raw_size}")
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """A greedy LZF compressor (3-byte hash of the last position, as lzf_c.c); slow, for writing test files."""
    out = bytearray()
    last_seen: dict[bytes, int] = {}
    n = len(data)
    literal_start = i = 0

    def flush_literals(stop: int) -> None:
        start = literal_start
        while start < stop:
            run = min(32, stop - start)
            out.append(run - 1)
            out.extend(data[start : start + run])
            start += run

    while i + 2 < n:
        key = data[i : i + 3]
        ref = last_seen.get(key)
        last_seen[key] = i
        if ref is None or i - ref > 8192:  # offsets are 13 bits: 1..8192 bytes back
            i += 1
            continue
        length = 3
        longest = min(264, n - i)  # lengths are 3 bits + one byte: 3..264
        while length < longest and data[ref + length] == data[i + length]:
            length += 1
        flush_literals(i)
        offset, code = i - ref - 1, length - 2
        if code < 7:
            out.append((code << 5) | (offset >> 8))
        else:
            out.extend(((7 << 5) | (offset >> 8), code - 7))
        out.append(offset & 0xFF)
        i += length
        literal_start = i
    flush_literals(n)
    return bytes(out)
