"""Reconstruction: Algorithm 1 against a literal transcription, Verlet, streaming == batch."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.eightstar import StarCodec
from agents.methods import METHODS, get_method
from agents.reconstruct import PaperStream, VerletStream, integrate, normalise_axes, paper, paper_path

finite = st.floats(-30, 30, allow_nan=False, allow_infinity=False)
accels = arrays(np.float64, st.tuples(st.integers(2, 80), st.just(2)), elements=finite)


def algorithm1_as_printed(ax, ay):
    """The paper's Algorithm 1, transcribed line by line with plain loops (1-based → 0-based)."""
    h = math.sqrt(2) / 2
    e = [(1, 0), (h, h), (0, 1), (-h, h), (-1, 0), (-h, -h), (0, -1), (h, -h)]
    n = len(ax)
    mx, r = [0.0] * n, [0] * n
    for k in range(n):
        point = [ax[k] * ex + ay[k] * ey for ex, ey in e]
        mx[k] = max(point)
        r[k] = point.index(mx[k]) + 1  # MATLAB's find: the first index, 1-based
    P = [[0.0, 0.0] for _ in range(n)]
    l = 0  # noqa: E741 (the paper's name)
    for o in range(1, n):  # "For o since 2 to length(r)"
        l += 1  # noqa: E741, SIM113 (the paper keeps its own counter)
        ex, ey = e[r[l - 1] - 1]  # "Select for r(l)", l = o − 1 (1-based) → index l − 1
        P[o] = [P[o - 1][0] + mx[o - 1] * ex, P[o - 1][1] + mx[o - 1] * ey]
    for axis in (0, 1):
        top = max(abs(p[axis]) for p in P)
        for p in P:
            p[axis] = p[axis] / top if top else p[axis]
    return np.array(P)


@given(accels)
def test_paper_matches_the_literal_algorithm(a):
    assert np.allclose(paper(a), algorithm1_as_printed(a[:, 0], a[:, 1]), rtol=1e-12, atol=1e-12)


def test_paper_uses_the_previous_sample_for_each_point():
    a = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    # P0 = 0, P1 = P0 + 1·e0 = (1, 0), P2 = P1 + 2·e2 = (1, 2); normalised by (1, 2)
    assert paper(a).tolist() == [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]


def test_paper_input_normalisation_is_optional_and_changes_directions():
    a = np.array([[4.0, 0.5], [4.0, 0.5], [0.0, 0.0]])
    assert paper(a)[:, 1].max() == 0.0  # 7° off e0: all along x
    assert paper(a, normalize_input=True)[:, 1].max() == 1.0  # per-axis scaled: now along e1


@given(accels)
def test_paper_stream_equals_batch(a):
    decoded = StarCodec(bits=None).decode(StarCodec(bits=None).encode(a))
    stream = PaperStream()
    for x in decoded:
        stream.push(x)
    assert np.array_equal(stream.path(), paper_path(decoded))


increasing_times = arrays(np.float64, st.integers(2, 80), elements=st.floats(0.01, 0.5)).map(np.cumsum)


@given(increasing_times, st.data())
def test_verlet_stream_equals_batch(t, data):
    a = data.draw(arrays(np.float64, (len(t), 2), elements=finite))
    v0 = data.draw(arrays(np.float64, 2, elements=finite))
    pos, vel = integrate(t, a, v0=v0)
    stream = VerletStream(v0=v0)
    out = [stream.push(tk, ak) for tk, ak in zip(t, a, strict=True)]
    assert np.array_equal(np.array(out), pos)
    assert np.array_equal(stream.velocity, vel[-1])


def test_verlet_is_exact_for_constant_acceleration():
    t = np.array([0.0, 0.1, 0.35, 0.4, 1.0])  # uneven, as a real logger
    pos, vel = integrate(t, np.tile([2.0, -1.0], (5, 1)), v0=(1.0, 0.0))
    assert np.allclose(pos[:, 0], t + t**2)
    assert np.allclose(pos[:, 1], -0.5 * t**2)
    assert np.allclose(vel[:, 0], 1 + 2 * t)


@given(arrays(np.float64, st.tuples(st.integers(3, 60), st.just(2)), elements=finite))
def test_verlet_inverts_central_second_differences(x):
    h = 0.1
    acc = (x[2:] - 2 * x[1:-1] + x[:-2]) / h**2
    v0 = (x[2] - x[0]) / (2 * h)
    pos, _ = integrate(np.arange(len(acc)) * h, acc, v0=v0, p0=x[1])
    assert np.allclose(pos, x[1:-1], atol=1e-9 * (1 + np.abs(x).max()))


def test_normalise_axes_leaves_a_flat_axis_at_zero():
    assert normalise_axes([[0, 0], [2, 0]]).tolist() == [[0.0, 0.0], [1.0, 0.0]]


def test_methods_registry_and_overrides():
    assert set(METHODS) == {"paper", "verlet", "shaped"}
    m = get_method("shaped", directions=16, bits=6)
    assert (m.codec.directions, m.codec.bits, m.codec.feedback) == (16, 6, True)
    assert get_method("paper", bits=6).codec.bits is None  # the paper's magnitudes stay floats
