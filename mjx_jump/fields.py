"""Config field declarations that carry their allowed range or values (`bounded`, `interval`, `choice`, `flag`),
and the one validator that checks them (`check_fields`); ConfigError names the class, field, value and range."""
from __future__ import annotations

import dataclasses
import math
from typing import Any


class ConfigError(ValueError):
    """A configuration field is out of its allowed range (raised before anything compiles)."""


def _check(cls_name: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    """Raise ConfigError naming the field, the value and the allowed range unless lo <= value <= hi."""
    values = value if isinstance(value, (tuple, list)) else (value,)
    for v in values:
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type:
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"{cls_name}.{name} = {value!r}: must be {kind} in [{lo}, {hi}]")
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{cls_name}.{name} = {value!r}: allowed range is [{lo}, {hi}]")


def _check_len(cls_name: str, name: str, value: Any, n: int) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: must be a tuple of {n} numbers")


def _check_range(cls_name: str, name: str, value: Any, lo: float, hi: float) -> None:
    """None (off) or a (low, high) pair with lo <= low <= high <= hi."""
    if value is None:
        return
    _check_len(cls_name, name, value, 2)
    _check(cls_name, name, value, lo, hi)
    if value[0] > value[1]:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: low must not exceed high")


def bounded(default, lo: float, hi: float, *, integer: bool = False, length: int | None = None):
    """A number (or a tuple of `length` numbers, each) in [lo, hi]."""
    return dataclasses.field(default=default, metadata={"range": (lo, hi), "integer": integer, "length": length})


def interval(lo: float, hi: float):
    """None (off) or a (low, high) pair inside [lo, hi]."""
    return dataclasses.field(default=None, metadata={"range": (lo, hi), "interval": True})


def choice(allowed: tuple, default):
    """One of `allowed`."""
    return dataclasses.field(default=default, metadata={"choices": tuple(allowed)})


def flag(default: bool):
    return dataclasses.field(default=default, metadata={"flag": True})


def check_fields(cfg) -> None:
    """Validate every field of the config dataclass `cfg` declared with bounded / interval / choice / flag;
    ConfigError names the class, the field, the value and what is allowed."""
    n = type(cfg).__name__
    for f in dataclasses.fields(cfg):
        m, v = f.metadata, getattr(cfg, f.name)
        if "choices" in m and v not in m["choices"]:
            raise ConfigError(f"{n}.{f.name} = {v!r}: allowed values are {', '.join(map(repr, m['choices']))}")
        if m.get("flag") and not isinstance(v, bool):
            raise ConfigError(f"{n}.{f.name} = {v!r}: must be True or False")
        if "range" in m:
            if m.get("interval"):
                _check_range(n, f.name, v, *m["range"])
                continue
            if m["length"] is not None:
                _check_len(n, f.name, v, m["length"])
            _check(n, f.name, v, *m["range"], integer=m["integer"])


class Checked:
    """Base of the config dataclasses: `validate()` checks every declared field and returns the config; a class
    with cross-field rules extends it (super().validate(), then its own checks)."""

    def validate(self):
        check_fields(self)
        return self
