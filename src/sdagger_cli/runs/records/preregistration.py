"""A study's pre-registration (``preregistered`` in a study spec, runs.study): the seeds its
verdicts are read at and, for each claim, its one primary metric and selection rule, declared
before any run. ``sdagger study`` writes it as ``preregistration.yaml`` into each setting's runs
folder before the first run and refuses to change it; the report holds its verdicts to it
(report.declared)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdagger_cli.config.schema import SELECTIONS
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_plain_yaml

PREREGISTRATION = "preregistration.yaml"
"""The file, in the folder the report reads, that holds a study's declaration."""
METRICS = {"test_l2": "mean_l2", "test_offroad_per_km": "offroad_per_km"}
"""A declared metric -> the key of the test evaluations it averages over the tracks."""
SIDES = {"below": -1, "above": 1}
_CLAIM_KEYS = {"first", "second", "metric", "select", "side", "words"}


@dataclass(frozen=True)
class DeclaredClaim:
    """One pre-registered claim (module docstring)."""

    first: str
    second: str
    metric: str
    select: str
    side: int
    words: str


@dataclass(frozen=True)
class Preregistration:
    seeds: int
    """The verdicts are read at seeds 0..seeds-1."""
    claims: tuple[DeclaredClaim, ...]
    raw: dict = None  # type: ignore[assignment]
    """The declaration as written (what preregistration.yaml holds)."""


def parse_preregistration(data: Any, where: str) -> Preregistration:
    """A declaration from its YAML mapping; one UserInputError line naming ``where`` and the
    field on the first problem."""
    if not isinstance(data, dict) or set(data) - {"seeds", "claims"}:
        raise UserInputError(f"{where}: must be a mapping of seeds and claims")
    seeds = data.get("seeds")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 2 <= seeds <= 1000:
        raise UserInputError(f"{where}: seeds must be an integer in [2, 1000], got {seeds!r}")
    claims = data.get("claims") or []
    if not isinstance(claims, list) or not claims:
        raise UserInputError(f"{where}: claims must be a non-empty list")
    parsed = []
    for k, claim in enumerate(claims):
        at = f"{where}: claims[{k}]"
        if not isinstance(claim, dict) or set(claim) != _CLAIM_KEYS:
            raise UserInputError(f"{at} must have exactly the keys "
                                 f"{', '.join(sorted(_CLAIM_KEYS))}")
        for key, allowed in (("metric", METRICS), ("select", SELECTIONS), ("side", SIDES)):
            if claim[key] not in allowed:
                raise UserInputError(f"{at}.{key} must be one of {', '.join(allowed)}, got "
                                     f"{claim[key]!r}")
        if not all(isinstance(claim[key], str) and claim[key]
                   for key in ("first", "second", "words")):
            raise UserInputError(f"{at}: first, second and words must be non-empty text")
        parsed.append(DeclaredClaim(claim["first"], claim["second"], claim["metric"],
                                    claim["select"], SIDES[claim["side"]], claim["words"]))
    return Preregistration(seeds, tuple(parsed), data)


def read_preregistration(path: Path) -> Preregistration:
    """``preregistration.yaml`` at ``path``, read defensively (io.read_plain_yaml) and
    checked."""
    return parse_preregistration(read_plain_yaml(path, "a pre-registration", 1 << 20), str(path))
