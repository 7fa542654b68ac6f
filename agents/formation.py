"""Formations: where each follower stands, as offsets in the leader's frame.

The leader's frame has ``x`` forward and ``y`` to the left. Offsets are listed
for followers in order; ``spacing`` is the distance between neighbours.

>>> np.round(formation_offsets("line", 2, spacing=1.0), 3).tolist()
[[0.0, 1.0], [0.0, -1.0]]
>>> np.round(formation_offsets("column", 2, spacing=1.5), 3).tolist()
[[-1.5, 0.0], [-3.0, 0.0]]
>>> np.round(formation_offsets("wedge", 3, spacing=1.0), 3).tolist()
[[-0.707, 0.707], [-0.707, -0.707], [-1.414, 1.414]]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SHAPES = ("line", "column", "wedge", "circle", "custom")


def formation_offsets(
    shape: str,
    followers: int,
    spacing: float = 1.0,
    custom: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Offsets ``(followers, 2)`` of each follower's slot in the leader's frame.

    Args:
        shape: ``line`` (abreast, alternating left and right), ``column`` (single
            file behind), ``wedge`` (a V opening backwards at 45°, alternating
            sides), ``circle`` (evenly around the leader at radius ``spacing``,
            starting behind), or ``custom``.
        followers: number of followers.
        spacing: distance between neighbours, metres.
        custom: for ``custom``, the ``(followers, 2)`` offsets themselves.

    Raises:
        ValueError: unknown shape, or custom offsets of the wrong shape.
    """
    if shape not in SHAPES:
        raise ValueError(f"unknown formation {shape!r}; known: {', '.join(SHAPES)}")
    if spacing <= 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    k = np.arange(followers)
    rank = (k // 2 + 1).astype(np.float64)
    side = np.where(k % 2 == 0, 1.0, -1.0)
    if shape == "line":
        return np.stack([np.zeros(followers), side * rank * spacing], axis=1)
    if shape == "column":
        return np.stack([-(k + 1.0) * spacing, np.zeros(followers)], axis=1)
    if shape == "wedge":
        d = rank * spacing / np.sqrt(2.0)
        return np.stack([-d, side * d], axis=1)
    if shape == "circle":
        angle = np.pi + 2 * np.pi * k / max(followers, 1)
        return spacing * np.stack([np.cos(angle), np.sin(angle)], axis=1) + 0.0
    offsets = np.asarray(custom, dtype=np.float64) if custom is not None else np.zeros((0, 2))
    if offsets.shape != (followers, 2):
        raise ValueError(f"custom formation needs {followers} offsets [x, y], got shape {offsets.shape}")
    return offsets


def slot_positions(leader_xy: ArrayLike, leader_heading: ArrayLike, offset: ArrayLike) -> NDArray[np.float64]:
    """World position of one slot, ``leader + R(heading)·offset``, for a leader at many times.

    Args:
        leader_xy: ``(..., 2)`` leader positions.
        leader_heading: ``(...)`` leader headings, radians.
        offset: ``(2,)`` the slot in the leader's frame.

    >>> slot_positions([1.0, 1.0], np.pi / 2, [-1.0, 0.0]).round(6).tolist()
    [1.0, 0.0]
    """
    p = np.asarray(leader_xy, dtype=np.float64)
    h = np.asarray(leader_heading, dtype=np.float64)
    ox, oy = np.asarray(offset, dtype=np.float64)
    c, s = np.cos(h), np.sin(h)
    return p + np.stack([c * ox - s * oy, s * ox + c * oy], axis=-1)
