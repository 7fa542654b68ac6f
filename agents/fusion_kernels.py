"""The compiled loops of :class:`agents.odometry_fusion.FusionBank`: the complementary filter of one
robot, row by row, on the bank's table.

Kept apart from the filter's interface so that importing the brains (a scenario, a command's
parser) does not load numba: the bank imports this module when it is first built. The
arithmetic is that of one robot, written as on paper; no ``fastmath``, so the results do not
depend on how many rows a call covers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.types import boolean, float64, int64

_EPS = 1e-9
"""Seconds of slack when checking that pushes come in time order (sums of dt round)."""

# The bank's table: one row per robot, one column per quantity of its filter.
T = 0  # the latest push, s
X, Y = 1, 2  # position at the latest odometry push, m
THETA = 3  # fused heading at T, rad
OMEGA = 4  # the rate that carries the heading between samples, rad/s
SPEED = 5  # forward speed, m/s
GYRO_BIAS, ACCEL_BIAS = 6, 7  # the estimated offsets
GYRO = 8  # the latest gyro reading (the rate is it less the bias); NaN before the first
T_IMU = 9  # the latest IMU sample, s
CARRIED = 10  # heading change since the last gyro sample that a gyro sample replaces
HAVE_IMU = 11  # 1.0 once a gyro sample has come
T_ODO = 12  # the latest odometry push, s
THETA_AT_ODO = 13  # fused heading at the latest odometry push
THETA_ODO = 14  # the odometry's own heading: the start plus its increments
READ_T, READ_X, READ_Y, READ_TH = 15, 16, 17, 18  # the latest raw odometry reading (push_readings)
COLUMNS = 19

# Why a push was refused (the kernels return ``row · 8 + reason``, or -1 when all was well).
_BACKWARDS, _NO_PERIOD, _NOT_FINITE, _NO_ROW, STAGED = 1, 2, 3, 4, 5
REASONS = {
    _NO_ROW: "the bank has no such row",
    STAGED: "a reading for the row is already staged",
    _BACKWARDS: "time went backwards",
    _NO_PERIOD: "the sample covers no time after the previous one",
    _NOT_FINITE: "a reading is not a finite number",
}

ROWS = int64[:]
TABLE = float64[:, :]


@njit(cache=True)
def _advance(s: np.ndarray, r: int, t: float) -> None:
    """Carry row ``r``'s heading forward to ``t`` at its current rate."""
    t = max(t, s[r, T])
    step = s[r, OMEGA] * (t - s[r, T])
    s[r, THETA] += step
    s[r, CARRIED] += step
    s[r, T] = t


@njit(cache=True)
def _arc(x: float, y: float, theta0: float, theta1: float, distance: float) -> tuple[float, float]:
    """``(x, y)`` moved ``distance`` along the circular arc turning from ``theta0`` to ``theta1``.

    The chord is ``distance·sin(Δθ/2)/(Δθ/2)`` along the mean heading.

    >>> [round(v, 12) for v in _arc(0.0, 0.0, 0.0, math.pi, math.pi)]  # half a unit circle
    [0.0, 2.0]
    """
    half = 0.5 * (theta1 - theta0)
    # sin(h)/h; below 1e-4 its series to h², whose error (h⁴/120) is under 1e-18.
    ratio = math.sin(half) / half if abs(half) > 1e-4 else 1.0 - half * half / 6.0
    chord = distance * ratio
    mid = theta0 + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid)


@njit(cache=True)
def _refused(
    s: np.ndarray, rows: np.ndarray, t: float, since: int, values: np.ndarray, news_only: bool
) -> int:
    """``row · 8 + reason`` for the first row a push at ``t`` must not touch, or -1.

    ``since`` is the column of the row's previous push of this kind; ``values``
    the push's readings, which must all be finite. With ``news_only``, rows whose
    latest raw reading is no older than ``t`` are not pushed, and not checked.
    """
    for k in range(rows.size):
        r = rows[k]
        if not 0 <= r < s.shape[0]:
            return k * 8 + _NO_ROW
        if not math.isfinite(t):
            return k * 8 + _NOT_FINITE
        if news_only and not t > s[r, READ_T]:
            continue
        for j in range(values.shape[1]):
            if not math.isfinite(values[k, j]):
                return k * 8 + _NOT_FINITE
        if t < s[r, T] - _EPS:
            return k * 8 + _BACKWARDS
        if not max(t, s[r, T]) - s[r, since] > 0:
            return k * 8 + _NO_PERIOD
    return -1


