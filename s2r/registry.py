"""Name -> object registries (robots, tasks, camera rigs, randomization levels, policies).

Adding a member is one file that calls ``REGISTRY.register(name)(obj)``; lookups of an
unknown name raise :class:`S2RError` listing what is accepted.
"""
from __future__ import annotations

import importlib
from typing import Callable, Generic, Iterator, TypeVar

from s2r.errors import unknown_name

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, populate: str | None = None) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}
        # Module imported lazily on first lookup, so members register themselves without
        # the registry importing heavy simulation code at CLI start-up.
        self._populate = populate

    def register(self, name: str) -> Callable[[T], T]:
        def deco(obj: T) -> T:
            if name in self._items and self._items[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} registered twice")
            self._items[name] = obj
            return obj

        return deco

    def _ensure(self) -> None:
        if self._populate is not None:
            mod, self._populate = self._populate, None
            importlib.import_module(mod)

    def get(self, name: str) -> T:
        self._ensure()
        if name not in self._items:
            raise unknown_name(self.kind, name, self._items)
        return self._items[name]

    def names(self) -> list[str]:
        self._ensure()
        return sorted(self._items)

    def __contains__(self, name: str) -> bool:
        self._ensure()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def items(self) -> list[tuple[str, T]]:
        return [(n, self._items[n]) for n in self.names()]
