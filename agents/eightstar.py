"""The eight-star codec: one compass direction and one magnitude per acceleration sample.

The reference paper's Algorithm 1 projects each acceleration sample ``a`` on the
basis ``e_k = (cos 2πk/n, sin 2πk/n)`` (``n = 8``: e0..e7, 45° apart), sends the
index ``r = argmax_k a·e_k`` and the value ``mx = max_k a·e_k``; the receiver reads
the sample back as ``mx·e_r``. That decoded vector is the orthogonal projection of
``a`` on the chosen ray, so one symbol can be off by up to ``|a|·sin(π/n)``
(38 % of the sample at 22.5° from a ray, for ``n = 8``).

This module adds what a live link needs around that idea:

* magnitudes quantised to ``bits`` over ``0..full_scale`` (default 8 bits over
  0..2 g), so a sample costs ``log2(n) + bits`` bits (3 + 8 by default);
* **error feedback** (first-order noise shaping): the encoder adds what the
  previous symbol failed to express to the next sample before quantising, so
  the running (trapezoidal) sum of decoded samples, which is the velocity the
  follower integrates, stays within one quantum of the same sum of the inputs
  instead of drifting (:meth:`StarCodec.feedback_bound`);
* a batch API (arrays of samples) and a streaming API (one sample at a time),
  both the same compiled loop (:mod:`agents.stream_kernels`), so they give
  bit-identical results.

Everything is numpy and one numba loop: this is leader-side code that could run on a robot.

Example:
    >>> import numpy as np
    >>> codec = StarCodec(bits=None)          # the paper's float magnitudes
    >>> sym = codec.encode(np.array([[1.0, 1.0], [0.0, -2.0]]))
    >>> sym.direction.tolist(), np.round(sym.magnitude, 4).tolist()
    ([1, 6], [1.4142, 2.0])
    >>> np.round(codec.decode(sym), 4).tolist()
    [[1.0, 1.0], [0.0, -2.0]]
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

STANDARD_GRAVITY = 9.80665
"""m/s² per g; the IMU range and the codec's full scale are quoted in g."""


@functools.cache
def star_basis(directions: int = 8) -> NDArray[np.float64]:
    """Return the unit vectors ``e_k = (cos 2πk/n, sin 2πk/n)`` as an ``(n, 2)`` array.

    Cached and read-only. Components that are 0, ±√2/2 or ±1 in exact
    arithmetic are set to exactly those values (``cos π/2`` is not 0 in floating
    point, and ``sin π/4`` is one ulp below ``√2/2``), so the eight-direction
    basis equals the paper's literal table (``i``, ``(√2/2)(i + j)``, ``j``, ...)
    and ties break the same way.

    >>> star_basis(4).tolist()
    [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
    """
    if directions < 3:
        raise ValueError(f"directions must be at least 3, got {directions}")
    angle = 2.0 * np.pi * np.arange(directions) / directions
    basis = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    for exact in (0.0, np.sqrt(2.0) / 2.0, 1.0):  # the paper's literal values, not cos/sin's
        near = np.isclose(np.abs(basis), exact, rtol=0.0, atol=1e-12)
        basis[near] = np.copysign(exact, basis[near])
    basis += 0.0  # no negative zeros
    basis.flags.writeable = False  # cached and shared: nobody may change it
    return basis


@dataclass(frozen=True)
class Symbols:
    """Encoded samples: the direction index and the magnitude of each.

    Attributes:
        direction: ``r``, index of the chosen basis vector, shape ``(m,)``.
        magnitude: decoded magnitude in the input's units (m/s²), shape ``(m,)``;
            for a quantising codec it is ``level · step``.
        level: the integer magnitude code sent on the wire, or ``None`` for a
            codec with float magnitudes (the paper's).
    """

    direction: NDArray[np.int64]
    magnitude: NDArray[np.float64]
    level: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.direction)


