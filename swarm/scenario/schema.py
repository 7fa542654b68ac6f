"""Strict conversion of parsed TOML into frozen dataclasses, with errors that say where.

A scenario file is small and declarative; a typo in it must not be silently
ignored. :func:`build` walks a dataclass's fields with their type hints and
converts a TOML table into it: an unknown key, a missing required key or a
value of the wrong type raises :class:`ScenarioError` with one line naming the
file, the dotted key and what was expected; a value the dataclass's own
``__post_init__`` refuses is reported the same way. A number must be finite
(NaN is never a setting, and ``inf`` only where :data:`INFINITE` says it means
something), and 0 or between :data:`SMALLEST` and :data:`LARGEST` in size.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

SMALLEST, LARGEST = 1e-9, 1e9
"""The sizes a number of a file may have, besides 0: every one is a length, a time, a rate, a gain
or a fraction of a robot swarm, none is near a billionth or a billion, and far beyond either the
physics and the filters divide by 0 or overflow."""

INFINITE = frozenset({"comms.faults.Partition.end"})
"""The number fields where ``inf`` means something (a partition that never heals), as
``module.Class.field``; every other number of a file must be finite."""


class ScenarioError(ValueError):
    """A scenario file is wrong; the message is one line naming file and key.

    A key or value that holds a line break or another unprintable character
    (an override's table may have any key) shows it escaped, as Python writes
    it, so that the message stays one line:

    >>> str(ScenarioError("x.toml: unknown key 'formation.\\n'"))
    "x.toml: unknown key 'formation.\\\\n'"
    """

    def __init__(self, message: str) -> None:
        super().__init__(
            "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in message)
        )


def build(cls: type[T], data: Any, file: Path | str, key: str = "") -> T:
    """Convert the table ``data`` found at ``key`` of ``file`` into ``cls``.

    >>> @dataclasses.dataclass(frozen=True)
    ... class Box:
    ...     size: float = 1.0
    ...     tags: tuple[str, ...] = ()
    >>> build(Box, {"size": 2, "tags": ["a"]}, "demo.toml", "box")
    Box(size=2.0, tags=('a',))
    >>> build(Box, {"sise": 2}, "demo.toml", "box")
    Traceback (most recent call last):
    ...
    swarm.scenario.schema.ScenarioError: demo.toml: unknown key 'box.sise' (expected one of: size, tags)
    """
    where = key or "the top level"
    if not isinstance(data, dict):
        raise ScenarioError(f"{file}: '{where}' must be a table, got {_kind(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for name in data:
        if name not in fields:
            raise ScenarioError(
                f"{file}: unknown key '{_join(key, name)}' (expected one of: {', '.join(fields)})"
            )
    kwargs = {}
    for name, field in fields.items():
        if name in data:
            infinite = f"{cls.__module__}.{cls.__qualname__}.{name}" in INFINITE
            kwargs[name] = _convert(data[name], hints[name], file, _join(key, name), infinite)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ScenarioError(f"{file}: missing key '{_join(key, name)}'")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ScenarioError(f"{file}: '{key}': {exc}" if key else f"{file}: {exc}") from None


def _convert(value: Any, hint: Any, file: Path | str, key: str, infinite: bool = False) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        errors = []
        for option in options:
            try:
                return _convert(value, option, file, key, infinite)
            except ScenarioError as exc:
                errors.append(exc)
        raise errors[0]
    if dataclasses.is_dataclass(hint):
        return build(hint, value, file, key)
    if origin is tuple:
        if not isinstance(value, list):
            raise ScenarioError(f"{file}: '{key}' expected an array, got {_kind(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], file, f"{key}[{i}]", infinite) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{file}: '{key}' expected an array of {len(args)} items, got {len(value)}")
        return tuple(
            _convert(v, a, file, f"{key}[{i}]", infinite)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ScenarioError(f"{file}: '{key}' expected a table, got {_kind(value)}")
        _free_numbers(value, file, key)
        return dict(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{file}: '{key}' expected a number, got {_kind(value)}")
        return _number(value, file, key, infinite)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{file}: '{key}' expected an integer, got {_kind(value)}")
        return value
    if hint is Path:
        if not isinstance(value, str) or not value:
            raise ScenarioError(f"{file}: '{key}' expected a path, got {_kind(value)}")
        return Path(value)
    if hint in (str, bool):
        if not isinstance(value, hint):
            raise ScenarioError(
                f"{file}: '{key}' expected {'a string' if hint is str else 'true or false'}, "
                f"got {_kind(value)}"
            )
        return value
    raise TypeError(f"schema type {hint!r} of '{key}' is not supported")  # a bug in our dataclasses


def _number(value: int | float, file: Path | str, key: str, infinite: bool = False) -> float:
    """A number of a file as a float: finite (but for :data:`INFINITE`), 0 or of a sane size."""
    try:
        number = float(value)
    except OverflowError:  # an integer beyond any float
        raise ScenarioError(
            f"{file}: '{key}' is too large a number ({len(str(abs(value)))} digits)"
        ) from None
    if math.isnan(number) or (math.isinf(number) and not infinite):
        raise ScenarioError(f"{file}: '{key}' must be a finite number, got {value}")
    if math.isfinite(number) and number != 0 and not SMALLEST <= abs(number) <= LARGEST:
        raise ScenarioError(
            f"{file}: '{key}' must be 0 or between {SMALLEST:g} and {LARGEST:g} in size, got {value:g}"
        )
    return number


def _free_numbers(value: Any, file: Path | str, key: str) -> None:
    """The numbers of a free-form table (a motion, limits, Zenoh settings), checked like the others."""
    if isinstance(value, dict):
        for name, item in value.items():
            _free_numbers(item, file, _join(key, str(name)))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _free_numbers(item, file, f"{key}[{i}]")
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        _number(value, file, key)


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _kind(value: Any) -> str:
    names = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }
    text = repr(value) if not isinstance(value, (list, dict)) else ""
    return f"{names.get(type(value), type(value).__name__)} {text}".strip()
