"""The extension doors: registries of built-in entries, run-time additions and plug-ins.

Each door (controllers, scenarios, tasks, plants) is one `Registry`. Its names come
from three places, in this order: the package's built-in entries, what a program
adds with the door's ``register_*`` function, and the entry points that installed
distributions declare in the door's group (``GROUPS``)::

    [project.entry-points."vaisdc_mj.controllers"]
    pd-theta = "my_package:make_pd"

Names are known without importing anything (an entry point's name is metadata); an
entry is loaded the first time it is looked up, so ``vaisdc-mj list`` and a refusal of
a bad name import no plug-in's dependencies beyond what listing needs. A plug-in that
fails to load, or that repeats a name, is a one-line `ConfigError` naming its
distribution and entry point.

Example:
    >>> reg = Registry("widget", "example.widgets", {"a": 1})
    >>> reg.register("b", 2)
    >>> sorted(reg), reg["b"]
    (['a', 'b'], 2)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping, MutableMapping
from importlib import metadata
from typing import Any, Generic, TypeVar

from vaisdc_mj.model.errors import ConfigError

__all__ = ["GROUPS", "Lazy", "Registry", "installed_plugins", "resolve"]

T = TypeVar("T")

#: The entry-point group of each door.
GROUPS: dict[str, str] = {
    "controller": "vaisdc_mj.controllers",
    "scenario": "vaisdc_mj.scenarios",
    "task": "vaisdc_mj.tasks",
    "plant": "vaisdc_mj.plants",
}

#: Set to 1 to ignore installed plug-ins (a run of the package's own entries only).
NO_PLUGINS_ENV = "VAISDC_NO_PLUGINS"


def resolve(spec: str) -> Any:
    """The object ``"module:attr"`` names (imported now).

    Example:
        >>> resolve("math:pi") > 3
        True
    """
    from importlib import import_module

    module, _, attr = spec.partition(":")
    obj: Any = import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def _entry_points(group: str) -> list[metadata.EntryPoint]:
    if os.environ.get(NO_PLUGINS_ENV, "") not in ("", "0"):
        return []
    return sorted(metadata.entry_points(group=group), key=lambda ep: ep.name)


def _origin(ep: metadata.EntryPoint) -> str:
    dist = ep.dist
    where = f"{dist.name} {dist.version}" if dist is not None else "an unknown distribution"
    return f"entry point {ep.name} = {ep.value!r} of {where}"


def installed_plugins() -> dict[str, list[dict[str, str]]]:
    """Per door, the installed plug-ins (name, target, distribution and version): provenance."""
    out: dict[str, list[dict[str, str]]] = {}
    for door, group in GROUPS.items():
        rows = []
        for ep in _entry_points(group):
            dist = ep.dist
            rows.append(
                {
                    "name": ep.name,
                    "value": ep.value,
                    "distribution": dist.name if dist else "",
                    "version": dist.version if dist else "",
                }
            )
        if rows:
            out[door] = rows
    return out


class _Pending:
    """A plug-in's entry point, not yet loaded."""

    __slots__ = ("ep",)

    def __init__(self, ep: metadata.EntryPoint) -> None:
        self.ep = ep


class Lazy:
    """A built-in entry named by ``"module:attr"``, imported on first lookup.

    ``description`` (and ``names``, the names it holds, for a task domain) are known
    before it is imported: `Registry.describe` and `Registry.names_in` read them.

    Example:
        >>> Registry("constant", "example.constants", {"pi": Lazy("math:pi")})["pi"] > 3
        True
    """

    __slots__ = ("spec", "description", "names")

    def __init__(self, spec: str, description: str = "", names: tuple[str, ...] = ()) -> None:
        self.spec, self.description, self.names = spec, description, tuple(names)