@njit(int64(TABLE, ROWS, float64, TABLE), cache=True)
def push_imu(s: np.ndarray, rows: np.ndarray, t: float, readings: np.ndarray) -> int:
    """IMU samples ``readings`` (``ax, ay, gyro`` per row) at ``t``; see
    :meth:`agents.odometry_fusion.FusionBank.push_imu`."""
    refused = _refused(s, rows, t, T_IMU, readings, False)
    if refused >= 0:
        return refused
    for k in range(rows.size):
        r = rows[k]
        _advance(s, r, t)
        period = s[r, T] - s[r, T_IMU]
        gyro = readings[k, 2]
        rate = gyro - s[r, GYRO_BIAS]
        turn = rate * period
        s[r, THETA] += turn - s[r, CARRIED]
        s[r, CARRIED] = 0.0
        s[r, OMEGA] = rate
        s[r, GYRO] = gyro
        s[r, SPEED] = (readings[k, 0] - s[r, ACCEL_BIAS]) * period + s[r, SPEED] * math.cos(turn)
        s[r, T_IMU] = s[r, T]
        s[r, HAVE_IMU] = 1.0
    return -1


@njit(cache=True)
def _odometry(
    s: np.ndarray,
    r: int,
    t: float,
    d: float,
    turn: float,
    has_turn: bool,
    heading_tau: float,
    speed_tau: float,
    gyro_bias_on: bool,
    accel_bias_on: bool,
) -> None:
    """Row ``r`` takes forward travel ``d`` and (``has_turn``) heading change ``turn`` up to ``t``."""
    _advance(s, r, t)
    period = s[r, T] - s[r, T_ODO]
    if has_turn:
        s[r, THETA_ODO] += turn
    else:
        s[r, THETA_ODO] += s[r, THETA] - s[r, THETA_AT_ODO]  # no news: follow the fused heading
    have_imu = s[r, HAVE_IMU] > 0.0
    if not have_imu:
        # No gyro yet: the heading is the odometry's, and a gyro sample will replace this part.
        if has_turn:
            s[r, CARRIED] += s[r, THETA_ODO] - s[r, THETA]
            s[r, THETA] = s[r, THETA_ODO]
            s[r, OMEGA] = turn / period
    elif not math.isnan(heading_tau):
        residual = s[r, THETA_ODO] - s[r, THETA]
        s[r, THETA] += min(2.0 * period / heading_tau, 1.0) * residual
        if gyro_bias_on:
            s[r, GYRO_BIAS] -= period / heading_tau**2 * residual
            s[r, OMEGA] = s[r, GYRO] - s[r, GYRO_BIAS]
    s[r, X], s[r, Y] = _arc(s[r, X], s[r, Y], s[r, THETA_AT_ODO], s[r, THETA], d)
    s[r, THETA_AT_ODO] = s[r, THETA]
    speed = d / period
    if not have_imu:
        s[r, SPEED] = speed
    else:
        residual = speed - s[r, SPEED]
        s[r, SPEED] += min(2.0 * period / speed_tau, 1.0) * residual
        if accel_bias_on:
            s[r, ACCEL_BIAS] -= period / speed_tau**2 * residual
    s[r, T_ODO] = s[r, T]


@njit(int64(TABLE, ROWS, float64, TABLE, boolean, float64, float64, boolean, boolean), cache=True)
def push_odometry(
    s: np.ndarray,
    rows: np.ndarray,
    t: float,
    increments: np.ndarray,
    has_turn: bool,
    heading_tau: float,
    speed_tau: float,
    gyro_bias_on: bool,
    accel_bias_on: bool,
) -> int:
    """Odometry increments (``d_forward, d_theta`` per row) up to ``t``; see
    :meth:`agents.odometry_fusion.FusionBank.push_odometry`."""
    refused = _refused(s, rows, t, T_ODO, increments, False)
    if refused >= 0:
        return refused
    for k in range(rows.size):
        d, turn = increments[k, 0], increments[k, 1]
        _odometry(s, rows[k], t, d, turn, has_turn, heading_tau, speed_tau, gyro_bias_on, accel_bias_on)
    return -1


