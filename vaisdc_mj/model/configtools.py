"""Building frozen settings dataclasses from mappings (TOML tables, CLI overrides).

Unknown keys are rejected with the list of allowed ones, values are coerced to
the field's declared scalar type, and the dataclass's own ``__post_init__``
validates ranges. Every failure is a one-line `ConfigError`.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePath
from typing import Any, TypeVar

from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "from_mapping",
    "replace_checked",
    "load_toml",
    "to_plain",
    "split_list",
    "split_choices",
]

T = TypeVar("T")


def _coerce(where: str, value: Any, tp: Any) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}={value!r} has the wrong type; expected a number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}={value!r} has the wrong type; expected an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}={value!r} has the wrong type; expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}={value!r} has the wrong type; expected a string")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if isinstance(value, tuple) and all(isinstance(p, tuple) and len(p) == 2 for p in value):
            value = dict(value)  # (a table frozen as its pairs, as a hashable config keeps it)
        if isinstance(value, Mapping):  # a nested table: its own keys and types checked
            return from_mapping(tp, value, where)
        raise ConfigError(f"{where}={value!r} has the wrong type; expected a table")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}={value!r} has the wrong type; expected a list")
        inner = args[0] if args else Any
        return tuple(_coerce(f"{where}[{i}]", v, inner) for i, v in enumerate(value))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(where, value, a)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}={value!r} has the wrong type")
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any] | None, where: str) -> T:
    """Build dataclass ``cls`` from ``data``, rejecting unknown keys and wrong types."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ConfigError(
            f"unknown setting {where}.{unknown[0]}; allowed: {', '.join(sorted(fields))}"
        )
    kwargs = {k: _coerce(f"{where}.{k}", v, hints[k]) for k, v in data.items()}
    return cls(**kwargs)


def replace_checked(obj: T, where: str, **changes: Any) -> T:
    """Return ``dataclasses.replace(obj, **changes)`` with unknown keys and types checked."""
    merged = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}  # type: ignore[arg-type]
    fields = set(merged)
    unknown = sorted(set(changes) - fields)
    if unknown:
        raise ConfigError(
            f"unknown setting {where}.{unknown[0]}; allowed: {', '.join(sorted(fields))}"
        )
    hints = typing.get_type_hints(type(obj))
    for k, v in changes.items():
        merged[k] = _coerce(f"{where}.{k}", v, hints[k])
    return type(obj)(**merged)


def split_choices(flag: str, text: str, allowed: Sequence[str]) -> tuple[str, ...]:
    """The comma-separated choices of option ``flag``, each one of ``allowed`` (checked).

    Example:
        >>> split_choices("--base", "clamped,free", ("clamped", "free"))
        ('clamped', 'free')
    """
    from vaisdc_mj.model.errors import check_choice

    items = split_list(flag, text)
    if not items:
        raise ConfigError(f"{flag} {text!r} names none of: {', '.join(allowed)}")
    return tuple(check_choice(flag, t, allowed) for t in items)


def split_list(flag: str, text: str) -> tuple[str, ...]:
    """The comma-separated entries of option ``flag``, stripped: none empty, none twice.

    ``()`` when ``text`` holds no entry at all (the caller says what was expected).

    Example:
        >>> split_list("--controllers", "lqr, mpc")
        ('lqr', 'mpc')
    """
    items = tuple(t.strip() for t in str(text).split(","))
    if not any(items):
        return ()
    if not all(items):
        raise ConfigError(f"{flag} {text!r} has an empty entry; separate entries by single commas")
    dup = next((t for t in items if items.count(t) > 1), None)
    if dup is not None:
        raise ConfigError(f"{flag} {text!r} names {dup!r} twice; give distinct entries")
    return items


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a one-line `ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {str(p)!r} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"config file {str(p)!r} is nested too deeply to be a config") from None
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"config file {str(p)!r} is not UTF-8 text (byte {e.start}); TOML files are UTF-8"
        ) from None
    except IsADirectoryError:
        raise ConfigError(f"config file {str(p)!r} is a directory") from None
    except OSError as e:
        raise ConfigError(f"config file {str(p)!r} cannot be read: {e.strerror}") from None


def to_plain(obj: Any) -> Any:
    """Convert dataclasses, tuples and numpy scalars to JSON-ready plain values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        kind = getattr(obj, "kind", None)
        if kind is not None:
            out = {"kind": kind, **out}
        return out
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if hasattr(obj, "item") and callable(obj.item):
        return obj.item()
    return obj
