"""Type and range checks of the frozen config dataclasses, driven by their annotations.

A config value reaches the env from Python, from JSON on the command line (`--env sim.dt=true`) and
from stored configs. A wrong type or a value out of range must fail when the config is built, in one
line that names the dotted key, the value and what is valid, instead of training garbage (a JSON
`true` is the number 1 to Python) or failing later as a raw TypeError. One generic walker does it for
every field: the annotation gives the type, a small per-class table (`@checked(key, field=range)`)
gives the range, and the class's own `__post_init__` keeps only checks that relate several fields.

Rules: bool is not a number; an int field takes only ints (2.5 and 2.0 are errors); a float field
also takes an int (JSON `1`) and stores it as a float; a float must lie in its interval (so NaN and
inf never pass); tuple fields take tuples or lists (stored as tuples, so configs stay hashable), of
the annotated length and element types; a nested config field takes only that config (`sim=1` is an
error, not an AttributeError later).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Callable, TypeVar

__all__ = ["BuildCheckError", "Choices", "Interval", "check_fields", "check_low_high", "checked", "config_key",
           "describe", "field_ranges", "field_types", "iv", "one_of"]

T = TypeVar("T")


class BuildCheckError(ValueError):
    """A config value that fails a check only the build can make (against the robot's geometry or
    masses): a user error, reported like a bad --env value."""


def check_low_high(key: str, pair: tuple[float, float]) -> None:
    """A (low, high) range field: low above high is a one-line error naming the key and the value."""
    if not pair[0] <= pair[1]:
        raise ValueError(f"{key} = {pair}: must be a (low, high) pair with low <= high")


@dataclass(frozen=True)
class Interval:
    """A closed, open or half-open interval of numbers; infinite ends are always open."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        above = x > self.lo if self.lo_open or math.isinf(self.lo) else x >= self.lo
        below = x < self.hi if self.hi_open or math.isinf(self.hi) else x <= self.hi
        return above and below

    def __str__(self) -> str:
        lo_open = self.lo_open or math.isinf(self.lo)
        hi_open = self.hi_open or math.isinf(self.hi)
        return f"{'(' if lo_open else '['}{_num(self.lo)}, {_num(self.hi)}{')' if hi_open else ']'}"


def _num(x: float) -> str:
    """A bound as people write it: 1000000 (not 1e+06), 0.01, inf."""
    return str(int(x)) if math.isfinite(x) and x == int(x) else f"{x:g}"


_INTERVAL = re.compile(r"^\s*([\[(])\s*([^,\s]+)\s*,\s*([^\]\s)]+)\s*([\])])\s*$")


def iv(text: str) -> Interval:
    """An interval from its usual notation: "(0, 0.01]", "[1, 100]", "[0, inf)"."""
    m = _INTERVAL.match(text)
    if m is None:
        raise ValueError(f"bad interval {text!r}; write it like '(0, 0.01]' or '[0, inf)'")
    lo, hi = float(m.group(2)), float(m.group(3))
    if not lo <= hi:
        raise ValueError(f"bad interval {text!r}: low end above high end")
    return Interval(lo, hi, m.group(1) == "(", m.group(4) == ")")


@dataclass(frozen=True)
class Choices:
    """The valid values of a string field."""

    values: tuple[str, ...]

    def __str__(self) -> str:
        return f"one of {self.values}"


def one_of(*values: str) -> Choices:
    return Choices(tuple(values))


# A range spec: an Interval (number, or every number of a tuple), a Choices (string), a tuple of specs
# (one per position of a fixed-length tuple, or of each element of a variable-length one), or None.
Spec = Any


def checked(key: str, **ranges: Spec) -> Callable[[type[T]], type[T]]:
    """Class decorator (put it *below* `@dataclass(frozen=True)`): type- and range-check every field.

    `key` is the config's dotted place in the tree ("sim", "sim.contact", "terrain", "train"), so an
    error names the key a user would override. `ranges` maps field names to range specs; a field
    without one gets its type checked only (bools, nested configs, free-form strings).
    """

    def wrap(cls: type[T]) -> type[T]:
        if dataclasses.is_dataclass(cls):
            raise TypeError(f"@checked must sit below @dataclass on {cls.__name__} (it wraps __post_init__)")
        unknown = sorted(set(ranges) - set(cls.__dict__.get("__annotations__", {})))
        if unknown:
            raise TypeError(f"@checked ranges for {cls.__name__} name no field: {unknown}")
        own_post_init = cls.__dict__.get("__post_init__")

        def __post_init__(self: Any) -> None:
            check_fields(self)
            if own_post_init is not None:
                own_post_init(self)

        __post_init__.__doc__ = own_post_init.__doc__ if own_post_init is not None else None
        cls.__post_init__ = __post_init__  # type: ignore[attr-defined]
        cls.__config_key__ = key  # type: ignore[attr-defined]
        cls.__field_ranges__ = dict(ranges)  # type: ignore[attr-defined]
        return cls

    return wrap


def config_key(cls: type) -> str:
    """The dotted key of a `@checked` config class ("sim", "terrain", ...)."""
    return cls.__config_key__  # type: ignore[attr-defined]


def field_ranges(cls: type) -> dict[str, Spec]:
    """The range table of a `@checked` config class (field name -> spec)."""
    return dict(cls.__field_ranges__)  # type: ignore[attr-defined]


