"""The route follower's compiled closest-point search against the numpy code it replaced, bit for bit.

The reference below is :meth:`swarm.sim.motion.RouteFollower._closest` as it was (commit 88c7d37):
the segments in the window found by ``bisect``, the projections onto them as numpy arrays, the
nearest by ``argmin``. The kernel (:func:`swarm.sim.kernels.route_closest`) walks the same segments
in a loop; it must give the same arc length to the bit, and a follower driving a route the same
twists.
"""

import bisect

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.sim.motion import RouteFollower, pattern_route


def reference_closest(route, x, y, since):
    """The arc length ``_closest`` returned, from the follower's waypoints and lookahead."""
    pts = route.waypoints
    seg = np.diff(pts, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    start = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    starts, lens = start.tolist(), length.tolist()
    ax, ay, dx_all, dy_all = pts[:-1, 0].copy(), pts[:-1, 1].copy(), seg[:, 0].copy(), seg[:, 1].copy()
    window = since + max(2.0 * route.lookahead, 1.0)
    first = max(bisect.bisect_right(starts, since) - 1, 0)
    last = bisect.bisect_right(starts, window)
    dx, dy = dx_all[first:last], dy_all[first:last]
    rx, ry = x - ax[first:last], y - ay[first:last]
    u = (rx * dx + ry * dy) / (length * length)[first:last]
    u = np.clip(u, 0.0, 1.0)
    u[0] = max(float(u[0]), min(max((since - starts[first]) / lens[first], 0.0), 1.0))
    best = int(np.hypot(u * dx - rx, u * dy - ry).argmin())
    return starts[first + best] + float(u[best]) * lens[first + best]


point = st.tuples(st.floats(0.0, 30.0), st.floats(0.0, 30.0))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(point, min_size=2, max_size=30, unique=True),
    point,
    st.floats(0.0, 1.0),
    st.floats(0.1, 3.0),
)
def test_the_kernel_finds_the_numpy_closest_point_to_the_bit(waypoints, query, fraction, lookahead):
    route = RouteFollower(waypoints, lookahead=lookahead)
    since = fraction * route.length
    assert route._closest(*query, since) == reference_closest(route, *query, since)


def test_a_leader_driving_a_pattern_takes_the_closest_points_the_numpy_search_took():
    """Driving the spiral (a route of 400 points) the follower asks for the nearest point every
    tick; each answer is the reference's."""
    route = RouteFollower(pattern_route("spiral", 8.0, (10.0, 10.0)), speed=0.8, lookahead=0.6)
    closest, asked = route._closest, []

    def spy(x, y, since):
        found = closest(x, y, since)
        asked.append(found == reference_closest(route, x, y, since))
        return found

    route._closest = spy
    pose = np.array([10.0, 10.0, 0.0])
    for step in range(3000):
        v, w = route.command(step * 0.01, pose)
        pose = pose + 0.01 * np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), w])
    assert len(asked) > 1000 and all(asked)
