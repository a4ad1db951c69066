"""Physical values ⇄ 16-bit registers, and grouping registers into as few requests as Modbus allows."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hal.errors import BadReply, HalError

#: Modbus limits per request (the PDU is at most 253 bytes).
MAX_READ_REGISTERS = 125
MAX_WRITE_REGISTERS = 123

_RANGES = {
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "float32": (-3.4e38, 3.4e38),
}


def raw_range(data_type: str) -> tuple[float, float]:
    """The smallest and largest raw value a data type holds."""
    return _RANGES[data_type]


def encode(value: float, data_type: str, scale: float, offset: float, word_order: str = "big") -> list[int]:
    """Registers (each 0..65535) holding ``value`` (physical units) as ``(value - offset) / scale``."""
    if not math.isfinite(value):
        raise HalError(f"cannot encode {value!r}: setpoints must be finite numbers")
    raw = (value - offset) / scale
    lo, hi = _RANGES[data_type]
    if data_type == "float32":
        words = list(struct.unpack(">HH", struct.pack(">f", raw)))
    else:
        n = round(raw)
        if not lo <= n <= hi:
            raise HalError(f"{value} does not fit {data_type} with scale {scale}, offset {offset}")
        if data_type in ("int16", "uint16"):
            return [n & 0xFFFF]
        u = n & 0xFFFFFFFF
        words = [u >> 16, u & 0xFFFF]
    return words if word_order == "big" else words[::-1]


def decode(
    registers: Sequence[int], data_type: str, scale: float, offset: float, word_order: str = "big"
) -> float:
    """The physical value held in ``registers`` (1 or 2 words); :class:`BadReply` if they make no sense."""
    for r in registers:
        if not 0 <= r <= 0xFFFF:
            raise BadReply(f"register value {r} is not a 16-bit word")
    if data_type in ("int16", "uint16"):
        (r,) = registers
        raw = r - 0x10000 if data_type == "int16" and r >= 0x8000 else r
    else:
        hi, lo = (registers[0], registers[1]) if word_order == "big" else (registers[1], registers[0])
        u = (hi << 16) | lo
        if data_type == "float32":
            raw = struct.unpack(">f", struct.pack(">I", u))[0]
            if not math.isfinite(raw):
                raise BadReply(f"float32 registers {list(registers)} hold {raw}, not a pressure")
        else:
            raw = u - (1 << 32) if data_type == "int32" and u >= 0x80000000 else u
    return raw * scale + offset


@dataclass(frozen=True)
class Span:
    """A value's registers: ``start`` and ``count`` words; ``key`` says whose they are."""

    start: int
    count: int
    key: object


@dataclass(frozen=True)
class Batch:
    """One request: ``count`` registers from ``start``, covering ``spans``."""

    start: int
    count: int
    spans: tuple[Span, ...]


def plan_batches(spans: Sequence[Span], max_count: int) -> list[Batch]:
    """Merge spans that touch into as few requests as possible, none longer than ``max_count``.

    Only touching spans are merged: a gap may hold addresses the device does not implement, and
    reading them would earn an exception reply.
    """
    out: list[Batch] = []
    current: list[Span] = []
    for span in sorted(spans, key=lambda s: s.start):
        if current:
            start = current[0].start
            end = current[-1].start + current[-1].count
            if span.start == end and span.start + span.count - start <= max_count:
                current.append(span)
                continue
            out.append(Batch(start, end - start, tuple(current)))
        current = [span]
    if current:
        start = current[0].start
        end = current[-1].start + current[-1].count
        out.append(Batch(start, end - start, tuple(current)))
    return out


class ChannelCodec:
    """Encodes and decodes all channels at once, with a fast path when every channel is one 16-bit word.

    ``channels`` are :class:`hal.config.Channel` objects, in the order of the value arrays. Plain Python
    beats numpy on nine numbers, and this runs twice per control cycle.
    """

    def __init__(self, channels: Sequence) -> None:
        self.channels = tuple(channels)
        self.simple = all(c.data_type in ("int16", "uint16") for c in self.channels)
        self._params = [(c.scale, c.offset, c.data_type == "int16") for c in self.channels]

    def encode(self, values: np.ndarray) -> list[list[int]]:
        """Words per channel for ``values`` (physical units)."""
        if self.simple:
            out = []
            for v, (scale, offset, signed) in zip(values.tolist(), self._params, strict=True):
                raw = round((v - offset) / scale)
                if not (-32768 <= raw <= 32767 if signed else 0 <= raw <= 65535):
                    break
                out.append([raw & 0xFFFF])
            else:
                return out
        return [
            encode(float(v), c.data_type, c.scale, c.offset, c.word_order)
            for v, c in zip(values, self.channels, strict=True)
        ]

    def decode(self, words: Sequence[Sequence[int]]) -> np.ndarray:
        """Physical values (len(channels),) from words per channel."""
        if self.simple:
            out = []
            for w, (scale, offset, signed) in zip(words, self._params, strict=True):
                (r,) = w
                if not 0 <= r <= 0xFFFF:
                    raise BadReply(f"register value {r} is not a 16-bit word")
                out.append((r - 0x10000 if signed and r >= 0x8000 else r) * scale + offset)
            return np.array(out)
        return np.array(
            [
                decode(w, c.data_type, c.scale, c.offset, c.word_order)
                for w, c in zip(words, self.channels, strict=True)
            ]
        )
