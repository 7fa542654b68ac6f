"""Reconstruction: Algorithm 1 against a literal transcription, Verlet, streaming == batch."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents import stream_kernels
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


def reference_integrate(t, a, v0, p0):
    """Velocity Verlet in numpy, whole-array: the half kicks and the drifts, each summed in turn."""
    half = (np.diff(t) * 0.5)[:, None]
    kicks = np.empty((2 * len(t) - 1, 2))
    kicks[0] = v0
    kicks[1::2] = a[:-1] * half
    kicks[2::2] = a[1:] * half
    v = np.cumsum(kicks, axis=0)
    drifts = np.empty((len(t), 2))
    drifts[0] = p0
    drifts[1:] = v[1::2] * np.diff(t)[:, None]
    return np.cumsum(drifts, axis=0), v[0::2]


@given(increasing_times, st.data())
def test_verlet_batch_and_stream_have_numpys_bits(t, data):
    a = data.draw(arrays(np.float64, (len(t), 2), elements=finite))
    v0, p0 = (data.draw(arrays(np.float64, 2, elements=finite)) for _ in range(2))
    want_pos, want_vel = reference_integrate(t, a, v0, p0)
    pos, vel = integrate(t, a, v0=v0, p0=p0)
    assert pos.tobytes() == want_pos.tobytes() and vel.tobytes() == want_vel.tobytes()
    stream = VerletStream(v0=v0, p0=p0)
    out = [stream.push(tk, ak) for tk, ak in zip(t, a.tolist(), strict=True)]
    assert np.array(out).tobytes() == want_pos.tobytes()
    t_last, position, velocity, accel = stream.state()
    assert type(t_last) is float and t_last == t[-1]
    assert position.tobytes() == want_pos[-1].tobytes() and velocity.tobytes() == want_vel[-1].tobytes()
    assert accel.tobytes() == a[-1].tobytes()
    assert stream.velocity.tobytes() == velocity.tobytes() and stream.position.tobytes() == position.tobytes()


@given(increasing_times, st.data())
def test_a_restored_stream_goes_on_as_the_one_it_was_taken_from(t, data):
    a = data.draw(arrays(np.float64, (len(t), 2), elements=finite))
    cut = data.draw(st.integers(1, len(t) - 1))
    whole = VerletStream()
    for tk, ak in zip(t, a, strict=True):
        whole.push(tk, ak)
    first, second = VerletStream(), VerletStream()
    for tk, ak in zip(t[:cut], a[:cut], strict=True):
        first.push(tk, ak)
    second.restore(*first.state())
    for tk, ak in zip(t[cut:], a[cut:], strict=True):
        second.push(tk, ak)
    assert [np.asarray(x).tobytes() for x in second.state()] == [
        np.asarray(x).tobytes() for x in whole.state()
    ]


@given(increasing_times, st.data())
def test_the_kernel_does_not_depend_on_how_many_samples_a_call_covers(t, data):
    """Two calls over the halves of a recording, with one state, equal one call over it all."""
    a = data.draw(arrays(np.float64, (len(t), 2), elements=finite))
    cut = data.draw(st.integers(0, len(t)))

    def run(*parts):
        state = stream_kernels.fresh_stream((0.5, -1.0), (2.0, 3.0))
        position, velocity = np.empty((len(t), 2)), np.empty((len(t), 2))
        for rows in parts:
            assert stream_kernels.verlet(state, t[rows], a[rows], position[rows], velocity[rows]) == -1
        return position.tobytes(), velocity.tobytes(), state.tobytes()

    assert run(slice(0, cut), slice(cut, None)) == run(slice(None))


def test_a_stream_before_its_first_sample_and_what_it_hands_out():
    stream = VerletStream(v0=(1.0, 2.0), p0=(3.0, 4.0))
    t, position, velocity, accel = stream.state()
    assert t is None and stream.t is None
    assert (position.tolist(), velocity.tolist(), accel.tolist()) == ([3.0, 4.0], [1.0, 2.0], [0.0, 0.0])
    position[:] = velocity[:] = accel[:] = 9.0  # copies: the stream's own state is untouched
    stream.position[:] = stream.velocity[:] = 9.0
    assert stream.push(0.5, (0.0, 0.0)).tolist() == [3.0, 4.0]
    assert stream.t == 0.5 and stream.velocity.tolist() == [1.0, 2.0]


def test_sample_times_must_increase():
    stream = VerletStream()
    stream.push(1.0, (1.0, 0.0))
    for t in (1.0, 0.5, math.nan):
        with pytest.raises(ValueError, match="must increase"):
            stream.push(t, (1.0, 0.0))
    assert stream.state()[0] == 1.0 and stream.push(1.5, (1.0, 0.0)).tolist() == [0.125, 0.0]
    with pytest.raises(ValueError, match="must increase"):
        integrate([0.0, 0.2, 0.2], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        integrate([0.0, 0.2], np.zeros((3, 2)))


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


def test_a_stream_takes_two_numbers_per_pair():
    for bad in ((1.0, 2.0, 3.0), 1.0):
        with pytest.raises(ValueError):
            VerletStream(v0=bad)
        with pytest.raises(ValueError):
            VerletStream().restore(0.0, bad, (0.0, 0.0), (0.0, 0.0))
        stream = VerletStream()
        with pytest.raises(ValueError, match="two numbers"):  # not broadcast into a row
            stream.push(0.1, bad)
        assert stream.t is None
