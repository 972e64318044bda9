"""Algorithm order and display names of the report's rows, columns and legends."""

from __future__ import annotations

from collections.abc import Iterable

KNOWN_ORDER = ("selective", "safedagger", "ensembledagger", "dagger", "bc")
DISPLAY_NAMES = {
    "selective": "Selective SafeDAgger",
    "safedagger": "SafeDAgger",
    "ensembledagger": "EnsembleDAgger",
    "dagger": "DAgger",
    "bc": "BC",
}


def algo_order(names: Iterable[str]) -> list[str]:
    """Known algorithms first (selective, safedagger, ensembledagger, dagger, bc), then A-Z."""
    names = set(names)
    known = [name for name in KNOWN_ORDER if name in names]
    return known + sorted(names - set(known))


def display_name(algo: str) -> str:
    return DISPLAY_NAMES.get(algo, algo)
