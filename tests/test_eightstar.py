"""The eight-star codec: the paper's encoder, streaming == batch, wire form, error feedback."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents import stream_kernels
from agents.eightstar import STANDARD_GRAVITY, StarCodec, StarEncoder, Symbols, star_basis

G = STANDARD_GRAVITY
finite = st.floats(-4 * G, 4 * G, allow_nan=False, allow_infinity=False)
samples = arrays(np.float64, st.tuples(st.integers(1, 60), st.just(2)), elements=finite)
codecs = st.builds(
    StarCodec,
    directions=st.sampled_from([8, 16, 32, 5]),
    bits=st.sampled_from([None, 3, 8, 12]),
    feedback=st.booleans(),
)


def test_basis_is_the_papers_table():
    h = math.sqrt(2) / 2
    paper = [[1, 0], [h, h], [0, 1], [-h, h], [-1, 0], [-h, -h], [0, -1], [h, -h]]
    assert star_basis(8).tolist() == paper


def test_basis_is_unit_and_evenly_spaced_for_any_count():
    for n in (3, 8, 16, 32):
        b = star_basis(n)
        assert np.allclose(np.hypot(b[:, 0], b[:, 1]), 1.0)
        angles = np.unwrap(np.arctan2(b[:, 1], b[:, 0]))
        assert np.allclose(np.diff(angles), 2 * np.pi / n)


@given(samples)
def test_encoder_picks_the_largest_projection(a):
    sym = StarCodec(bits=None).encode(a)
    proj = a @ star_basis(8).T
    top = proj.max(axis=1)
    assert np.allclose(sym.magnitude, top, rtol=1e-12, atol=1e-12)
    assert np.all(proj[np.arange(len(a)), sym.direction] >= top - 1e-12 * (1 + np.abs(top)))


@given(codecs, samples)
def test_streaming_equals_batch(codec, a):
    batch = codec.encode(a)
    encoder = StarEncoder(codec)
    stream = [encoder.push(x) for x in a]
    assert [d for d, _, _ in stream] == batch.direction.tolist()
    assert [m for _, m, _ in stream] == batch.magnitude.tolist()
    if codec.bits is not None:
        assert [lv for _, _, lv in stream] == batch.level.tolist()


def reference_quantise(codec, u):
    """The memoryless quantiser in numpy, whole-array: the projections as two scaled columns added,
    the first largest (``argmax``) and the projection it picks, rounded half to even, clipped."""
    basis = codec.basis
    proj = u[:, 0, None] * basis[:, 0] + u[:, 1, None] * basis[:, 1]
    direction = proj.argmax(axis=1)
    mx = proj[np.arange(len(u)), direction]
    if codec.levels is None:
        return direction, mx, None
    level = np.minimum(np.maximum(np.rint(mx / codec.step), 0), codec.levels).astype(np.int64)
    return direction, level * codec.step, level


def reference_encode(codec, a):
    """The encoder in numpy, one sample at a time: clip to the shaping radius, add the carried
    residual, quantise, carry what the symbol missed (the first at half weight)."""
    residual, carry = np.zeros(2), 0.5
    out = []  # per sample: direction, magnitude, level, the residual after it
    for x in a:
        u = x[None, :]
        if codec.feedback:
            norm = np.hypot(u[0, 0], u[0, 1])
            if norm > codec.shaping_radius:
                u = u * (codec.shaping_radius / norm)
            u = u + residual
        direction, magnitude, level = reference_quantise(codec, u)
        if codec.feedback:
            residual, carry = (u[0] - magnitude[0] * codec.basis[direction[0]]) * carry, 1.0
        out.append((int(direction[0]), magnitude[0], None if level is None else int(level[0]), residual))
    return out


def bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


@given(codecs, samples)
def test_the_compiled_encoder_has_numpys_bits(codec, a):
    """The compiled loop, over a batch and one sample at a time, against the same steps in numpy."""
    want = reference_encode(codec, a)
    batch = codec.encode(a)
    assert batch.direction.tolist() == [d for d, _, _, _ in want]
    assert batch.magnitude.tobytes() == bits([m for _, m, _, _ in want])
    assert batch.level is None if codec.bits is None else batch.level.tolist() == [lv for _, _, lv, _ in want]
    encoder = StarEncoder(codec)
    for x, (d, m, lv, residual) in zip(a, want, strict=True):
        direction, magnitude, level = encoder.push(x)
        assert type(direction) is int and type(magnitude) is float
        assert (direction, bits(magnitude), level) == (d, bits(m), lv)
        assert bits(encoder.residual) == bits(residual)


@given(codecs, samples)
def test_quantise_is_the_memoryless_encoder(codec, a):
    direction, magnitude, level = reference_quantise(codec, a)
    got = codec.quantise(a)
    assert got.direction.tolist() == direction.tolist() and got.magnitude.tobytes() == bits(magnitude)
    assert got.level is None if level is None else got.level.tolist() == level.tolist()


@given(codecs, samples, st.integers(0, 60))
def test_the_kernel_does_not_depend_on_how_many_rows_a_call_covers(codec, a, cut):
    """Two calls over the halves of a batch, with one feedback state, equal one call over it all."""

    def run(*parts):
        state = stream_kernels.feedback_state()
        out = [np.empty(len(a), dtype=np.int64), np.empty(len(a)), np.empty(len(a), dtype=np.int64)]
        start = 0
        for part in parts:
            rows = slice(start, start + len(part))
            args = (codec.basis, codec.step, codec.levels or 0, codec.feedback, codec.shaping_radius, state)
            assert stream_kernels.encode(part, *args, *(o[rows] for o in out)) == -1
            start += len(part)
        return [o.tobytes() for o in out] + [state.tobytes()]

    assert run(a[:cut], a[cut:]) == run(a)


def test_streaming_encoder_refuses_a_non_finite_sample_and_keeps_its_state():
    encoder, reference = StarEncoder(StarCodec(feedback=True)), StarEncoder(StarCodec(feedback=True))
    encoder.push([0.3, 0.1])
    reference.push([0.3, 0.1])
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            encoder.push(bad)
        assert encoder.residual == reference.residual
    assert encoder.push([0.2, -0.4]) == reference.push([0.2, -0.4])


def test_streaming_encoder_takes_two_numbers_a_sample():
    encoder, reference = StarEncoder(StarCodec(feedback=True)), StarEncoder(StarCodec(feedback=True))
    for bad in (0.5, [0.5, 0.1, 0.2], [[0.5, 0.1]]):  # a single number is not broadcast into a row
        with pytest.raises(ValueError, match="two numbers"):
            encoder.push(bad)
    assert encoder.push([0.2, -0.4]) == reference.push([0.2, -0.4])


def test_batches_refuse_non_finite_samples_and_wrong_shapes():
    for codec in (StarCodec(), StarCodec(feedback=True), StarCodec(bits=None)):
        with pytest.raises(ValueError, match=r"finite.*row 1"):
            codec.encode([[0.0, 1.0], [np.nan, 0.0]])
        with pytest.raises(ValueError, match="finite"):
            codec.quantise(np.array([[np.inf, 0.0]]))
        with pytest.raises(ValueError, match="shape"):
            codec.encode(np.zeros((3, 3)))


def test_a_read_only_batch_is_encoded_as_it_is():
    codec = StarCodec(feedback=True)
    a = np.broadcast_to(np.array([1.0, 2.0]), (4, 2))  # read only, zero strides
    assert codec.encode(a).magnitude.tobytes() == codec.encode(a.copy()).magnitude.tobytes()
    assert len(codec.quantise(np.empty((0, 2)))) == 0


@given(samples)
def test_quantised_magnitudes_are_levels_of_the_full_scale(a):
    codec = StarCodec()
    sym = codec.encode(a)
    assert sym.level.min() >= 0 and sym.level.max() <= 255
    assert np.allclose(sym.magnitude, sym.level * 2 * G / 255)
    exact = StarCodec(bits=None).encode(a).magnitude
    inside = exact <= 2 * G
    assert np.all(np.abs(sym.magnitude - exact)[inside] <= codec.step / 2 + 1e-9)


def test_wire_cost_is_three_plus_eight_bits():
    assert StarCodec().bits_per_sample == 11
    assert StarCodec(directions=16).bits_per_sample == 12
    assert len(StarCodec().to_bytes(StarCodec().quantise(np.ones((8, 2))))) == 11


@given(st.sampled_from([8, 16, 32]), st.sampled_from([4, 8, 11]), samples)
def test_wire_roundtrip(directions, bits, a):
    codec = StarCodec(directions=directions, bits=bits)
    sym = codec.encode(a)
    back = codec.from_bytes(codec.to_bytes(sym), len(sym))
    assert back.direction.tolist() == sym.direction.tolist()
    assert back.level.tolist() == sym.level.tolist()
    assert np.array_equal(codec.decode(back), codec.decode(sym))


def test_wire_rejects_wrong_length_and_bad_direction():
    codec = StarCodec()
    data = codec.to_bytes(codec.quantise(np.ones((3, 2))))
    with pytest.raises(ValueError, match="need 5 bytes"):
        codec.from_bytes(data[:-1], 3)
    with pytest.raises(ValueError, match="out of range"):
        StarCodec(directions=5).from_bytes(b"\xff\xe0", 1)


def test_invalid_configuration_is_refused():
    with pytest.raises(ValueError, match="directions"):
        StarCodec(directions=2)
    with pytest.raises(ValueError, match="bits"):
        StarCodec(bits=0)
    with pytest.raises(ValueError, match="shape"):
        StarCodec().encode(np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        StarCodec().encode([[np.nan, 0.0]])


def _clip(a, radius):
    norm = np.hypot(a[:, 0], a[:, 1])
    scale = np.ones_like(norm)
    over = norm > radius
    scale[over] = radius / norm[over]
    return a * scale[:, None]


def _trapezoid_sums(x):
    """T_k = Σ_{j<k} (x_j + x_{j+1})/2, written as a plain loop."""
    out = [np.zeros(2)]
    for j in range(len(x) - 1):
        out.append(out[-1] + (x[j] + x[j + 1]) / 2)
    return np.array(out)


@settings(max_examples=300)
@given(
    st.sampled_from([8, 16, 32]),
    st.sampled_from([None, 4, 8]),
    arrays(np.float64, st.tuples(st.integers(1, 200), st.just(2)), elements=finite),
)
def test_error_feedback_keeps_the_integrated_stream_within_one_quantum(directions, bits, a):
    codec = StarCodec(directions=directions, bits=bits, feedback=True)
    inputs = _clip(a, codec.shaping_radius)
    decoded = codec.decode(codec.encode(a))
    rho = codec.feedback_bound(np.hypot(inputs[:, 0], inputs[:, 1]).max())
    gap = np.hypot(*(_trapezoid_sums(decoded) - _trapezoid_sums(inputs)).T)
    assert gap.max() <= rho * (1 + 1e-9) + 1e-9
    plain = np.hypot(*(np.cumsum(decoded, 0) - np.cumsum(inputs, 0)).T)
    assert plain.max() <= 1.5 * rho * (1 + 1e-9) + 1e-9


def test_the_bound_at_full_scale_is_one_symbols_worst_error():
    codec = StarCodec(feedback=True)
    s = math.sin(math.pi / 8)
    assert codec.feedback_bound(10 * G) == pytest.approx(2 * G * s + codec.step / 2)


def test_without_feedback_a_steady_input_drifts_and_with_it_does_not():
    a = np.tile([math.cos(0.3), math.sin(0.3)], (1000, 1)) * 3.0  # 17° off the e0 ray
    plain = StarCodec().decode(StarCodec().encode(a))
    shaped_codec = StarCodec(feedback=True)
    shaped = shaped_codec.decode(shaped_codec.encode(a))
    drift = np.hypot(*(plain.sum(0) - a.sum(0)))
    assert drift > 800  # 1000 samples × |a|·sin 17° ≈ 880: grows without bound
    assert np.hypot(*(shaped.sum(0) - a.sum(0))) <= 1.5 * shaped_codec.feedback_bound(3.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 7), st.integers(0, 255)), min_size=0, max_size=12),
    st.sampled_from([4, 8, 16]),
)
def test_unpacked_magnitudes_are_numpys_level_times_step_bit_for_bit(symbols, directions):
    """from_bytes makes each magnitude ``level·step`` in Python floats: numpy's product, the same bits."""
    codec = StarCodec(directions=directions)
    direction = np.array([d % directions for d, _ in symbols], dtype=np.int64)
    level = np.array([lv for _, lv in symbols], dtype=np.int64)
    back = codec.from_bytes(codec.to_bytes(Symbols(direction, level * codec.step, level)), len(symbols))
    assert back.magnitude.dtype == np.float64 and back.level.dtype == np.int64
    assert back.magnitude.tobytes() == (level * codec.step).tobytes()
    assert np.array_equal(back.direction, direction) and np.array_equal(back.level, level)