@dataclass(frozen=True)
class StarCodec:
    """Configuration of an n-star codec; encodes and decodes acceleration samples.

    Args:
        directions: number of rays ``n`` (8 in the paper; 16 or 32 to study
            the trade between bits and fidelity). A power of two packs densely.
        bits: magnitude bits; ``None`` keeps float magnitudes, as the paper does.
        full_scale: largest magnitude a symbol can carry, in m/s² (2 g, the
            range of the paper's MPU-6050 setting).
        feedback: carry each symbol's residual into the next sample (noise
            shaping); see :meth:`feedback_bound` for the guarantee.
    """

    directions: int = 8
    bits: int | None = 8
    full_scale: float = 2.0 * STANDARD_GRAVITY
    feedback: bool = False

    def __post_init__(self) -> None:
        if self.directions < 3:
            raise ValueError(f"directions must be at least 3, got {self.directions}")
        if self.bits is not None and not 1 <= self.bits <= 16:
            raise ValueError(f"bits must be in 1..16 or None, got {self.bits}")
        if not self.full_scale > 0:
            raise ValueError(f"full_scale must be positive, got {self.full_scale}")

    @property
    def basis(self) -> NDArray[np.float64]:
        """The ``(n, 2)`` unit vectors of the star."""
        return star_basis(self.directions)

    @property
    def levels(self) -> int | None:
        """Largest magnitude code, ``2**bits - 1``, or ``None`` for float magnitudes."""
        return None if self.bits is None else (1 << self.bits) - 1

    @property
    def step(self) -> float:
        """Magnitude quantum in m/s² (0 for float magnitudes)."""
        return 0.0 if self.levels is None else self.full_scale / self.levels

    @property
    def bits_per_sample(self) -> float:
        """Wire cost of one sample: ``log2(n)`` direction bits plus the magnitude bits."""
        return float(np.log2(self.directions)) + (64 if self.bits is None else self.bits)

    @property
    def shaping_radius(self) -> float:
        """Largest input magnitude for which error feedback never overloads.

        With ``s = sin(π/n)`` and quantum ``Δ``, inputs up to
        ``A = full_scale·(1 - s) - Δ/2`` keep the quantiser's input (sample plus
        carried residual) inside ``full_scale``; the feedback encoder clips larger
        inputs to this radius first. For 8 directions and 2 g it is 1.23 g, far
        above what ground robots reach. Float magnitudes never overload.
        """
        if self.levels is None:
            return float("inf")
        s = np.sin(np.pi / self.directions)
        return self.full_scale * (1.0 - s) - self.step / 2.0

    def feedback_bound(self, peak: float) -> float:
        """The "one quantum" that error feedback keeps the integrated stream within.

        The guarantee, for inputs with ``|a| ≤ peak`` (after clipping to
        :attr:`shaping_radius`) sampled at a steady rate: for every ``k``, the
        trapezoidal running sum ``T_k(x) = Σ_{j<k} (x_j + x_{j+1})/2`` of the decoded
        samples differs from that of the inputs by at most the returned ``ρ``.
        ``h·T_k`` is exactly the velocity change a Verlet decoder integrates, so the
        follower's velocity error stays below ``h·ρ`` for ever.

        Why: the residual after a symbol is ``u − mx·e_r`` where ``u`` is the sample
        plus the carried residual: a perpendicular part ``|u|·sin φ ≤ |u|·s`` and a
        rounding part ``≤ Δ/2``, so by induction ``|e| ≤ (peak + |e|)·s + Δ/2``, i.e.
        ``|e| ≤ ρ = (peak·s + Δ/2)/(1 − s)``. Telescoping gives
        ``T_k(decoded) − T_k(input) = −(e_k + c_{k−1})/2`` with ``c`` the carried
        residuals, bounded by ``ρ``. The first residual is carried at half weight
        because the trapezoid counts the first sample half; carried in full, the
        plain running sum would be within ``ρ`` but the integrated velocity would
        keep a constant offset of half the first residual, and the position would
        drift linearly. (The plain running sum is within ``1.5·ρ``.) At the largest
        admissible input ``ρ = full_scale·s + Δ/2``, the worst error one symbol can
        make at full scale.

        Args:
            peak: largest input magnitude in the sequence.
        """
        s = np.sin(np.pi / self.directions)
        peak = min(float(peak), self.shaping_radius)
        return (peak * s + self.step / 2.0) / (1.0 - s)

    def quantise(self, u: ArrayLike) -> Symbols:
        """Encode samples with no memory: projections, ``r = argmax``, ``mx = max``.

        Raises:
            ValueError: if ``u`` is not an ``(m, 2)`` array of finite samples.
        """
        return self._encode(u, feedback=False)

    def decode(self, symbols: Symbols) -> NDArray[np.float64]:
        """Return the decoded samples ``mx·e_r`` as an ``(m, 2)`` array.

        A stream that takes the samples one at a time reads ``decode(symbols).tolist()``:
        ``[ax, ay]`` pairs of Python floats, the same bits.
        """
        return symbols.magnitude[:, None] * self.basis[symbols.direction]

    def encode(self, samples: ArrayLike) -> Symbols:
        """Encode an ``(m, 2)`` array of samples; equal to streaming them one by one through a
        :class:`StarEncoder` (the same compiled loop, here over every row at once).

        Raises:
            ValueError: if ``samples`` is not an ``(m, 2)`` array of finite samples.
        """
        return self._encode(samples, self.feedback)

    def _encode(self, samples: ArrayLike, feedback: bool) -> Symbols:
        from agents import stream_kernels  # numba: imported when the codec first encodes, not with it

        a = np.asarray(samples, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"samples must have shape (m, 2), got {a.shape}")
        m = len(a)
        direction, magnitude, level = np.empty(m, dtype=np.int64), np.empty(m), np.empty(m, dtype=np.int64)
        bad = stream_kernels.encode(
            a,
            self.basis,
            self.step,
            self.levels or 0,
            feedback,
            self.shaping_radius,
            stream_kernels.feedback_state(),
            direction,
            magnitude,
            level,
        )
        if bad >= 0:
            raise ValueError(f"samples must be finite, got {a[bad].tolist()} in row {bad}")
        return Symbols(direction, magnitude, None if self.levels is None else level)

    def to_bytes(self, symbols: Symbols) -> bytes:
        """Pack quantised symbols into ``log2(n) + bits`` bits each, big-endian, zero-padded.

        >>> codec = StarCodec()
        >>> sym = codec.quantise(np.array([[1.0, 0.0], [0.0, -1.0]]))
        >>> data = codec.to_bytes(sym)
        >>> len(data)  # 2 × 11 bits
        3
        >>> back = codec.from_bytes(data, 2)
        >>> back.direction.tolist(), back.level.tolist()
        ([0, 6], [13, 13])
        """
        if symbols.level is None:
            raise ValueError("float magnitudes have no wire form; use a codec with bits")
        _, width = self._widths()
        value = 0
        for direction, level in zip(symbols.direction.tolist(), symbols.level.tolist(), strict=True):
            value = (value << width) | (direction << self.bits) | level
        total = width * len(symbols)
        pad = (-total) % 8
        return (value << pad).to_bytes((total + pad) // 8, "big")

    def from_bytes(self, data: bytes, count: int) -> Symbols:
        """Unpack ``count`` symbols written by :meth:`to_bytes`.

        Raises:
            ValueError: if ``data`` is too short, or a direction index is out of range.
        """
        if self.bits is None:
            raise ValueError("float magnitudes have no wire form; use a codec with bits")
        _, width = self._widths()
        need = (width * count + 7) // 8
        if count < 0 or len(data) != need:
            raise ValueError(f"{count} symbols need {need} bytes, got {len(data)}")
        value = int.from_bytes(data, "big") >> ((-width * count) % 8)
        words = [(value >> (width * (count - 1 - i))) & ((1 << width) - 1) for i in range(count)]
        directions = [w >> self.bits for w in words]
        # Checked on the list: np.any on the array would cost more than all the rest.
        if directions and max(directions) >= self.directions:
            raise ValueError(f"direction index out of range for {self.directions} directions")
        levels, step = self.levels, self.step
        level = [w & levels for w in words]
        # Each magnitude level·step in Python, as numpy would (an int below 2**53 is exact as a float).
        magnitude = np.array([lv * step for lv in level], dtype=np.float64)
        return Symbols(np.array(directions, dtype=np.int64), magnitude, np.array(level, dtype=np.int64))

    def _widths(self) -> tuple[int, int]:
        dbits = (self.directions - 1).bit_length()  # ceil(log2(directions)), in integers
        return dbits, dbits + int(self.bits or 0)


class StarEncoder:
    """Streaming encoder for a live leader: one sample in, one symbol out.

    Holds the residual when the codec uses error feedback; without feedback it
    is stateless and equal to :meth:`StarCodec.quantise`.

    >>> enc = StarEncoder(StarCodec(feedback=True))
    >>> enc.push([0.5, 0.2])[0]
    0
    """

    def __init__(self, codec: StarCodec) -> None:
        from agents import stream_kernels  # numba: imported when a leader first encodes, not with the brains

        self.codec = codec
        self._encode = stream_kernels.encode
        self._args = (codec.basis, codec.step, codec.levels or 0, codec.feedback, codec.shaping_radius)
        self._state = stream_kernels.feedback_state()
        # One row in, one symbol out: preallocated, so that a sample costs one call of the kernel.
        self._sample = np.empty((1, 2))
        self._direction, self._magnitude = np.empty(1, dtype=np.int64), np.empty(1)
        self._level = np.empty(1, dtype=np.int64)
        self._quantised = codec.levels is not None

    @property
    def residual(self) -> tuple[float, float]:
        """What the last symbol failed to express, carried into the next sample (error feedback)."""
        x, y, _ = self._state.tolist()
        return x, y

    def push(self, sample: ArrayLike) -> tuple[int, float, int | None]:
        """Encode one ``(ax, ay)`` sample; return ``(direction, magnitude, level)``.

        Raises:
            ValueError: if the sample is not two finite numbers (the state is then as it was).
        """
        row = self._sample
        row[0] = two_numbers(sample)
        if self._encode(row, *self._args, self._state, self._direction, self._magnitude, self._level) >= 0:
            raise ValueError(f"sample must be finite, got {tuple(row[0].tolist())}")
        level = self._level.item() if self._quantised else None
        return self._direction.item(), self._magnitude.item(), level


def two_numbers(sample: ArrayLike) -> NDArray[np.float64]:
    """``sample`` as two numbers, ``(2,)``, for a compiled loop's preallocated row (the encoder's,
    :class:`agents.reconstruct.VerletStream`'s): a single number would fill the row by broadcasting.

    Raises:
        ValueError: unless it is exactly two numbers.
    """
    pair = np.asarray(sample, dtype=np.float64)
    if pair.shape != (2,):
        raise ValueError(f"a sample is two numbers (x, y), got shape {pair.shape}")
    return pair
