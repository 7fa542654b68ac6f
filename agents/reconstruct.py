"""Turning decoded acceleration samples back into a path, batch or streaming.

Two reconstructions live here:

* :func:`paper_path`, Algorithm 1 of the reference paper exactly as printed:
  ``P_o = P_{o-1} + mx_{o-1}·e_{r_{o-1}}`` (point ``o`` uses sample ``o − 1``),
  then each axis divided by its largest absolute value. Summing accelerations
  once gives a velocity, so what it draws is the velocity-shaped curve (the
  hodograph) of the motion, up to scale, not the position path.
* :func:`integrate`, the physically sound default: velocity Verlet
  (kick–drift–kick) over the sample times, i.e. velocity by the trapezoid rule
  and position with the ``a·h²/2`` term, second-order accurate, and the exact
  inverse of central second differences when the initial velocity is the
  central difference. The leader starts at rest unless ``v0`` is given.

The streaming classes give bit-identical results to the batch functions, so a
follower reconstructing live draws exactly what an offline analysis draws.

Example:
    >>> import numpy as np
    >>> t = np.arange(4) * 0.5
    >>> pos, vel = integrate(t, np.tile([2.0, 0.0], (4, 1)))
    >>> pos[:, 0].tolist()          # x = t² under a constant 2 m/s²
    [0.0, 0.25, 1.0, 2.25]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec, two_numbers


def load_kernels() -> None:
    """Load the stream's compiled loops now (the codec's and the integrator's,
    :mod:`agents.stream_kernels`; on a fresh install, compile them: about a second), not at the
    robot's first sample: a process paced by the wall clock (``swarm agent``) calls it before its
    clock starts."""
    from agents import stream_kernels  # noqa: F401  (numba: imported here, not with the brains)


def normalise_axes(path: ArrayLike) -> NDArray[np.float64]:
    """Divide each axis by its largest absolute value, as the paper's last step does.

    An axis that is zero throughout stays zero (the paper's ``0/0`` is undefined).

    >>> normalise_axes([[0, 0], [2, -1], [4, 0.5]]).tolist()
    [[0.0, 0.0], [0.5, -1.0], [1.0, 0.5]]
    """
    p = np.asarray(path, dtype=np.float64)
    scale = np.max(np.abs(p), axis=0)
    return p / np.where(scale > 0, scale, 1.0)


def paper_path(decoded: ArrayLike) -> NDArray[np.float64]:
    """Algorithm 1's summation and normalisation over decoded samples ``mx·e_r``.

    Args:
        decoded: ``(m, 2)`` decoded samples, in sample order.

    Returns:
        ``(m, 2)`` points, ``P_0 = 0`` and ``P_o = P_{o−1} + decoded_{o−1}``,
        each axis divided by its largest absolute value.
    """
    d = np.asarray(decoded, dtype=np.float64)
    raw = np.zeros_like(d)
    raw[1:] = np.cumsum(d[:-1], axis=0)
    return normalise_axes(raw)


def paper(accel: ArrayLike, normalize_input: bool = False) -> NDArray[np.float64]:
    """Algorithm 1 end to end: encode with float magnitudes, sum, normalise.

    Args:
        accel: ``(m, 2)`` accelerations, taken as given.
        normalize_input: first divide each input axis by its largest absolute
            value ("this second derivative is normalized using a maximum
            function"); off by default because it changes the directions.
    """
    a = np.asarray(accel, dtype=np.float64)
    if normalize_input:
        a = normalise_axes(a)
    codec = StarCodec(bits=None)
    return paper_path(codec.decode(codec.encode(a)))


def integrate(
    t: ArrayLike,
    accel: ArrayLike,
    v0: ArrayLike = (0.0, 0.0),
    p0: ArrayLike = (0.0, 0.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Integrate accelerations twice by velocity Verlet over the sample times.

    For each interval ``h = t_{k+1} − t_k``: ``v_half = v_k + a_k·h/2``,
    ``x_{k+1} = x_k + v_half·h``, ``v_{k+1} = v_half + a_{k+1}·h/2``. The period
    comes from the data, so uneven sampling (a real logger's jitter) is honoured.

    Args:
        t: ``(m,)`` strictly increasing sample times in seconds.
        accel: ``(m, 2)`` accelerations in m/s², in the frame of the output.
        v0: velocity at ``t[0]``; the leader starts at rest by default.
        p0: position at ``t[0]``.

    Returns:
        ``(positions, velocities)``, each ``(m, 2)``.
    """
    from agents import stream_kernels  # numba: imported when first integrating, not with the brains

    t = np.asarray(t, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    m = len(t)
    if t.shape != (m,) or a.shape != (m, 2):
        raise ValueError(f"t must have shape (m,) and accel (m, 2), got {t.shape} and {a.shape}")
    positions, velocities = np.empty((m, 2)), np.empty((m, 2))
    bad = stream_kernels.verlet(stream_kernels.fresh_stream(v0, p0), t, a, positions, velocities)
    if bad >= 0:
        raise ValueError(f"sample times must increase: {t[bad]} after {t[bad - 1]}")
    return positions, velocities


class PaperStream:
    """Algorithm 1 one sample at a time; :meth:`path` equals :func:`paper_path`.

    The per-axis normalisation needs the whole path, so :meth:`push` returns the
    raw (unnormalised) point and :meth:`path` normalises everything so far.
    """

    def __init__(self) -> None:
        self._raw: list[NDArray[np.float64]] = []
        self._next = np.zeros(2)

    def push(self, decoded: ArrayLike) -> NDArray[np.float64]:
        """Add one decoded sample; return the raw point it closes (``P_o`` from ``o − 1``)."""
        point = self._next
        self._raw.append(point)
        self._next = point + np.asarray(decoded, dtype=np.float64)
        return point

    def path(self) -> NDArray[np.float64]:
        """The normalised path of every sample pushed so far."""
        return normalise_axes(np.array(self._raw).reshape(-1, 2))


class VerletStream:
    """Velocity Verlet one sample at a time; matches :func:`integrate` bit for bit.

    Both are the same compiled loop (:func:`agents.stream_kernels.verlet`): :func:`integrate` runs
    it over every sample at once, :meth:`push` over one preallocated row, since a stream takes one
    two-component sample at a time (at the IMU's rate), where numpy's per-call cost would be most of
    the work. The state is the loop's: one array, ``(t, position, velocity, accel)``.
    """

    def __init__(self, v0: ArrayLike = (0.0, 0.0), p0: ArrayLike = (0.0, 0.0)) -> None:
        from agents import stream_kernels  # numba: imported when a stream is first built, not with the brains

        self._kernels = stream_kernels
        self._state = stream_kernels.fresh_stream(v0, p0)
        # One sample in: preallocated, so that a sample costs one call of the loop. The loop also
        # writes the velocity at each sample out; the state holds it, so that row is scratch.
        self._time, self._accel, self._scratch = np.empty(1), np.empty((1, 2)), np.empty((1, 2))

    @property
    def t(self) -> float | None:
        """When the last sample was taken (``None`` before the first)."""
        t = self._state.item(self._kernels.T)
        return None if math.isnan(t) else t

    @property
    def position(self) -> NDArray[np.float64]:
        """The position at the last sample, ``(2,)``; a copy."""
        return self._state[self._kernels.POSITION].copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """The velocity at the last sample, ``(2,)``; a copy."""
        return self._state[self._kernels.VELOCITY].copy()

    def push(self, t: float, decoded: ArrayLike) -> NDArray[np.float64]:
        """Add the sample taken at ``t``; return the position at ``t``.

        Raises:
            ValueError: if ``t`` does not increase (the state is then as it was), or ``decoded`` is
                not two numbers.
        """
        accel = two_numbers(decoded)
        self._time[0] = t
        self._accel[0] = accel
        position = np.empty((1, 2))  # the caller's to keep
        if self._kernels.verlet(self._state, self._time, self._accel, position, self._scratch) >= 0:
            raise ValueError(f"sample times must increase: {t} after {self.t}")
        return position[0]

    def state(self) -> tuple[float | None, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(t, position, velocity, accel)`` after the last sample, the arrays ``(2,)`` copies: all
        it needs to go on (:meth:`restore`)."""
        k, state = self._kernels, self._state.copy()
        return self.t, state[k.POSITION], state[k.VELOCITY], state[k.ACCEL]

    def restore(self, t: float, position: ArrayLike, velocity: ArrayLike, accel: ArrayLike) -> None:
        """Take over a state from :meth:`state` (another stream's, e.g. from a keyframe).

        Raises:
            ValueError: unless ``position``, ``velocity`` and ``accel`` are two numbers each.
        """
        rows = [np.reshape(np.asarray(x, dtype=np.float64), 2) for x in (position, velocity, accel)]
        k = self._kernels
        self._state[k.T] = float(t)
        self._state[k.POSITION], self._state[k.VELOCITY], self._state[k.ACCEL] = rows
