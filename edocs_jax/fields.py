"""The valid values of a config field, declared with the field (:func:`field`).

A :class:`Valid` says which values a field accepts and how to say so in an error
("must be an integer >= 1"); :mod:`edocs_jax.config` declares each of its fields with one.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Collection
from typing import Any


@dataclasses.dataclass(frozen=True)
class Valid:
    """The values a field takes: those ``ok`` accepts, said as ``what`` ("an integer >= 1"; a
    callable where choices are read only when a value is refused) and as ``many`` in a tuple;
    ``none``: None is valid too, and means this ("": no gloss)."""

    ok: Callable[[Any], bool]
    what: str | Callable[[], str]
    many: str = ""
    none: str | None = None

    def accepts(self, value: Any) -> bool:
        return (value is None and self.none is not None) or self.ok(value)

    def message(self) -> str:
        what = self.what() if callable(self.what) else self.what
        none = "" if self.none is None else f"None ({self.none}) or " if self.none else "None or "
        return f"must be {none}{what}"

    def or_none(self, meaning: str = "") -> Valid:
        return dataclasses.replace(self, none=meaning)


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def integer(low: int, below: int | None = None) -> Valid:
    """An integer >= ``low`` (and < ``below``, shown as 2**n where it is a power of two)."""
    shown = below if below is None or below & (below - 1) else f"2**{below.bit_length() - 1}"
    bound = f">= {low}" if below is None else f"in [{low}, {shown})"
    ok = lambda v: isinstance(v, int) and not isinstance(v, bool) and low <= v < (below or math.inf)  # noqa: E731
    return Valid(ok, f"an integer {bound}", f"integers {bound}")


def number(low: float, high: float | None = None, *, above: bool = False) -> Valid:
    """A number in [``low``, ``high``], or a finite one >= ``low`` (> ``low`` with ``above``)."""
    if high is not None:
        bound = f"in [{low:g}, {high:g}]"
        return Valid(lambda v: _is_real(v) and low <= v <= high, f"a number {bound}", f"numbers {bound}")
    bound = f"{'>' if above else '>='} {low:g}"
    ok = lambda v: _is_real(v) and (v > low if above else v >= low)  # noqa: E731
    return Valid(ok, f"a finite number {bound}", f"finite numbers {bound}")


def one_of(choices: Collection[str], *, quote: bool = True, sort: bool = False) -> Valid:
    """A name among ``choices``, read when checked (a registry may grow)."""
    shown = lambda: ", ".join((repr if quote else str)(c) for c in (sorted(choices) if sort else choices))  # noqa: E731
    return Valid(lambda v: isinstance(v, str) and v in choices, lambda: f"one of {shown()}")


def tuple_of(item: Valid, *, empty: bool) -> Valid:
    """A tuple of ``item``'s values, possibly ``empty``."""
    what = f"a tuple of {item.many} (possibly empty)" if empty else f"a non-empty tuple of {item.many}"
    return Valid(lambda v: isinstance(v, tuple) and (empty or len(v) > 0) and all(map(item.ok, v)), what)


POSITIVE = integer(1)
FLAG = Valid(lambda v: isinstance(v, bool), "True or False")
PATH = Valid(lambda v: isinstance(v, (str, os.PathLike)) and bool(os.fspath(v)), "a non-empty path", none="")


def field(default: Any, valid: Valid) -> Any:
    """A Config field: its default, and its valid values (the field's ``valid`` metadata)."""
    return dataclasses.field(default=default, metadata={"valid": valid})
