"""The registry of algorithms: one module per algorithm in this package, looked up by name.

Adding an algorithm is adding one file here that defines a subclass of
:class:`~sdagger_cli.algorithms.base.Algorithm` decorated with ``@register("name")``; every
module in this package is imported on first lookup.
"""

from __future__ import annotations

import importlib
import pkgutil

from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.errors import UserInputError

_REGISTRY: dict[str, type[Algorithm]] = {}
_DISCOVERED = False


def register(name: str):
    """Class decorator: make an Algorithm subclass available as ``sdagger run --algo name``."""

    def decorate(cls: type[Algorithm]) -> type[Algorithm]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"algorithm {name!r} is registered twice")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def _discover() -> None:
    global _DISCOVERED
    if not _DISCOVERED:
        for module in pkgutil.iter_modules(__path__):
            if module.name != "base":
                importlib.import_module(f"{__name__}.{module.name}")
        _DISCOVERED = True


def available() -> list[str]:
    _discover()
    return sorted(_REGISTRY)


def get_algorithm(name: str) -> type[Algorithm]:
    _discover()
    if name not in _REGISTRY:
        raise UserInputError(f"unknown algorithm {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name]
