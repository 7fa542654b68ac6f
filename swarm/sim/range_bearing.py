"""A range-and-bearing sensor on every robot: who each robot sees, how far, in which direction.

Modelled in the manner of ARGoS's ``range_and_bearing`` sensor and medium
(Pinciroli et al., *ARGoS: a modular, parallel, multi-engine simulator for
multi-robot systems*, Swarm Intelligence 6(4), 2012): a robot reads another
robot when it is within ``max_range`` and the straight line between their
centres is not blocked; each such reading is lost with a fixed probability
(ARGoS's ``packet_drop_prob``), and the kept ones carry noise. ARGoS adds one
random vector to the relative position; here the range and the bearing have
noise of their own, as the real devices do:

* range: ``r·exp(σ_log·z₁) + σ·z₂`` (clipped at 0): additive for a time-of-flight
  ranger (UWB), multiplicative for one that infers range from received power
  (the e-puck's infrared board);
* bearing: ``+ σ_b·z₃``, in the observer's body frame, wrapped to ``(−π, π]``.

Line of sight is blocked by fixed circles and convex polygons (the world's
obstacles) and by the discs of the other robots (ARGoS's medium checks
occlusions by ray cast the same way). Occlusion is symmetric: if ``i`` sees
``j``, ``j`` sees ``i``; losses and noise are drawn for each direction.

Presets (numbers and sources in ``docs/sensing.md``):

* ``perfect``: no noise, no loss, unlimited range; occlusion still applies.
* ``typical``: a UWB two-way-ranging module of the Decawave DWM1000 class
  (ranging precision ±10 cm in its datasheet, read here as one σ), 20 m range,
  5 % of readings lost, and a 5° bearing σ as from a phase-difference-of-arrival
  antenna pair (range, loss and bearing figures are our assumptions).
* ``epuck``: the e-puck range-and-bearing board (Gutiérrez et al., ICRA 2009):
  80 cm range, range inferred from received infrared power with a spread of
  ``σ_log ≈ 0.7`` (worked out from the real-robot measurements in the ARGoS
  e-puck plugin), 85 % loss (the rate ARGoS e-puck experiments configure).

Example: three robots in a row; the middle one hides the ends from each other:

    >>> poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi], [2.0, 0.0, 0.0]])
    >>> seen = sense(RangeBearingConfig.perfect(), poses, [0.2, 0.2, 0.2], np.random.default_rng(0))
    >>> seen.observer.tolist(), seen.target.tolist()
    ([0, 1, 1, 2], [1, 0, 2, 1])
    >>> np.round(seen.bearing, 6).tolist()  # robot 1 faces −x: robot 0 ahead, robot 2 behind
    [0.0, 0.0, 3.141593, 3.141593]
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks

FloatArray = NDArray[np.float64]

PRESETS = ("perfect", "typical", "epuck")
"""The names :meth:`RangeBearingConfig.preset` knows."""

_CHUNK = 1 << 20
"""Most pair × occluder elements worked on at once: bounds the memory of the occlusion tests."""


@dataclass(frozen=True)
class RangeBearingConfig:
    """The range-and-bearing sensor of every robot; the defaults are the ``typical`` (UWB) preset.

    Attributes:
        max_range: farthest true centre-to-centre distance read, m (``inf`` allowed).
        range_sigma: additive range noise σ, m.
        range_log_sigma: multiplicative range noise: σ of ``ln`` of the range factor.
        bearing_sigma: bearing noise σ, rad.
        drop_probability: chance that a reading the sensor could make is lost.
        robots_occlude: other robots' discs block the line of sight.
        obstacles_occlude: obstacles block the line of sight.
    """

    max_range: float = 20.0
    range_sigma: float = 0.10
    range_log_sigma: float = 0.0
    bearing_sigma: float = math.radians(5.0)
    drop_probability: float = 0.05
    robots_occlude: bool = True
    obstacles_occlude: bool = True

    def __post_init__(self) -> None:
        checks.number("max_range", self.max_range, finite=False)
        if not self.max_range > 0:
            raise ValueError(f"max_range must be positive, got {self.max_range!r}")
        for name in ("range_sigma", "range_log_sigma", "bearing_sigma"):
            checks.nonnegative(name, getattr(self, name))
        checks.probability("drop_probability", self.drop_probability)
        for name in ("robots_occlude", "obstacles_occlude"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @classmethod
    def typical(cls, **changes: object) -> RangeBearingConfig:
        """A DWM1000-class UWB ranger with a bearing (the defaults), with optional changes."""
        return cls(**changes)

    @classmethod
    def perfect(cls, **changes: object) -> RangeBearingConfig:
        """Exact range and bearing, nothing lost, unlimited range (occlusion still applies)."""
        exact = {
            "max_range": math.inf,
            "range_sigma": 0.0,
            "range_log_sigma": 0.0,
            "bearing_sigma": 0.0,
            "drop_probability": 0.0,
        }
        return cls(**{**exact, **changes})

    @classmethod
    def epuck(cls, **changes: object) -> RangeBearingConfig:
        """The e-puck range-and-bearing board: short range, power-based range, heavy loss."""
        board = {
            "max_range": 0.80,
            "range_sigma": 0.0,
            "range_log_sigma": 0.7,
            "bearing_sigma": 0.1,
            "drop_probability": 0.85,
        }
        return cls(**{**board, **changes})

    @classmethod
    def preset(cls, name: str, **changes: object) -> RangeBearingConfig:
        """The preset called ``name`` (one of :data:`PRESETS`), with optional changes."""
        if name not in PRESETS:
            raise ValueError(f"range-and-bearing preset must be one of {', '.join(PRESETS)}, got {name!r}")
        return getattr(cls, name)(**changes)


class Obstacles:
    """Fixed occluders, prepared once for many :func:`sense` calls.

    Args:
        circles: ``(m, 3)`` rows ``(x, y, radius)``.
        polygons: convex polygons, each a sequence of ``(x, y)`` vertices, either winding.
    """

    def __init__(self, circles: ArrayLike = (), polygons: Iterable[ArrayLike] = ()) -> None:
        c = np.asarray(circles, dtype=np.float64).reshape(-1, 3) if np.size(circles) else np.zeros((0, 3))
        if not np.all(np.isfinite(c)) or np.any(c[:, 2] <= 0):
            raise ValueError("circles must be finite rows (x, y, radius) with a positive radius")
        self.circles = c
        polys = [np.asarray(p, dtype=np.float64) for p in polygons]
        for k, p in enumerate(polys):
            if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.all(np.isfinite(p)):
                raise ValueError(f"polygon {k} must be at least 3 finite (x, y) vertices, got {p.tolist()}")
        self.polygons = tuple(polys)
        # Each polygon as half-planes n·x ≤ offset, one per edge, outward normals; padded to the
        # largest vertex count by repeating the first edge (a repeated half-plane changes nothing).
        most = max((len(p) for p in polys), default=0)
        self._normal = np.zeros((len(polys), most, 2))
        self._offset = np.zeros((len(polys), most))
        for k, p in enumerate(polys):
            edge = np.roll(p, -1, axis=0) - p
            area = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
            if area == 0:
                raise ValueError(f"polygon {k} has no area: {p.tolist()}")
            normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) * np.sign(area)
            turn = edge[:, 0] * np.roll(edge[:, 1], -1) - edge[:, 1] * np.roll(edge[:, 0], -1)
            if not (np.all(turn * np.sign(area) > 0)):
                raise ValueError(f"polygon {k} must be convex with no repeated or collinear vertices")
            pad = np.r_[np.arange(len(p)), np.zeros(most - len(p), dtype=np.int64)]
            self._normal[k] = normal[pad]
            self._offset[k] = np.sum(normal * p, axis=1)[pad]

    @classmethod
    def from_shapes(cls, shapes: Iterable[object]) -> Obstacles:
        """From obstacle objects with ``x, y, radius`` (circles) or ``vertices`` (polygons).

        That is :class:`swarm.sim.world.CircleObstacle` and ``PolygonObstacle``, e.g.
        ``Obstacles.from_shapes(world.obstacles)``.
        """
        circles, polygons = [], []
        for k, shape in enumerate(shapes):
            if hasattr(shape, "vertices"):
                polygons.append(shape.vertices)
            elif hasattr(shape, "radius"):
                circles.append((shape.x, shape.y, shape.radius))
            else:
                raise TypeError(f"obstacle {k}: expected a circle or a polygon, got {shape!r}")
        return cls(circles, polygons)

    def __len__(self) -> int:
        return len(self.circles) + len(self.polygons)

    def polygons_block(self, start: FloatArray, end: FloatArray) -> NDArray[np.bool_]:
        """``(p,)``: whether each segment ``start[k] → end[k]`` (``(p, 2)`` each) crosses a polygon.

        Cyrus–Beck clipping of every segment against every polygon, in chunks. A segment
        that only touches a corner is not blocked. (The circles are tested with the robots'
        discs, by :func:`swarm.sim.sight_kernels.open_pairs`.)
        """
        out = np.zeros(len(start), dtype=bool)
        size = max(1, _CHUNK // self._offset.size)
        for lo in range(0, len(start), size):
            p0, d = start[lo : lo + size], end[lo : lo + size] - start[lo : lo + size]
            # For p0 + t·d: inside edge k's half-plane iff num + t·den ≤ 0.
            num = np.einsum("mvc,pc->pmv", self._normal, p0) - self._offset
            den = np.einsum("mvc,pc->pmv", self._normal, d)
            t = -num / np.where(den == 0, 1.0, den)
            enter = np.max(np.where(den < 0, t, 0.0), axis=2, initial=0.0)
            leave = np.min(np.where(den > 0, t, 1.0), axis=2, initial=1.0)
            apart = np.any((den == 0) & (num > 0), axis=2)  # parallel to an edge, outside it
            out[lo : lo + size] = np.any((enter < leave) & ~apart, axis=1)
        return out


@dataclass(frozen=True)
class RangeBearingReadings:
    """The readings of one :func:`sense` call, ordered by observer, then target.

    Attributes:
        observer: ``(k,)`` the robot that read.
        target: ``(k,)`` the robot it read.
        range: ``(k,)`` measured centre-to-centre distance, m.
        bearing: ``(k,)`` measured direction of the target in the observer's body frame, rad.
        true_range: ``(k,)`` the true distance.
        true_bearing: ``(k,)`` the true bearing.
    """

    observer: NDArray[np.int64]
    target: NDArray[np.int64]
    range: FloatArray
    bearing: FloatArray
    true_range: FloatArray
    true_bearing: FloatArray

    def __len__(self) -> int:
        return len(self.observer)

    def of(self, observer: int) -> RangeBearingReadings:
        """The readings robot ``observer`` made."""
        lo, hi = np.searchsorted(self.observer, [observer, observer + 1])
        return RangeBearingReadings(
            *(getattr(self, f)[lo:hi] for f in RangeBearingReadings.__dataclass_fields__)
        )


def line_of_sight(
    xy: ArrayLike,
    radii: ArrayLike,
    obstacles: Obstacles | None = None,
    *,
    max_range: float = math.inf,
    robots_occlude: bool = True,
) -> NDArray[np.bool_]:
    """``(n, n)`` symmetric: whether robots ``i`` and ``j`` (``i ≠ j``) see each other.

    Two robots see each other when their centres are at most ``max_range`` apart and
    the segment between the centres crosses no obstacle and (if ``robots_occlude``)
    no other robot's disc.

    >>> line_of_sight([[0, 0], [1, 0], [2, 0]], [0.2] * 3).astype(int).tolist()
    [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    """
    xy = _array(xy, None, "xy")
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (n, 2), got {xy.shape}")
    r = _radii(radii, len(xy))
    i, j = _visible(xy, r, obstacles, max_range, robots_occlude)
    seen = np.zeros((len(xy), len(xy)), dtype=bool)
    seen[i, j] = seen[j, i] = True
    return seen


class RangeBearingSensors:
    """Every robot's sensor in a run, read on the world's clock at the sensor's rate.

    What ``swarm run`` and ``swarm world`` both do each tick: after the physics
    step, if this tick is one of the sensor's (every ``round(1 / (rate_hz·dt))``
    ticks), :func:`sense` from the true poses with the run's occluders.

    Args:
        config: the sensor (one for all robots).
        radii: ``(n,)`` the robots' disc radii, m.
        obstacles: the fixed occluders.
        rate_hz: readings per second, at most one a tick.
        dt: the world's tick, s.
        rng: the generator of these readings alone.

    >>> sensors = RangeBearingSensors(RangeBearingConfig.perfect(), [0.2, 0.2], Obstacles(), 10.0, 0.01,
    ...                               np.random.default_rng(0))
    >>> poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    >>> sensors.read(0.05, poses) is None, sensors.read(0.1, poses).range.tolist()
    (True, [2.0, 2.0])
    """

    def __init__(
        self,
        config: RangeBearingConfig,
        radii: ArrayLike,
        obstacles: Obstacles,
        rate_hz: float,
        dt: float,
        rng: np.random.Generator,
    ) -> None:
        # The line of sight's compiled loops, now (on a fresh install, compiled: some 10 s): a run or
        # a world process builds its sensors before its clock starts, and a scenario without the
        # sensor never loads them.
        from swarm.sim import sight_kernels  # noqa: F401

        self.config = config
        self.radii = np.asarray(radii, dtype=np.float64)
        self.obstacles = obstacles
        self.dt = dt
        self.every = max(1, round(1.0 / (rate_hz * dt)))
        self.rng = rng

    def read(self, t: float, poses: ArrayLike) -> RangeBearingReadings | None:
        """The readings of the tick ending at ``t``, from the true ``poses``; ``None`` off its ticks."""
        if round(t / self.dt) % self.every:
            return None
        return sense(self.config, poses, self.radii, self.rng, self.obstacles)


def sense(
    config: RangeBearingConfig,
    poses: ArrayLike,
    radii: ArrayLike,
    rng: np.random.Generator,
    obstacles: Obstacles | None = None,
) -> RangeBearingReadings:
    """Every robot's readings of the others, from the true poses.

    Args:
        config: the sensor (one for all robots).
        poses: ``(n, 3)`` true ``(x, y, theta)``.
        radii: ``(n,)`` the robots' disc radii, m.
        rng: the run's generator. Draws: one uniform per ordered pair that could be
            read (in the order of the result), then a ``(k, 3)`` standard normal block
            for the ``k`` readings kept.
        obstacles: fixed occluders (none if omitted).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    poses = _array(poses, None, "poses")
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (n, 3), got {poses.shape}")
    r = _radii(radii, len(poses))
    xy = poses[:, :2]
    occluders = obstacles if config.obstacles_occlude else None
    from swarm.sim.sight_kernels import both_ways  # numba: loaded with the first sensor, not the world

    observer, target = both_ways(
        len(xy), *_visible(xy, r, occluders, config.max_range, config.robots_occlude)
    )
    return read_pairs(config, poses, observer, target, rng)


