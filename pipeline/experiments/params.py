"""Typed experiment options: ``exanav experiment NAME --set KEY=VALUE`` checked against a schema.

An experiment declares its options as :class:`Parameter` values, most of them read off the
fields of its settings dataclass (:func:`parameters_of`). :func:`parse_options` turns the
command line's ``KEY=VALUE`` items into Python values of those types, or raises
:class:`ConfigError` with one line naming the item, the rule and the valid keys. Ranges and
relations between options stay with the settings' own checks (``__post_init__``), which
then see values of the right type.

Values are read as JSON where that makes sense (``true``, ``0.004``, ``[1, 29]``,
``{"no_load_rpm": 400}``); a number may also be written plainly, a list as ``a,b,c``, a
size as ``160x120``, a boolean as ``yes``/``no``, and ``none`` clears an optional value.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = [
    "ConfigError",
    "Parameter",
    "parameters_of",
    "parse_options",
    "parser_for",
    "settings_of",
]

_T = TypeVar("_T")


class ConfigError(ValueError):
    """An experiment option is unknown or has a value of the wrong type or shape."""


@dataclass(frozen=True)
class Parameter:
    """One option of an experiment.

    Attributes
    ----------
    name : str
        The ``KEY`` of ``--set KEY=VALUE``.
    kind : str
        What VALUE must be, for messages and help (``"number"``, ``"integer or none"``).
    parse : callable
        ``parse(text) -> value``; raises ValueError (its message says what was expected).
    """

    name: str
    kind: str
    parse: Callable[[str], Any]


def _json(text: str) -> Any:
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        return text


def _bool(text: str) -> bool:
    word = text.strip().lower()
    if word in ("true", "yes", "on", "1"):
        return True
    if word in ("false", "no", "off", "0"):
        return False
    raise ValueError("must be true or false")


def _float_value(value: Any) -> float:
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError("must be a number") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError("must be a number")
    if not math.isfinite(value):
        raise ValueError("must be a finite number")
    return float(value)


def _int_value(value: Any) -> int:
    if isinstance(value, str):
        try:
            value = int(value)
        except ValueError:
            raise ValueError("must be an integer") from None
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError("must be an integer")
    if abs(value) > 2**31 - 1:
        raise ValueError("is too large (at most 2147483647)")
    return value


def _str_value(value: Any, text: str) -> str:
    return value if isinstance(value, str) else text


_SCALARS: dict[Any, tuple[str, Callable[[Any], Any]]] = {
    float: ("number", _float_value),
    int: ("integer", _int_value),
}


def _items(value: Any, numeric: bool) -> list[Any]:
    """Return the items of a JSON list, or of ``a,b,c`` text (numbers also ``WxH``)."""
    if isinstance(value, list):
        return value
    if isinstance(value, str):
        sep = "x" if numeric and "," not in value and "x" in value.lower() else ","
        text = value.lower() if sep == "x" else value
        return [t.strip() for t in text.split(sep) if t.strip()]
    return [value]


def _sequence(item: Any, length: int | None) -> tuple[str, Callable[[str], Any]]:
    kind, one = _element(item)
    shape = f"{length} {kind}s" if length else f"list of {kind}s"
    numeric = item in _SCALARS
    example = "160x120, 160,120 or [160, 120]" if numeric else "a,b or [\"a\", \"b\"]"

    def parse(text: str) -> tuple:
        values = _items(_json(text), numeric)
        if length is not None and len(values) != length:
            raise ValueError(f"must be {length} {kind}s (e.g. {example}), not {len(values)}")
        if not values:
            raise ValueError(f"must be a non-empty {shape}")
        return tuple(one(v) for v in values)

    return shape, parse


def _element(hint: Any) -> tuple[str, Callable[[Any], Any]]:
    if hint in _SCALARS:
        return _SCALARS[hint]
    if hint is str:
        return "text", lambda v: v if isinstance(v, str) else json.dumps(v)
    raise TypeError(f"no --set parser for list items of type {hint!r}")


def parser_for(hint: Any) -> tuple[str, Callable[[str], Any]]:
    """Return ``(kind, parse)`` for a type hint: float, int, bool, str, tuples, dict, Optional.

    Raises
    ------
    TypeError
        For a hint with no command-line form (the experiment must declare a Parameter).
    """
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"no --set parser for type {hint!r}: declare a Parameter")
        kind, inner = parser_for(rest[0])

        def optional(text: str) -> Any:
            if text.strip().lower() in ("none", "null"):
                return None
            try:
                return inner(text)
            except ValueError as exc:
                raise ValueError(f"{exc} (or none)") from None

        return f"{kind} or none", optional
    if hint is bool:
        return "true or false", lambda text: _bool(str(_json(text)))
    if hint is str:
        return "text", lambda text: _str_value(_json(text), text)
    if hint in _SCALARS:
        kind, one = _SCALARS[hint]
        return kind, lambda text: one(_json(text))
    origin = typing.get_origin(hint)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _sequence(args[0], None)
        if args and all(a == args[0] for a in args):
            return _sequence(args[0], len(args))
    if origin is dict or hint is dict:
        return "JSON object", _object
    raise TypeError(f"no --set parser for type {hint!r}")


def _object(text: str) -> dict:
    value = _json(text)
    if not isinstance(value, dict):
        raise ValueError('must be a JSON object, e.g. \'{"no_load_rpm": 400}\'')
    return value


def parameters_of(cls: type, *, exclude: Iterable[str] = ()) -> tuple[Parameter, ...]:
    """Return a Parameter per field of dataclass ``cls`` (but ``exclude``), typed by its hints."""
    hints = typing.get_type_hints(cls)
    skip = set(exclude)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        kind, parse = parser_for(hints[f.name])
        out.append(Parameter(f.name, kind, parse))
    return tuple(out)


def settings_of(cls: type[_T], options: dict[str, Any], *, tuples: Iterable[str] = ()) -> _T:
    """Build the settings dataclass ``cls`` from an experiment's ``**options``.

    Parameters
    ----------
    cls : type
        A dataclass whose fields are the experiment's options.
    options : dict
        Field values by name; lists given for the ``tuples`` fields become tuples (JSON,
        and callers writing ``[a, b]``, give lists where the frozen settings keep tuples).
    tuples : iterable of str
        Names of the tuple-valued fields.

    Raises
    ------
    ValueError
        For a key that is not a field of ``cls`` (the message lists the fields).
    """
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    bad = sorted(set(options) - known)
    if bad:
        raise ValueError(f"unknown option(s) {bad}; use {cls.__name__} fields "
                         f"({', '.join(sorted(known))})")
    values = dict(options)
    for name in tuples:
        if isinstance(values.get(name), list):
            values[name] = tuple(values[name])
    return cls(**values)


def _describe(parameters: Sequence[Parameter]) -> str:
    return ", ".join(f"{p.name} ({p.kind})" for p in sorted(parameters, key=lambda p: p.name))


def parse_options(
    items: Sequence[str], parameters: Sequence[Parameter], *, experiment: str = "the experiment"
) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` items against ``parameters``; return ``{KEY: value}``.

    Raises
    ------
    ConfigError
        For an item that is not ``KEY=VALUE``, an unknown or repeated key, or a value of
        the wrong type or shape; the message names the item, the rule and the valid keys.
    """
    by_name = {p.name: p for p in parameters}
    options: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item!r} must look like KEY=VALUE; {experiment} takes "
                              f"{_describe(parameters) or 'no options'}")
        param = by_name.get(key)
        if param is None:
            raise ConfigError(f"--set {item!r}: {experiment} has no option {key!r}; it takes "
                              f"{_describe(parameters) or 'no options'}")
        if key in options:
            raise ConfigError(f"--set {key}= is given twice; give each option once")
        try:
            options[key] = param.parse(text)
        except ValueError as exc:
            raise ConfigError(f"--set {item!r}: {key} {exc}") from None
    return options
