"""The symbol message a leader broadcasts: a few samples of one leader's stream.

Until the versioned wire format of ``comms`` lands, this fixed little layout
carries the symbols (big-endian)::

    u8  version (1)      u16 leader id      u32 sequence number
    f64 time of the first sample (s)        f64 sample period (s)
    u16 sample count     ...  packed symbols, log2(n) + bits each (StarCodec.to_bytes)

:func:`decode_symbols` raises ``ValueError`` for anything malformed, so a
follower can drop and count a bad message instead of crashing.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.eightstar import StarCodec, Symbols

VERSION = 1
_HEADER = struct.Struct(">BHIddH")


@dataclass(frozen=True)
class SymbolMessage:
    """Samples ``t0, t0 + period, ...`` of leader ``leader``'s stream, with sequence ``seq``."""

    leader: int
    seq: int
    t0: float
    period: float
    symbols: Symbols

    @property
    def times(self) -> NDArray[np.float64]:
        """The sample times."""
        return self.t0 + self.period * np.arange(len(self.symbols))


def encode_symbols(message: SymbolMessage, codec: StarCodec) -> bytes:
    """Serialise a message; ``codec`` must be the one both ends agreed on."""
    header = _HEADER.pack(
        VERSION, message.leader, message.seq, message.t0, message.period, len(message.symbols)
    )
    return header + codec.to_bytes(message.symbols)


def decode_symbols(data: bytes, codec: StarCodec) -> SymbolMessage:
    """Parse a message.

    Raises:
        ValueError: wrong version, truncated or padded data, non-finite times,
            or a symbol out of range.
    """
    if len(data) < _HEADER.size:
        raise ValueError(f"symbol message too short: {len(data)} bytes")
    version, leader, seq, t0, period, count = _HEADER.unpack_from(data)
    if version != VERSION:
        raise ValueError(f"unknown symbol message version {version}")
    if not (math.isfinite(t0) and math.isfinite(period) and period > 0):
        raise ValueError("symbol message has a non-finite time or a non-positive period")
    symbols = codec.from_bytes(data[_HEADER.size :], count)
    return SymbolMessage(leader, seq, t0, period, symbols)
