"""Named reconstruction methods: how a follower turns acceleration samples into a path.

A method is a codec (what goes on the wire) plus an integrator (what the
follower does with it):

========= =========================================== ===================== ==========
name      codec                                       integrator            units
========= =========================================== ===================== ==========
paper     n-star, float magnitudes, no feedback       Algorithm 1 (one sum, normalised
                                                      then per-axis max)
verlet    n-star, 8-bit magnitudes, no feedback       velocity Verlet       metres
shaped    n-star, 8-bit magnitudes, error feedback    velocity Verlet       metres
========= =========================================== ===================== ==========

``shaped`` is the default: it is the only one whose error does not grow with
the length of the run. ``verlet`` is there to show what the quantiser alone
does when its errors are integrated twice.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec, Symbols
from agents.reconstruct import integrate, normalise_axes, paper_path

DEFAULT_METHOD = "shaped"


@dataclass(frozen=True)
class Reconstruction:
    """What a method recovered from a stream of samples.

    Attributes:
        method: the method's name.
        symbols: what went on the wire.
        decoded: ``(m, 2)`` the samples as the follower decodes them.
        path: ``(m, 2)`` the reconstructed path.
        velocity: ``(m, 2)`` the reconstructed velocity, or ``None`` (``paper``).
        normalised: whether ``path`` is unitless (per-axis normalised) or metres.
    """

    method: str
    symbols: Symbols
    decoded: NDArray[np.float64]
    path: NDArray[np.float64]
    velocity: NDArray[np.float64] | None
    normalised: bool


@dataclass(frozen=True)
class Method:
    """A codec and an integrator under one name."""

    name: str
    codec: StarCodec
    integrator: str  # "paper" or "verlet"
    summary: str

    def run(
        self,
        t: ArrayLike,
        accel: ArrayLike,
        v0: ArrayLike = (0.0, 0.0),
        normalize_input: bool = False,
    ) -> Reconstruction:
        """Encode ``accel`` (sampled at ``t``), decode it, and integrate it.

        Args:
            t: ``(m,)`` increasing sample times, seconds (``paper`` ignores them).
            accel: ``(m, 2)`` accelerations, m/s².
            v0: initial velocity for the Verlet integrator (``paper`` ignores it).
            normalize_input: for ``paper``, the paper's per-axis input normalisation.
        """
        a = np.asarray(accel, dtype=np.float64)
        if normalize_input:
            a = normalise_axes(a)
        symbols = self.codec.encode(a)
        decoded = self.codec.decode(symbols)
        if self.integrator == "paper":
            return Reconstruction(self.name, symbols, decoded, paper_path(decoded), None, True)
        path, velocity = integrate(t, decoded, v0=v0)
        return Reconstruction(self.name, symbols, decoded, path, velocity, False)


METHODS: dict[str, Method] = {
    "paper": Method(
        "paper",
        StarCodec(bits=None),
        "paper",
        "Algorithm 1 as printed: one sum of mx·e_r, each axis over its max",
    ),
    "verlet": Method(
        "verlet", StarCodec(), "verlet", "3+8-bit symbols integrated twice (velocity Verlet), no feedback"
    ),
    "shaped": Method(
        "shaped",
        StarCodec(feedback=True),
        "verlet",
        "3+8-bit noise-shaped symbols integrated twice (velocity Verlet)",
    ),
}
"""The methods by name; ``shaped`` is the default."""


def get_method(name: str, directions: int | None = None, bits: int | None = None) -> Method:
    """Look a method up by name, optionally with another star size or magnitude width.

    Raises:
        KeyError: naming the known methods, if ``name`` is not one.
    """
    if name not in METHODS:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    method = METHODS[name]
    changes: dict[str, int] = {}
    if directions is not None:
        changes["directions"] = directions
    if bits is not None and method.codec.bits is not None:
        changes["bits"] = bits
    return replace(method, codec=replace(method.codec, **changes)) if changes else method