@njit(int64(TABLE, ROWS, float64, TABLE, float64, float64, boolean, boolean), cache=True)
def push_readings(
    s: np.ndarray,
    rows: np.ndarray,
    t: float,
    poses: np.ndarray,
    heading_tau: float,
    speed_tau: float,
    gyro_bias_on: bool,
    accel_bias_on: bool,
) -> int:
    """Raw odometry readings ``(x, y, θ)`` at ``t``: the travel since each row's previous reading,
    along the mean of the two headings; see :meth:`agents.odometry_fusion.FusionBank.push_readings`."""
    refused = _refused(s, rows, t, T_ODO, poses, True)
    if refused >= 0:
        return refused
    for k in range(rows.size):
        r = rows[k]
        if not t > s[r, READ_T]:
            continue
        x, y, th = poses[k, 0], poses[k, 1], poses[k, 2]
        mid = 0.5 * (th + s[r, READ_TH])
        forward = (x - s[r, READ_X]) * math.cos(mid) + (y - s[r, READ_Y]) * math.sin(mid)
        turn = th - s[r, READ_TH]
        s[r, READ_T], s[r, READ_X], s[r, READ_Y], s[r, READ_TH] = t, x, y, th
        _odometry(s, r, t, forward, turn, True, heading_tau, speed_tau, gyro_bias_on, accel_bias_on)
    return -1


@njit(int64(float64[:], TABLE, ROWS, ROWS, ROWS, float64, float64[:]), cache=True)
def stage_reading(
    staged_t: np.ndarray,
    staged_pose: np.ndarray,
    order: np.ndarray,
    count: np.ndarray,
    rows: np.ndarray,
    t: float,
    pose: np.ndarray,
) -> int:
    """Stage one raw odometry reading ``pose`` ``(x, y, θ)`` at ``t`` for ``rows``; see
    :meth:`agents.odometry_fusion.FusionBank.stage_reading`.

    A staged row has its reading's time in ``staged_t`` (``NaN``: none) and its pose in
    ``staged_pose``; ``order[:count[0]]`` are the staged rows, as they came. A row already staged
    refuses (:data:`STAGED`), and so does a reading that is not finite; then nothing is staged.
    """
    for k in range(rows.size):
        r = rows[k]
        if not 0 <= r < staged_t.size:
            return k * 8 + _NO_ROW
        if not math.isnan(staged_t[r]):
            return k * 8 + STAGED
        if not math.isfinite(t):
            return k * 8 + _NOT_FINITE
        for j in range(3):
            if not math.isfinite(pose[j]):
                return k * 8 + _NOT_FINITE
    for k in range(rows.size):
        r = rows[k]
        if not math.isnan(staged_t[r]):
            continue  # named twice in ``rows``: staged once, so that ``order`` holds each row once at most
        staged_t[r] = t
        staged_pose[r, 0], staged_pose[r, 1], staged_pose[r, 2] = pose[0], pose[1], pose[2]
        order[count[0]] = r
        count[0] += 1
    return -1


@njit(boolean(float64[:], ROWS), cache=True)
def any_staged(staged_t: np.ndarray, rows: np.ndarray) -> bool:
    """Whether any of ``rows`` has a reading staged (:func:`stage_reading`)."""
    for k in range(rows.size):
        r = rows[k]
        if 0 <= r < staged_t.size and not math.isnan(staged_t[r]):
            return True
    return False


@njit(int64(TABLE, ROWS, TABLE), cache=True)
def estimates(s: np.ndarray, rows: np.ndarray, out: np.ndarray) -> int:
    """Each row's ``x, y, θ, vx, vy, speed, yaw rate`` at its latest push, into ``out``: the position
    carried forward from its latest odometry at its speed."""
    for k in range(rows.size):
        if not 0 <= rows[k] < s.shape[0]:
            return k * 8 + _NO_ROW
    for k in range(rows.size):
        r = rows[k]
        x, y = _arc(s[r, X], s[r, Y], s[r, THETA_AT_ODO], s[r, THETA], s[r, SPEED] * (s[r, T] - s[r, T_ODO]))
        theta, speed = s[r, THETA], s[r, SPEED]
        out[k, 0], out[k, 1], out[k, 2] = x, y, theta
        out[k, 3], out[k, 4] = speed * math.cos(theta), speed * math.sin(theta)
        out[k, 5], out[k, 6] = speed, s[r, OMEGA]
    return -1