class Registry(MutableMapping[str, T], Generic[T]):
    """One door: a mapping of names to entries, plug-ins found on first use.

    Args:
        door: What an entry is (``"controller"``), for messages.
        group: The entry-point group read for plug-ins.
        builtins: The package's own entries.
        adapt: ``adapt(name, obj)``: the entry a loaded plug-in object makes (checked;
            a `ConfigError` for one that is not a valid entry). The identity by default.
    """

    def __init__(
        self,
        door: str,
        group: str,
        builtins: Mapping[str, T],
        adapt: Callable[[str, Any], T] | None = None,
    ) -> None:
        self.door, self.group = door, group
        self._entries: dict[str, Any] = dict(builtins)
        self._builtin = frozenset(builtins)
        self._adapt = adapt
        self._found = False

    def _discover(self) -> None:
        if self._found:
            return
        self._found = True
        for ep in _entry_points(self.group):
            if ep.name in self._entries:
                kind = "a built-in" if ep.name in self._builtin else "an earlier"
                raise ConfigError(
                    f"plug-in {self.door} {ep.name!r} ({_origin(ep)}) repeats {kind} "
                    f"{self.door}'s name; rename it in that distribution's entry points"
                )
            self._entries[ep.name] = _Pending(ep)

    def register(self, name: str, entry: Any) -> None:
        """Add ``entry`` under ``name`` for this process (a name already taken is refused)."""
        self._discover()
        if not isinstance(name, str) or not name or "," in name or name != name.strip():
            raise ConfigError(
                f"{self.door} name {name!r} is invalid; expected a non-empty string "
                "without commas or surrounding spaces"
            )
        if name in self._entries:
            raise ConfigError(f"{self.door} {name!r} is already registered")
        self._entries[name] = self._adapt(name, entry) if self._adapt else entry

    def describe(self, name: str) -> str:
        """The entry's one line for ``vaisdc-mj list``, without importing a built-in."""
        self._discover()
        value = self._entries[name]
        if isinstance(value, Lazy):
            return value.description
        return str(getattr(self[name], "description", "") or "")

    def names_in(self, name: str, load: Callable[[Any], Any]) -> tuple[str, ...]:
        """The names entry ``name`` holds (a domain's tasks), without importing a built-in.

        A built-in's are those its `Lazy` declares; any other's are ``load(entry)``.
        """
        self._discover()
        value = self._entries[name]
        if isinstance(value, Lazy) and value.names:
            return value.names
        return tuple(load(self[name]))

    def is_builtin(self, name: str) -> bool:
        """Whether ``name`` is one of the package's own entries."""
        return name in self._builtin

    def __getitem__(self, name: str) -> T:
        self._discover()
        value = self._entries[name]
        if isinstance(value, Lazy):
            value = resolve(value.spec)
            self._entries[name] = value
        elif isinstance(value, _Pending):
            ep = value.ep
            try:
                obj = ep.load()
            except Exception as e:  # a plug-in's import error, whatever it is
                msg = str(e).splitlines()[0] if str(e) else ""
                raise ConfigError(
                    f"plug-in {self.door} {name!r} ({_origin(ep)}) failed to load: "
                    f"{type(e).__name__}: {msg}"
                ) from None
            try:
                value = self._adapt(name, obj) if self._adapt else obj
            except ConfigError as e:
                raise ConfigError(f"plug-in {self.door} {name!r} ({_origin(ep)}): {e}") from None
            self._entries[name] = value
        return value

    def __setitem__(self, name: str, entry: T) -> None:
        # Tests replace entries (monkeypatch.setitem); programs use `register`.
        self._discover()
        self._entries[name] = entry

    def __delitem__(self, name: str) -> None:
        self._discover()
        del self._entries[name]

    def __iter__(self) -> Iterator[str]:
        self._discover()
        return iter(list(self._entries))

    def __len__(self) -> int:
        self._discover()
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        self._discover()
        return name in self._entries

    def __repr__(self) -> str:
        return f"Registry({self.door!r}: {', '.join(self)})"
