"""Bad input from a user: one line on stderr naming what is wrong, exit status 2, no traceback, no hang.

Each case goes through the ``swarm`` command as a user would type it; the last
two tests throw hostile values at every key of the scenario schema (walked
from its dataclasses, not listed by hand).
"""

import contextlib
import dataclasses
import io
import json
import math
import signal
import socket
import types
import typing
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comms.zenoh_bus import ZenohNetwork
from comms.zenoh_config import ZenohConfig, free_port
from swarm.cli.main import main
from swarm.scenario import spec
from swarm.scenario.schema import ScenarioError
from swarm.scenario.spec import Scenario, toml_value

TINY = """
name = "tiny"
description = "three robots, in process, writing only metrics"
duration = 3.0
[comms]
transport = "local"
[output]
log = false
plot = false
[[robots]]
kind = "diff"
[[robots]]
kind = "diff"
count = 2
"""

ZENOH = ["--set", "comms.transport=zenoh", "--set", 'comms.key="k"']


@contextlib.contextmanager
def deadline(seconds: int):
    """Fail, rather than hang, if the block takes longer than ``seconds``."""

    def expire(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: a hang")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def swarm(*argv: str) -> tuple[int, str]:
    """Run ``swarm ARGV`` in this process: its exit status and its stderr."""
    err = io.StringIO()
    with deadline(60), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main([str(a) for a in argv])
    return status, err.getvalue()


def one_line(err: str, *needles: str) -> str:
    """The single line of ``err``, checked to hold every needle and no traceback or Rust path."""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and ".rs:" not in err and "/.cargo/" not in err, err
    for needle in needles:
        assert needle in lines[0], err
    return lines[0]


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def run_tiny(tiny: Path, *args: str) -> tuple[int, str]:
    return swarm("run", tiny, "--quiet", "--out", tiny.parent / "out", *args)


RUN_CASES = {
    "ten million robots": (["--set", "robots=[{count = 10000000}]"], ["robots[0]", "MAX_ROBOTS"]),
    "10^18 robots": (["--set", "robots=[{count = 1000000000000000000}]"], ["robots[0]", "MAX_ROBOTS"]),
    "a nanosecond tick": (["--set", "world.dt=1e-9"], ["world.dt", "3e+09 ticks", "MAX_STEPS"]),
    "duration = inf": (["--set", "duration=inf"], ["tiny.toml", "'duration'", "finite"]),
    "--duration inf": (["--duration", "inf"], ["--duration", "finite"]),
    "--duration nan": (["--duration", "nan"], ["--duration", "nan"]),
    "--seed -5": (["--seed", "-5"], ["seed must be an integer >= 0, got -5"]),
    "a crash of robot 99": (
        ["--set", "leadership.enabled=true", "--set", "leadership.crashes=[{t = 1, robot = 99}]"],
        ["tiny.toml", "leadership.crashes[0].robot 99", "3 robots"],
    ),
    "a crash at t = nan": (["--set", "leadership.crashes=[{t = nan}]"], ["'leadership.crashes[0].t'", "nan"]),
    "rotate_every = nan": (["--set", "leadership.rotate_every=nan"], ["'leadership.rotate_every'", "nan"]),
    "pose_rate_hz = 0": (["--set", "output.pose_rate_hz=0"], ["'output'", "pose_rate_hz must be positive"]),
    "a garbage config_file": (
        ["--set", 'comms.zenoh.config_file="garbage.json5"'],
        ["'comms.zenoh'", "not a Zenoh configuration", "line 1, column 1"],
    ),
    "a bad endpoint port": (
        [*ZENOH, "--set", 'comms.zenoh.endpoints=["tcp/127.0.0.1:notaport"]'],
        ["Zenoh: invalid port value"],
    ),
    "an endpoint of no protocol": (
        [*ZENOH, "--set", 'comms.zenoh.endpoints=["nothing/here"]'],
        ["Zenoh:", "nothing protocol"],
    ),
    "a router nobody runs": (
        [*ZENOH, "--set", f'comms.zenoh.router="tcp/127.0.0.1:{free_port()}"'],
        ["Zenoh: Unable to connect", "nothing listens there"],
    ),
}


@pytest.mark.parametrize("case", list(RUN_CASES))
def test_a_bad_scenario_value_is_one_line_naming_it(case, tiny):
    args, needles = RUN_CASES[case]
    (tiny.parent / "garbage.json5").write_text("{ this is : garbage ]\n")
    with contextlib.chdir(tiny.parent):
        status, err = run_tiny(tiny, *args)
    assert status == 2
    one_line(err, *needles)


def test_duration_inf_in_the_file_names_the_file_and_key(tiny):
    tiny.write_text(TINY.replace("duration = 3.0", "duration = inf"))
    status, err = run_tiny(tiny)
    assert status == 2
    one_line(err, str(tiny), "'duration' must be a finite number, got inf")


def test_growing_to_ten_million_robots_is_refused_at_once():
    status, err = swarm("run", "wedge", "--robots", "10000000", "--transport", "local", "--quiet")
    assert status == 2
    one_line(err, "--robots", "MAX_ROBOTS", "10,000,000")


def test_an_endpoint_port_in_use_is_one_line_with_a_hint(tiny):
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        status, err = run_tiny(tiny, *ZENOH, "--set", f'comms.zenoh.endpoints=["tcp/127.0.0.1:{port}"]')
    assert status == 2
    one_line(err, "Zenoh:", "Address already in use", "pick a free port")


def test_two_runs_told_to_use_the_same_hub_port(tiny, tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ZenohNetwork(ZenohConfig(endpoints=(endpoint,))):  # the first run's hub, holding the port
        status, err = run_tiny(tiny, *ZENOH, "--set", f'comms.zenoh.endpoints=["{endpoint}"]')
    assert status == 2
    one_line(err, "Address already in use", endpoint)
    # a sweep would start such runs side by side: refused before any of them starts
    status, err = swarm(
        "sweep", tiny, "--quiet", "--workers", "2", "--out", tmp_path / "sweep", *ZENOH,
        "--set", f'comms.zenoh.endpoints=["{endpoint}"]', "--set", "follower.gain=1,2",
    )  # fmt: skip
    assert status == 2
    one_line(err, "side by side", endpoint, "--workers 1")
    assert not (tmp_path / "sweep").exists()


def test_a_refused_run_leaves_what_its_folder_had(tiny):
    out = tiny.parent / "out"
    out.mkdir()
    (out / "metrics.json").write_text('{"kept": true}')
    status, _ = run_tiny(tiny, "--set", "world.dt=1e-9")
    assert status == 2
    assert json.loads((out / "metrics.json").read_text()) == {"kept": True}


def test_metrics_json_is_strict_json_with_null_for_nan(tiny):
    status, _ = run_tiny(tiny, "--set", "leadership.enabled=true", "--duration", "2.5")
    assert status == 0
    text = (tiny.parent / "out" / "metrics.json").read_text()

    def refuse(constant):
        raise AssertionError(f"metrics.json holds {constant}, which is not JSON")

    json.loads(text, parse_constant=refuse)
    assert "null" in text  # the formation error before anyone moved: no samples, so null


MCAP_MAGIC = b"\x89MCAP0\r\n"
REPLAY_CASES = {
    "a text file": (b"t,x,y\n0,0,0\n", "not an MCAP file"),
    "random bytes": (bytes(range(256)) * 4, "not an MCAP file"),
    "magic then garbage": (MCAP_MAGIC + b"garbagegarbagegarbage" * 10, "damaged before any scene"),
}


@pytest.mark.parametrize("case", list(REPLAY_CASES))
def test_replaying_what_is_not_a_run_log(case, tmp_path):
    data, needle = REPLAY_CASES[case]
    log = tmp_path / "run.mcap"
    log.write_bytes(data)
    status, err = swarm("replay", log, "--out", tmp_path / "replay")
    assert status == 2
    one_line(err, str(log), needle)


OTHER_CASES = {
    "pattern --samples 0": (["pattern", "spiral", "--samples", "0"], ["samples", ">= 2", "got 0"]),
    "pattern --samples 1 of the word": (["pattern", "love", "--samples", "1"], ["samples", "got 1"]),
    "pattern --samples 10^9": (["pattern", "spiral", "--samples", "1000000000"], ["MAX_SAMPLES"]),
    "stress --duration nan": (["stress", "--runs", "1", "--duration", "nan"], ["duration", "nan"]),
    "stress --duration inf": (["stress", "--runs", "1", "--duration", "inf"], ["duration", "finite"]),
    "stress --duration 10^9": (["stress", "--runs", "1", "--duration", "1e9"], ["MAX_DURATION"]),
    "reproduce --scale nan": (["reproduce", "--scale", "nan"], ["scale", "nan"]),
    "reproduce --scale 1000": (["reproduce", "--scale", "1000"], ["MAX_SCALE"]),
    "a bad argument": (["run", "wedge", "--duration", "soon"], ["--duration", "'soon'", "--help"]),
}


@pytest.mark.parametrize("case", list(OTHER_CASES))
def test_other_commands_refuse_on_one_line(case, tmp_path):
    args, needles = OTHER_CASES[case]
    status, err = swarm(*args, *(["--out", tmp_path / "out"] if args[0] in ("pattern", "reproduce") else []))
    assert status == 2
    one_line(err, f"swarm {args[0]}: error:", *needles)
    assert not (tmp_path / "out").exists()


GOOD_CSV = "t,ax,ay\n0,0,0\n0.1,1,1\n0.2,1,1\n0.3,1,1\n"
CSV_CASES = {
    "a 1000 s gap": ("t,ax,ay\n0,0,0\n0.1,1,1\n0.2,1,1\n1000.2,1,1\n1000.3,1,1\n", ["line 5", "1000 s"]),
    "ax twice": ("t,ax,ay,ax\n0,0,0,5\n0.1,1,1,5\n0.2,1,1,5\n", ["line 1", "'ax' appears 2 times", "2, 4"]),
    "a row too long": ("t,ax,ay\n0,0,0\n0.1,1,1,7\n0.2,1,1\n", ["line 3", "4 cells", "header has 3"]),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_reconstruct_refuses_a_broken_log_naming_the_line(case, tmp_path):
    text, needles = CSV_CASES[case]
    path, out = tmp_path / "in.csv", tmp_path / "out.csv"
    path.write_text(text)
    out.write_text("an earlier reconstruction\n")
    status, err = swarm("reconstruct", path, "--out", out)
    assert status == 2
    one_line(err, str(path), *needles)
    assert out.read_text() == "an earlier reconstruction\n"  # nothing already written is lost


@pytest.mark.parametrize("v0", ["nan,0", "0,inf", "-inf,1"])
def test_reconstruct_refuses_a_non_finite_initial_velocity(v0, tmp_path):
    path = tmp_path / "in.csv"
    path.write_text(GOOD_CSV)
    status, err = swarm("reconstruct", path, f"--v0={v0}", "--out", tmp_path / "out.csv")
    assert status == 2
    one_line(err, "--v0", "finite", repr(v0))
    assert not (tmp_path / "out.csv").exists()


def test_reconstruct_will_not_overwrite_its_input(tmp_path):
    path = tmp_path / "in.csv"
    path.write_text(GOOD_CSV)
    status, err = swarm("reconstruct", path, "--out", path)
    assert status == 2
    one_line(err, "--out is the input file")
    assert path.read_text() == GOOD_CSV


def test_reconstruct_warns_once_when_the_codec_clips(tmp_path):
    path, out = tmp_path / "in.csv", tmp_path / "out.csv"
    path.write_text("t,ax,ay\n0,0,0\n0.1,100,0\n0.2,-100,0\n0.3,1,1\n")
    status, err = swarm("reconstruct", path, "--out", out)
    assert status == 0 and out.exists()
    one_line(err, "warning", "2 of 4 samples", "clipped")
    status, err = swarm("reconstruct", path, "--method", "paper", "--out", out)  # float magnitudes: no clip
    assert status == 0 and err == ""


# --- every key of the schema, hostile values ------------------------------------------------------


def _options(hint: typing.Any) -> list[typing.Any]:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(hint) if a is not type(None)]
    return [hint]


def _entry(hint: typing.Any) -> type | None:
    """The dataclass of an array of tables (``tuple[Spec, ...]``), else None."""
    args = typing.get_args(hint)
    return (
        args[0] if typing.get_origin(hint) is tuple and args and dataclasses.is_dataclass(args[0]) else None
    )


TABLES = {spec.CommsSpec: {"zenoh": ZenohConfig}, spec.RobotSpec: {"limits": spec.LIMITS["diff"]}}
"""The free-form tables ``load`` builds into a schema of their own, beside the dataclass fields."""


def schema_leaves(cls: type, prefix: str = "") -> list[tuple[str, typing.Any, type]]:
    """Every ``(dotted key, hint, its table's class)`` of ``cls`` and the tables under it.

    An array of tables is one leaf (its entries are reached through :func:`targets`).
    """
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key, hint = f"{prefix}{f.name}", hints[f.name]
        out.append((key, hint, cls))
        inner = TABLES.get(cls, {}).get(f.name) or next(
            (o for o in _options(hint) if dataclasses.is_dataclass(o)), None
        )
        if inner is not None:
            out += schema_leaves(inner, key + ".")
    return out


def _plausible(hint: typing.Any) -> typing.Any:
    """A value of the right type for a required field, so the hostile one is what gets checked."""
    kind = _options(hint)[0]
    return {float: 0.5, int: 0, str: "circle"}.get(kind, [])


def required(cls: type) -> dict[str, typing.Any]:
    """A plausible value for every field of ``cls`` that has no default."""
    hints = typing.get_type_hints(cls)
    return {
        f.name: _plausible(hints[f.name])
        for f in dataclasses.fields(cls)
        if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }


def override(key: str, hint: typing.Any, field: str | None, value: typing.Any) -> str:
    """``key=value`` for ``--set``; for an array of tables, one entry with ``field`` set to ``value``."""
    entry = _entry(_options(hint)[0])
    if entry is None or field is None:
        return f"{key}={toml_value(value)}"
    row = required(entry)
    head, _, rest = field.partition(".")
    row[head] = {rest: value} if rest else value
    return f"{key}={toml_value([row])}"


def targets(leaves: list[tuple[str, typing.Any, type]]) -> list[tuple[str, typing.Any, str | None]]:
    """Every key (``comms.faults.loss``), and every field of an entry of every array of tables."""
    out: list[tuple[str, typing.Any, str | None]] = [(key, hint, None) for key, hint, _ in leaves]
    for key, hint, _ in leaves:
        entry = _entry(_options(hint)[0])
        if entry is None:
            continue
        out += [(key, hint, f.name) for f in dataclasses.fields(entry) if f.init]
        for name, table in TABLES.get(entry, {}).items():
            out += [(key, hint, f"{name}.{f.name}") for f in dataclasses.fields(table)]
    return out


LEAVES = schema_leaves(Scenario)
TARGETS = targets(LEAVES)

NASTY = [
    math.nan,
    math.inf,
    -math.inf,
    10**18,
    10**30,
    -(10**18),
    -1,
    0,
    1e-300,
    5e-324,
    1e308,
    2.5,
    "",
    True,
]
HOSTILE = st.recursive(
    st.sampled_from(NASTY) | st.floats() | st.integers() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=5,
)
ASSIGNMENTS = st.lists(
    st.tuples(st.sampled_from(TARGETS), HOSTILE).map(lambda pair: override(*pair[0], pair[1])),
    min_size=1,
    max_size=2,
)


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzz") / "tiny.toml"
    path.write_text(TINY)
    return path


def test_the_fuzzed_keys_are_the_schema():
    keys = {key for key, _, _ in TARGETS}
    assert {
        "duration",
        "world.dt",
        "leadership.crashes",
        "comms.faults.partitions",
        "comms.zenoh.timeout",
    } <= keys
    fields = {f"{key}[].{field}" for key, _, field in TARGETS if field}
    assert {"robots[].count", "robots[].limits.track_width", "comms.faults.partitions[].end"} <= fields


def test_a_key_with_a_line_break_is_named_on_one_line(tiny_file):
    """An override's table may have any key; a line break in one is shown escaped (the fuzz below
    found ``formation.\\n`` printed over two lines)."""
    with pytest.raises(ScenarioError) as caught:
        spec.load(tiny_file, ['formation={"a\\nb" = 1}'])
    assert str(caught.value).startswith(str(tiny_file)) and "\n" not in str(caught.value)
    assert "'formation.a\\nb'" in str(caught.value)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(assignments=ASSIGNMENTS)
def test_a_hostile_value_is_refused_on_one_line_or_loads(tiny_file, assignments):
    try:
        scenario = spec.load(tiny_file, assignments)
    except ScenarioError as exc:
        assert str(exc).startswith(str(tiny_file)) and "\n" not in str(exc)
    else:
        assert isinstance(scenario, Scenario)


def field_hint(key: str, hint: typing.Any, field: str | None) -> typing.Any:
    """The type of what ``override(key, hint, field, value)`` sets."""
    if field is None:
        return hint
    entry = _entry(_options(hint)[0])
    head, _, rest = field.partition(".")
    return typing.get_type_hints(TABLES[entry][head])[rest] if rest else typing.get_type_hints(entry)[head]


def odd(hint: typing.Any) -> st.SearchStrategy:
    """Values of the right type at odd sizes (0, negative, a billionth, a billion, 10^18): they load
    more often than :data:`HOSTILE` ones, and so reach the run."""
    kind = _options(hint)[0]
    if kind is float:
        return st.sampled_from([0.0, 0.5, 1.0, 3.0, -1.0, 1e-9, 1e9])
    if kind is int:
        return st.sampled_from([0, 1, 2, 3, -1, 10**18])
    if kind is bool:
        return st.booleans()
    if kind is str:
        return st.sampled_from(["", "x", "circle", "start", "paper", "noiseless", "line", "peer"])
    args = typing.get_args(kind)
    if typing.get_origin(kind) is tuple and args and not dataclasses.is_dataclass(args[0]):
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(odd(args[0]), max_size=3)
        return st.tuples(*(odd(a) for a in args)).map(list)
    return HOSTILE


ODD_ASSIGNMENTS = st.lists(
    st.sampled_from(TARGETS).flatmap(lambda t: odd(field_hint(*t)).map(lambda v: override(*t, v))),
    min_size=1,
    max_size=2,
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(overrides=ODD_ASSIGNMENTS)
def test_a_run_of_an_odd_scenario_completes_or_fails_on_one_line(tiny_file, overrides):
    try:
        scenario = spec.load(tiny_file, overrides)
    except ScenarioError:
        return
    ticks = 2.5 / scenario.world.dt * scenario.world.substeps
    if ticks > 50_000 or scenario.robot_count > 20:  # legitimate, only slow: not what this is about
        return
    quick = ["comms.transport=local", "output.log=false", "output.plot=false", "output.gif=false"]
    sets = [arg for text in [*overrides, *quick] for arg in ("--set", text)]
    status, err = swarm(
        "run", tiny_file, *sets, "--duration", "2.5", "--quiet", "--out", tiny_file.parent / "o"
    )
    assert status in (0, 2), err
    if status == 2:
        one_line(err, "swarm run: error:")
    else:
        assert err == "", err


FLOAT_KEYS = {key: owner for key, hint, owner in LEAVES if float in _options(hint)}


@pytest.mark.parametrize("key", list(FLOAT_KEYS))
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_every_number_key_refuses_nan_and_inf_naming_the_file_and_key(key, value, tiny):
    parent, _, name = key.rpartition(".")
    # the other required keys of its table (the file has the top level's)
    siblings = {k: v for k, v in required(FLOAT_KEYS[key]).items() if k != name and parent}
    with pytest.raises(ScenarioError) as caught:
        spec.load(tiny, [f"{key}={value}", *(f"{parent}.{k}={toml_value(v)}" for k, v in siblings.items())])
    assert f"{tiny}: '{key}' must be a finite number, got {value}" == str(caught.value)


def test_a_partition_may_last_for_ever(tiny):
    partition = "[{start = 1.0, end = inf, groups = [[0], [1, 2]]}]"
    scenario = spec.load(tiny, [f"comms.faults.partitions={partition}"])
    assert scenario.comms.faults.partitions[0].end == math.inf


@pytest.mark.parametrize("value", [1.5, np.float64(-2.0), np.float32(0.25), 3, np.int64(4), Fraction(1, 3)])
def test_a_number_is_any_real_as_a_float(value):
    from comms.checks import number

    assert number("x", value) == float(value) and type(number("x", value)) is float


@pytest.mark.parametrize("value", [True, np.bool_(True), "1", None, 1j, math.nan, np.float64(math.nan)])
def test_what_is_not_a_real_number_is_refused_by_name(value):
    from comms.checks import number

    with pytest.raises(ValueError, match="x must be a number"):
        number("x", value)
    with pytest.raises(ValueError, match="x must be finite"):
        number("x", math.inf)
    assert number("x", -math.inf, finite=False) == -math.inf
