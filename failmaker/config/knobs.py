"""Config fields that carry their help text and valid values (`knob`), and their checks."""

from __future__ import annotations

import functools
import numbers
import types
import typing
from dataclasses import MISSING, dataclass, field
from typing import Any

from failmaker.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """The valid values of a numeric option (of each entry, for a list field)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # lo itself is not valid
    hi_open: bool = False

    def __contains__(self, v: float) -> bool:  # written so that NaN is outside
        return (self.lo is None or (v > self.lo if self.lo_open else v >= self.lo)) and (
            self.hi is None or (v < self.hi if self.hi_open else v <= self.hi)
        )

    def __str__(self) -> str:
        if self.hi is None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"


POSITIVE, NON_NEGATIVE, AT_LEAST_1, UNIT = Range(0, lo_open=True), Range(0), Range(1), Range(0, 1)


def knob(
    default: Any = MISSING,
    *,
    help: str,
    range: Range | None = None,
    choices: tuple[str, ...] | None = None,
    flag: bool = True,
    **kw: Any,
) -> Any:
    """A config field with its help text (the `train` flag's, generated from it), the valid range
    of a numeric field, the valid values of a string field; flag=False: no `train` flag of its own."""
    return field(default=default, metadata={"help": help, "range": range, "choices": choices, "flag": flag}, **kw)


@functools.lru_cache(maxsize=None)
def field_type(cls: type, name: str) -> tuple[type, str]:
    """A dataclass field's value type (int, float, str, bool, dict) and shape: "one" (one value),
    "many" (a tuple of them: hidden) or "one-or-many" (one value or a list: noise_sigma)."""
    hint = typing.get_type_hints(cls)[name]
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    options = [t for t in (typing.get_args(hint) if union else (hint,)) if t is not type(None)]
    if typing.get_origin(options[0]) is dict:
        return dict, "one"
    one = [t for t in options if typing.get_origin(t) is None]
    many = [typing.get_args(t)[0] for t in options if typing.get_origin(t) in (list, tuple)]
    return (one or many)[0], "one" if not many else "many" if not one else "one-or-many"


def check_number(cls: type, name: str, value: Any, rng: Range, label: str | None = None) -> None:
    """ConfigError naming `label` (default: the field's name) unless the numeric field `name` of cls
    holds a number in rng (a list field: one or more)."""
    kind, shape = field_type(cls, name)
    number = numbers.Integral if kind is int else numbers.Real
    listed = isinstance(value, (list, tuple))
    values = list(value) if listed else [value]
    if (
        (shape == "one" and listed)
        or (shape == "many" and not listed)
        or not values
        or not all(isinstance(v, number) and not isinstance(v, bool) and v in rng for v in values)
    ):
        one, some = ("an integer", "integers") if kind is int else ("a number", "numbers")
        want = {
            "one": f"{one} {rng}",
            "many": f"one or more {some} {rng}",
            "one-or-many": f"{one} {rng} or a list of such {some}",
        }[shape]
        raise ConfigError(f"{label or name} must be {want}, got {value!r}")
