"""Validation at the boundary: YAML mappings into typed, checked dataclasses.

Every configuration object in pistonslap (engine, block, study, rig, ...) is a
frozen dataclass. :func:`from_mapping` builds one from a plain mapping (as
loaded from YAML), rejecting unknown fields, missing fields and values of the
wrong type; each dataclass then checks its own physics in ``__post_init__``
with the ``check_*`` helpers below. All failures raise :class:`ConfigError`,
which names the field (as a dotted path), the offending value and what is
allowed, so the CLI can print it and exit with code 2.
"""
from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Mapping

import yaml


class PistonslapError(Exception):
    """Base class for errors that are the user's input, not a bug.

    The command line prints these as one line and exits with code 2.
    """


class ConfigError(PistonslapError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or unphysical.

    Parameters
    ----------
    field : str
        Dotted path of the field, e.g. ``"engine.piston.mass"``.
    value : object
        The offending value (``None`` when the field is missing).
    allowed : str
        What would be accepted, e.g. ``"> 0"`` or ``"one of 'a', 'b'"``.
    """

    def __init__(self, field: str, value: Any, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; allowed: {allowed}")


# ---------------------------------------------------------------- checks ---

def check_finite(field: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(field, value, "a finite number")


def check_positive(field: str, value: float, *, allow_zero: bool = False) -> None:
    check_finite(field, value)
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(field, value, ">= 0" if allow_zero else "> 0")


def check_range(field: str, value: float, lo: float | None = None, hi: float | None = None,
                *, lo_open: bool = False, hi_open: bool = False) -> None:
    """Check ``lo <= value <= hi`` (open ends with ``lo_open``/``hi_open``)."""
    check_finite(field, value)
    bad = ((lo is not None and (value < lo or (lo_open and value == lo))) or
           (hi is not None and (value > hi or (hi_open and value == hi))))
    if bad:
        left = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
        right = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
        raise ConfigError(field, value, " and ".join(s for s in (left, right) if s))


def check_choice(field: str, value: Any, choices) -> None:
    if value not in choices:
        raise ConfigError(field, value, "one of " + ", ".join(repr(c) for c in choices))


def check_permutation(field: str, value, n: int) -> None:
    """``value`` must be a permutation of 1..n (e.g. a firing order)."""
    if sorted(value) != list(range(1, n + 1)):
        raise ConfigError(field, list(value), f"a permutation of 1..{n}")


# ------------------------------------------------------- mapping loader ---

def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp, value, field: str):
    """Convert ``value`` to annotation ``tp`` or raise ConfigError naming ``field``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, field)
            except ConfigError as e:
                errors.append(e.allowed)
        raise ConfigError(field, value, " or ".join(errors))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(field, value, f"a mapping of {tp.__name__} fields")
        return from_mapping(tp, value, field)
    if origin in (list, tuple):
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(field, value, f"a list")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(field, value, f"a list of {len(args)} items")
            items = [_convert(a, v, f"{field}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            a = args[0] if args else Any
            items = [_convert(a, v, f"{field}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(field, value, "a mapping")
        ka, va = args if args else (Any, Any)
        return {_convert(ka, k, f"{field}.{k}"): _convert(va, v, f"{field}.{k}") for k, v in value.items()}
    if origin is typing.Literal:
        check_choice(field, value, args)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(field, value, "a number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(field, value, "a whole number")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(field, value, "true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(field, value, "a string")
        return value
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(field, value, "a path")
        return Path(value)
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise ConfigError(field, value, _type_name(tp))


def from_mapping(cls, data: Mapping[str, Any] | None, field: str = ""):
    """Build dataclass ``cls`` from ``data``, recursing into nested dataclasses.

    Unknown keys, missing required keys and wrong types raise
    :class:`ConfigError` with the dotted ``field`` path. Fields with defaults
    may be omitted. The dataclass's own ``__post_init__`` checks run as usual;
    a :class:`ConfigError` they raise with a bare field name is re-raised with
    the full path.
    """
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(field or cls.__name__, data, f"a mapping of {cls.__name__} fields")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{field}." if field else ""
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(prefix + str(unknown[0]), data[unknown[0]],
                          "one of the fields " + ", ".join(sorted(fields)))
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], prefix + name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(prefix + name, None, f"a value (required field of {cls.__name__})")
    try:
        return cls(**kwargs)
    except ConfigError as e:
        if field and not e.field.startswith(prefix):
            raise ConfigError(prefix + e.field, e.value, e.allowed) from None
        raise


#: field metadata: leave the field out of :func:`to_mapping` while it holds its default. For
#: fields added after content keys were in use (engines are hashed into case ids): an engine
#: that does not use the field keeps its ids, and its cached simulations stay valid
OMIT_DEFAULT = {"omit_default": True}


def to_mapping(obj) -> Any:
    """Plain-data form of a (nested) dataclass, suitable for YAML or JSON.

    Fields whose metadata is :data:`OMIT_DEFAULT` are left out while at their default.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if not (f.metadata.get("omit_default") and getattr(obj, f.name) == f.default)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_mapping(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):  # numpy scalar
        return obj.item()
    return obj


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e5`` / ``2.0e-5`` as floats (YAML 1.2 style)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def yaml_load(text_or_stream):
    """``yaml.safe_load`` that reads exponent floats without a sign (``1e5``)."""
    return yaml.load(text_or_stream, Loader=_Loader)


def load_yaml(path: str | Path) -> dict:
    """Read a YAML file into a mapping; a missing file or bad YAML is a ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("file", str(path), "an existing YAML file")
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml_load(fh)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"file {path}", "malformed YAML" + where, "valid YAML") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"file {path}", type(data).__name__, "a YAML mapping at the top level")
    return dict(data)


def replace_path(obj, dotted: str, value, _prefix: str = ""):
    """Return a copy of dataclass ``obj`` with the field at ``dotted`` set to ``value``.

    The new value is converted and validated like YAML input, so
    ``replace_path(engine, "contact.stiffness", "2e10")`` is checked and an
    error names the full dotted path. Used by ``--set NAME=VALUE`` and by
    fitting loops.
    """
    head, _, rest = dotted.partition(".")
    names = {f.name for f in dataclasses.fields(obj)}
    if head not in names:
        raise ConfigError(_prefix + dotted, value, "one of the fields " + ", ".join(sorted(names)))
    current = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(_prefix + dotted, value, f"'{_prefix + head}' has no sub-fields")
        new = replace_path(current, rest, value, _prefix + head + ".")
    else:
        hint = typing.get_type_hints(type(obj))[head]
        if isinstance(value, str) and hint is not str:
            try:
                value = yaml_load(value)
            except yaml.YAMLError:
                pass
        new = _convert(hint, value, _prefix + head)
    data = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}
    data[head] = new
    try:
        return type(obj)(**data)
    except ConfigError as e:
        field = e.field if e.field.startswith(_prefix) and _prefix else _prefix + e.field
        raise ConfigError(field, e.value, e.allowed) from None
