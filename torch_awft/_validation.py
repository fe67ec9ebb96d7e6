"""Declarative parameter validation shared by every options object (base layer, stdlib only).

In the style of scikit-learn's parameter validation: each options object declares, per
parameter, a list of constraints; a value is valid when any of them accepts it (``None`` in the
list accepts ``None``).  :func:`validate` raises one :class:`~torch_awft.errors.ConfigError`
with one message format, whether the value came from the Python API, a YAML file or the CLI::

    <where>: '<parameter>' must be <allowed values>, got <value received>

Booleans are strict (YAML's ``"no"`` or an ``int`` is not a bool), integers reject ``True`` and
``2.5``, reals reject NaN and (unless a bound is infinite) ±inf.

Every options object registers its constraints and a factory with :func:`register`;
``tests/test_validation.py`` feeds each constrained parameter of each registered object the
values :meth:`Constraint.invalid_examples` proposes and checks the message.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from torch_awft.errors import ConfigError

__all__ = [
    "Boolean", "Constraint", "Interval", "ListOf", "Options", "REGISTRY", "Satisfies",
    "invalid", "register", "validate",
]


class Constraint:
    """One kind of accepted value; ``str(c)`` is its description in the message."""

    def is_satisfied_by(self, value: Any) -> bool:
        raise NotImplementedError

    def invalid_examples(self) -> list[Any]:
        """Values this constraint rejects (for the generated test)."""
        return []


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool) or type(value).__name__ == "bool_"  # numpy.bool_


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not _is_bool(value)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not _is_bool(value)


class Interval(Constraint):
    """A number of ``type`` (``int`` or ``float``; an int is a valid float) in an interval.

    ``low``/``high`` None mean unbounded; ``closed`` is "both", "left", "right" or "neither".
    A float must be finite unless the open side it reaches is given as ``±math.inf``.
    """

    def __init__(self, type: type, low: float | None, high: float | None,
                 closed: str = "both") -> None:
        if type not in (int, float) or closed not in ("both", "left", "right", "neither"):
            raise TypeError(f"Interval({type!r}, closed={closed!r})")
        self.type, self.low, self.high, self.closed = type, low, high, closed

    def is_satisfied_by(self, value: Any) -> bool:
        if not (_is_int(value) if self.type is int else _is_real(value)):
            return False
        v = float(value)
        if math.isnan(v) or (math.isinf(v) and v not in (self.low, self.high)):
            return False
        if self.low is not None:
            left = self.closed in ("both", "left")
            if v < self.low or (v == self.low and not left):
                return False
        if self.high is not None:
            right = self.closed in ("both", "right")
            if v > self.high or (v == self.high and not right):
                return False
        return True

    def __str__(self) -> str:
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        lb = "[" if self.closed in ("both", "left") and self.low is not None else "("
        rb = "]" if self.closed in ("both", "right") and self.high is not None else ")"
        kind = "an int" if self.type is int else "a number"
        return f"{kind} in {lb}{lo}, {hi}{rb}"

    def invalid_examples(self) -> list[Any]:
        out: list[Any] = ["abc", True, float("nan")]
        if self.type is int:
            out.append(2.5)
        for bound, sign in ((self.low, -1), (self.high, 1)):
            if bound is not None and math.isfinite(bound):
                out += [bound + sign, bound]
        return out


class Options(Constraint):
    """One of a fixed set of values (compared by type and value: ``True`` is not ``1``)."""

    def __init__(self, values: Iterable[Any]) -> None:
        self.values = tuple(values)

    def is_satisfied_by(self, value: Any) -> bool:
        try:
            return any(type(value) is type(v) and value == v for v in self.values)
        except Exception:  # an array compared with a string, ...
            return False

    def __str__(self) -> str:
        return f"one of {self.values}"

    def invalid_examples(self) -> list[Any]:
        return ["__invalid__", True, 1]


class Boolean(Constraint):
    """A real ``bool`` (YAML ``true``/``false``); the strings "no"/"yes" and ints are not."""

    def is_satisfied_by(self, value: Any) -> bool:
        return _is_bool(value)

    def __str__(self) -> str:
        return "a bool (true or false)"

    def invalid_examples(self) -> list[Any]:
        return ["no", "yes", 1, 0]


class ListOf(Constraint):
    """A list or tuple (or 1-D array) of values each accepted by ``item``; not a string or a
    mapping.  ``min_len``: the fewest entries allowed."""

    def __init__(self, item: Constraint, min_len: int = 0) -> None:
        self.item, self.min_len = item, min_len

    def is_satisfied_by(self, value: Any) -> bool:
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
            return False
        if getattr(value, "ndim", 1) != 1:
            return False
        # 0-d tensors and numpy scalars as Python numbers
        items = [v.item() if getattr(v, "ndim", None) == 0 and hasattr(v, "item") else v
                 for v in value]
        return len(items) >= self.min_len and all(self.item.is_satisfied_by(v) for v in items)

    def __str__(self) -> str:
        size = "a non-empty list" if self.min_len == 1 else (
            f"a list of at least {self.min_len}" if self.min_len else "a list")
        return f"{size}, each {self.item}"

    def invalid_examples(self) -> list[Any]:
        bad = [v for v in self.item.invalid_examples() if not self.item.is_satisfied_by(v)]
        out: list[Any] = ["abc", {"a": 1}, 5, [bad[0]] if bad else None]
        if self.min_len:
            out.append([])
        return out


class Satisfies(Constraint):
    """Any value for which ``predicate(value)`` is true; ``description`` names them."""

    def __init__(self, predicate: Callable[[Any], bool], description: str,
                 examples: Iterable[Any] = ()) -> None:
        self.predicate, self.description, self.examples = predicate, description, list(examples)

    def is_satisfied_by(self, value: Any) -> bool:
        try:
            return bool(self.predicate(value))
        except Exception:
            return False

    def __str__(self) -> str:
        return self.description

    def invalid_examples(self) -> list[Any]:
        return self.examples


Constraints = Mapping[str, list[Constraint | None]]


def describe(constraints: list[Constraint | None]) -> str:
    """The allowed values of one parameter, in words ("an int in [1, inf) or None")."""
    parts = [str(c) for c in constraints if c is not None]
    if None in constraints:
        parts.append("None")
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]


def invalid(where: str, name: str, allowed: str, value: Any) -> ConfigError:
    """The one message format, for checks that span parameters (``freq0 < n_eig``)."""
    prefix = f"{where}: " if where else ""
    return ConfigError(f"{prefix}'{name}' must be {allowed}, got {value!r}")


_MISSING = object()


def _lookup(params: Mapping[str, Any], name: str) -> Any:
    """``params[name]``; a dotted name walks nested mappings (``train.lr``)."""
    if name in params:
        return params[name]
    cur: Any = params
    for part in name.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return _MISSING
        cur = cur[part]
    return cur


def validate(params: Mapping[str, Any], constraints: Constraints, where: str) -> None:
    """Check every parameter of ``params`` that ``constraints`` names (dotted names reach into
    nested mappings); parameters without constraints are not checked here.

    Raises
    ------
    ConfigError
        ``<where>: '<name>' must be <allowed>, got <value>`` for the first invalid parameter.
    """
    for name, allowed in constraints.items():
        value = _lookup(params, name)
        if value is _MISSING:
            continue
        if value is None and None in allowed:
            continue
        if not any(c is not None and c.is_satisfied_by(value) for c in allowed):
            raise invalid(where, name, describe(allowed), value)


@dataclass(frozen=True)
class Registered:
    """An options object: its constraints and ``factory(name, value)`` that builds it with
    one parameter set to ``value`` (all others valid), so that a test can feed bad values."""

    name: str
    constraints: Constraints
    factory: Callable[[str, Any], Any]


#: Every options object, by name (filled as the modules that define them are imported).
REGISTRY: dict[str, Registered] = {}


def register(name: str, constraints: Constraints,
             factory: Callable[[str, Any], Any]) -> Constraints:
    """Record an options object for the generated test; returns ``constraints``."""
    REGISTRY[name] = Registered(name, constraints, factory)
    return constraints