def read_pairs(
    config: RangeBearingConfig,
    poses: FloatArray,
    observer: NDArray[np.int64],
    target: NDArray[np.int64],
    rng: np.random.Generator,
) -> RangeBearingReadings:
    """The readings ``observer[k]`` makes of ``target[k]`` (the ordered pairs in line of sight,
    ordered by observer, then target), with the losses and the noise drawn as :func:`sense` says."""
    xy = poses[:, :2]
    if config.drop_probability > 0:
        kept = rng.random(observer.size) >= config.drop_probability
        observer, target = observer[kept], target[kept]
    else:
        rng.random(observer.size)  # the same draws whatever the loss, so changing it changes only that
    delta = xy[target] - xy[observer]
    true_range = np.hypot(delta[:, 0], delta[:, 1])
    true_bearing = _wrap(np.arctan2(delta[:, 1], delta[:, 0]) - poses[observer, 2])
    z = rng.standard_normal((observer.size, 3))
    measured = true_range * np.exp(config.range_log_sigma * z[:, 0]) + config.range_sigma * z[:, 1]
    return RangeBearingReadings(
        observer=observer,
        target=target,
        range=np.maximum(measured, 0.0),
        bearing=_wrap(true_bearing + config.bearing_sigma * z[:, 2]),
        true_range=true_range,
        true_bearing=true_bearing,
    )


