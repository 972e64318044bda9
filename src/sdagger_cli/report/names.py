"""Algorithm order and display names of the report's rows, columns and legends, from the
algorithm registry (``@register(name, title=..., rank=...)`` in each algorithm's file): the one
list of algorithms. The registry is the only thing the report takes from below runs/."""

from __future__ import annotations

from collections.abc import Iterable


def _titles() -> dict[str, str]:
    from sdagger_cli.algorithms import titles

    return titles()


def algo_order(names: Iterable[str]) -> list[str]:
    """Registered algorithms in the registry's order, then any others (a results tree made by
    an algorithm this checkout lacks) A-Z."""
    names = set(names)
    known = [name for name in _titles() if name in names]
    return known + sorted(names - set(known))


def gates_on_class_head(algo: str) -> bool:
    """Whether the registered algorithm gates its queries on P(unsafe); False if unknown."""
    from sdagger_cli.algorithms import gated_on_class_head

    return algo in gated_on_class_head()


def is_control(algo: str) -> bool:
    """Whether the registered algorithm is a control (algorithms.controls: BC x5, DAgger x5);
    False if unknown."""
    from sdagger_cli.algorithms import control_algorithms

    return algo in control_algorithms()


def display_name(algo: str) -> str:
    """The algorithm's registered title; an unregistered name as it is."""
    return _titles().get(algo, algo)