@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """Resolved annotations of a dataclass's fields (the modules use `from __future__ import annotations`)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def check_fields(cfg: Any) -> None:
    """Check (and normalise: int -> float, list -> tuple) every field of `cfg` against its annotation."""
    cls = type(cfg)
    key, ranges = config_key(cls), field_ranges(cls)
    for name, tp in field_types(cls).items():
        value = getattr(cfg, name)
        fixed = _coerce(value, tp, ranges.get(name), f"{key}.{name}" if key else name)
        if fixed is not value:
            object.__setattr__(cfg, name, fixed)


def describe(tp: Any, spec: Spec = None) -> str:
    """What a value of annotation `tp` (and range `spec`) must be, for error messages."""
    if _optional_of(tp) is not None:
        return f"{describe(_optional_of(tp), spec)} or null"
    if tp is bool:
        return "a bool (true or false)"
    if tp is int or tp is float:
        kind = "an int" if tp is int else "a float"
        return f"{kind} in {spec}" if isinstance(spec, Interval) else kind
    if tp is str:
        return str(spec) if isinstance(spec, Choices) else "a string"
    if dataclasses.is_dataclass(tp):
        return f"a {tp.__name__}"
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        per_position = isinstance(spec, tuple) and all(isinstance(s, Interval) for s in spec)
        if per_position and len(set(spec)) == 1:
            spec, per_position = spec[0], False  # the same range at every position
        each = f", each in {spec}" if isinstance(spec, Interval) else ""
        if per_position:
            each = ", " + ", ".join(f"[{i}] in {s}" for i, s in enumerate(spec))
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a tuple of {_plural(args[0], each)}{each}"
        if len(set(args)) == 1:
            return f"a tuple of {len(args)} {_plural(args[0], each)}{each}"
        return f"a ({', '.join(_name(a) for a in args)}) tuple"
    raise TypeError(f"config annotation {tp!r} is not supported by hexwarp.config_check")


def _name(tp: Any) -> str:
    if typing.get_origin(tp) is tuple:
        return "(" + ", ".join(_name(a) for a in typing.get_args(tp) if a is not Ellipsis) + ")"
    return getattr(tp, "__name__", str(tp))


def _plural(tp: Any, ranged: str = "") -> str:
    """'floats' ('finite floats' where a range follows: inf and nan are in none), 'ints', '(str, float) tuples'."""
    if typing.get_origin(tp) is tuple:
        return f"{_name(tp)} tuples"
    return f"finite {_name(tp)}s" if tp is float and ranged else f"{_name(tp)}s"


def _optional_of(tp: Any) -> Any:
    """X for `X | None` / `Optional[X]`, else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


_NOT_JSON_NUMBER = re.compile(r"\b(inf|infinity|nan)\b", re.IGNORECASE)


def _fail(key: str, value: Any, tp: Any, spec: Spec) -> ValueError:
    # "[0,0,-inf]" on the command line is no JSON, so it arrives as a string: say why it is not numbers
    hint = (" (JSON has no inf or nan: give finite numbers)"
            if isinstance(value, str) and _NOT_JSON_NUMBER.search(value) else "")
    return ValueError(f"{key} = {value!r}: must be {describe(tp, spec)}{hint}")


def _coerce(value: Any, tp: Any, spec: Spec, key: str) -> Any:
    """`value` checked against annotation `tp` and range `spec`, normalised; a ValueError naming `key`."""
    inner = _optional_of(tp)
    if inner is not None:
        if value is not None and dataclasses.is_dataclass(inner) and type(value) is not inner:
            raise ValueError(f"{key} = {value!r}: must be a {inner.__name__} or null")
        return None if value is None else _coerce(value, inner, spec, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(key, value, tp, spec)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise _fail(key, value, tp, spec)
        if isinstance(spec, Interval) and value not in spec:
            raise _fail(key, value, tp, spec)
        return value if type(value) is int else int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise _fail(key, value, tp, spec)
        x = float(value)
        if (isinstance(spec, Interval) and x not in spec) or not math.isfinite(x):
            raise _fail(key, value, tp, spec)
        return value if type(value) is float else x
    if tp is str:
        if not isinstance(value, str) or (isinstance(spec, Choices) and value not in spec.values):
            raise _fail(key, value, tp, spec)
        return value
    if dataclasses.is_dataclass(tp):
        if type(value) is not tp:
            example = f"{key}.{dataclasses.fields(tp)[0].name}=VALUE"
            raise ValueError(f"{key} = {value!r}: must be a {tp.__name__}; override its fields one by one ({example})")
        return value
    if typing.get_origin(tp) is tuple:
        if not isinstance(value, (tuple, list)):
            raise _fail(key, value, tp, spec)
        args = typing.get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        if not variadic and len(value) != len(args):
            raise _fail(key, value, tp, spec)
        elem_types = [args[0]] * len(value) if variadic else list(args)
        if isinstance(spec, tuple) and not variadic and len(spec) == len(args):
            elem_specs = list(spec)  # one spec per position
        else:
            elem_specs = [spec] * len(value)  # the same spec for every element
        out = tuple(_coerce(v, t, s, f"{key}[{i}]") for i, (v, t, s) in enumerate(zip(value, elem_types, elem_specs)))
        return value if type(value) is tuple and all(a is b for a, b in zip(out, value)) else out
    raise TypeError(f"{key}: config annotation {tp!r} is not supported by hexwarp.config_check")