def _visible(
    xy: FloatArray, radii: FloatArray, obstacles: Obstacles | None, max_range: float, robots_occlude: bool
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The pairs ``i < j`` that see each other (:func:`line_of_sight`), ordered by ``i``, then ``j``.

    The range, the robots' discs and the obstacles' circles are tested in one compiled pass
    (:func:`swarm.sim.sight_kernels.open_pairs`: a grid, so not every pair against every disc);
    the pairs left are clipped against the polygons.
    """
    from swarm.sim.sight_kernels import open_pairs

    circles = obstacles.circles if obstacles is not None else np.zeros((0, 3))
    i, j = open_pairs(xy, radii, float(max_range), robots_occlude, circles)
    if obstacles is not None and obstacles.polygons and i.size:
        open_ = ~obstacles.polygons_block(xy[i], xy[j])
        i, j = i[open_], j[open_]
    return i, j


def _wrap(angle: FloatArray) -> FloatArray:
    """Angles into ``(−π, π]`` (``arctan2`` can return −π itself: that becomes π)."""
    wrapped = np.arctan2(np.sin(angle), np.cos(angle))
    return np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)


def _radii(radii: ArrayLike, n: int) -> FloatArray:
    r = _array(radii, (n,), "radii")
    if np.any(r < 0):
        raise ValueError("radii must be at least 0")
    return r


def _array(x: ArrayLike, shape: tuple[int, ...] | None, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if np.count_nonzero(np.isfinite(a)) != a.size:
        raise ValueError(f"{name} must be finite")
    return a
