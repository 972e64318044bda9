"""The registry of algorithms: one module per algorithm in this package, looked up by name.

Adding an algorithm is adding one file here that defines a subclass of
:class:`~sdagger_cli.algorithms.base.Algorithm` decorated with
``@register("name", title="Display Name", rank=N, cite="Author et al. Year")``; every
module in this package is imported on first lookup. ``rank`` orders the algorithms wherever
they are listed (``sdagger algos``, compare's default grid, the report's rows and legends):
the paper's five first, in its order.
"""

from __future__ import annotations

import importlib
import pkgutil

from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.errors import UserInputError

_REGISTRY: dict[str, type[Algorithm]] = {}
_DISCOVERED = False


def register(name: str, title: str | None = None, rank: int = 1000, cite: str = ""):
    """Class decorator: make an Algorithm subclass available as ``sdagger run --algo name``,
    shown as ``title`` (default: the name) in position ``rank``; ``cite`` names its paper."""

    def decorate(cls: type[Algorithm]) -> type[Algorithm]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"algorithm {name!r} is registered twice")
        cls.name, cls.title, cls.rank, cls.cite = name, title or name, rank, cite
        _REGISTRY[name] = cls
        return cls

    return decorate


def _discover() -> None:
    global _DISCOVERED
    if not _DISCOVERED:
        for module in pkgutil.iter_modules(__path__):
            if module.name not in ("base", "rollout"):  # the interface, the engine
                importlib.import_module(f"{__name__}.{module.name}")
        _DISCOVERED = True


def available() -> list[str]:
    """Every registered name, by rank (then A-Z)."""
    _discover()
    return sorted(_REGISTRY, key=lambda name: (_REGISTRY[name].rank, name))


def titles() -> dict[str, str]:
    """Name -> display title, by rank: the report's algorithm list."""
    return {name: _REGISTRY[name].title for name in available()}


def gated_on_class_head() -> list[str]:
    """The algorithms whose queries the policy's P(unsafe) gates (Algorithm.gates_on_class_head),
    by rank."""
    return [name for name in available() if _REGISTRY[name].gates_on_class_head]


def control_algorithms() -> dict[str, str]:
    """Control name -> the algorithm it controls (Algorithm.control_of), by rank."""
    return {name: _REGISTRY[name].control_of for name in available()
            if _REGISTRY[name].control_of}


def get_algorithm(name: str) -> type[Algorithm]:
    _discover()
    if name not in _REGISTRY:
        raise UserInputError(f"unknown algorithm {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name]
