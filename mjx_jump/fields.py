"""Config field declarations that carry their allowed range or values (`bounded`, `interval`, `choice`, `flag`),
the one validator that checks them (`check_fields`; ConfigError names the class, field, value and range), and the
round trip of such configs through JSON and --set overrides."""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

# The repository root: asset paths inside it are stored repo-relative.
PROJECT_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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


def interval(lo: float, hi: float, default: tuple[float, float] | None = None):
    """None (off) or a (low, high) pair inside [lo, hi]."""
    return dataclasses.field(default=default, metadata={"range": (lo, hi), "interval": True})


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
    """Base of the config dataclasses: `validate()` checks every declared field, then the class's cross-field
    `relations()`, and returns the config."""

    def validate(self):
        check_fields(self)
        for holds, why in self.relations():
            if not holds:
                raise ConfigError(f"{type(self).__name__}.{why}")
        return self

    def relations(self):
        """Rules between fields, as (holds, "field = value: what is required") pairs; none by default."""
        return ()


# ---------------------------------------------------------------------------------------------------------------
# The round-trip of declared config dataclasses: JSON (run directories, checkpoints, reports) and --set overrides.

def to_json(x, project_dir: str = PROJECT_DIR):
    """A config dataclass as plain JSON data: nested dicts, tuples as lists, asset paths inside the project
    repo-relative (so a run directory loads on another machine)."""
    if dataclasses.is_dataclass(x):
        return {f.name: to_json(getattr(x, f.name), project_dir) for f in dataclasses.fields(x)}
    if isinstance(x, (tuple, list)):
        return [to_json(v, project_dir) for v in x]
    if isinstance(x, str) and os.path.isabs(x) and x.startswith(project_dir + os.sep):
        return os.path.relpath(x, project_dir)
    return x


def from_json(data, base, defaults: dict, project_dir: str = PROJECT_DIR):
    """`base` (a config dataclass) updated from the JSON data `to_json` wrote: lists -> tuples, repo-relative asset
    paths -> absolute. A field missing from `data` keeps `base`'s value, unless its dotted name is in `defaults`
    (the value it had before it was stored). Unknown fields raise ConfigError."""
    def build(obj, d, path):
        names = {f.name for f in dataclasses.fields(obj)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"--checkpoint: stored env config has unknown fields {path}{unknown} (written by "
                              f"another version of mjx_jump?)")
        kw = {}
        for f in dataclasses.fields(obj):
            if f.name not in d:
                if f"{path}{f.name}" in defaults:  # the field's value before it was stored
                    kw[f.name] = defaults[f"{path}{f.name}"]
                continue
            cur, val = getattr(obj, f.name), d[f.name]
            if dataclasses.is_dataclass(cur):
                kw[f.name] = build(cur, val, f"{path}{f.name}.")
            else:
                val = coerce(val, cur)
                if f.name == "scene" and isinstance(val, str) and not os.path.isabs(val):
                    val = os.path.join(project_dir, val)
                kw[f.name] = val
        return dataclasses.replace(obj, **kw)

    return build(base, dict(data), "")


def parse_value(text: str):
    """A --set value: a Python literal, else true/false (any case), else the text itself."""
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return {"true": True, "false": False}.get(text.strip().lower(), text)


def coerce(value, current):
    """Match a parsed value to the type of the field's current value (int -> float, list -> tuple; a list for a
    field that is None, an optional range, becomes a tuple of floats)."""
    if current is None:
        return tuple(coerce(v, 0.0) for v in value) if isinstance(value, list) else value
    if isinstance(current, bool):
        return value
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, tuple) and isinstance(value, (list, tuple)):
        inner = current[0] if current else None
        return tuple(coerce(v, inner) for v in value)
    return value


def field_value(obj, dotted: str, section: str):
    """The value of the dotted field of the dataclass `obj`; ConfigError naming `section.dotted` and the fields."""
    for part in dotted.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            names = sorted(f.name for f in dataclasses.fields(obj)) if dataclasses.is_dataclass(obj) else []
            raise ConfigError(f"--set {section}.{dotted}: unknown field {part!r} of {type(obj).__name__}; "
                              f"fields are {names}")
        obj = getattr(obj, part)
    return obj


def parse_overrides(items, bases: dict, *, bare: str | None = None, refuse: dict | None = None,
                    example: str = "env.stack.wbc.qp_iterations=10") -> dict[str, dict]:
    """--set items 'SECTION.FIELD=VALUE' -> {section: {dotted field: value}} for the config dataclasses `bases`
    ({section: instance}), each value a Python literal coerced to its field's type (dotted keys, as `replace`
    takes). `bare`: the section of items without a known section prefix. `refuse`: {(section, field): why}.
    ConfigError names the item or the unknown field."""
    out: dict[str, dict] = {s: {} for s in bases}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        section, dot, name = key.partition(".")
        if section not in bases or not dot:
            section, name = (bare, key) if bare is not None else (None, "")
        if not eq or not name or section is None:
            want = "FIELD=VALUE" if bare is not None else " or ".join(f"{s}.FIELD=VALUE" for s in bases)
            raise ConfigError(f"--set {item!r}: expected {want} (dotted for nested fields, e.g. {example})")
        if refuse and (section, name) in refuse:
            raise ConfigError(f"--set {item!r}: {refuse[section, name]}")
        out[section][name] = coerce(parse_value(text), field_value(bases[section], name, section))
    return out
