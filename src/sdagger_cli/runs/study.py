"""A study: a declared sweep of settings x algorithms x seeds (``sdagger study SPEC.yaml``).

A spec file (``studies/*.yaml``) names the study and its grid::

    name: regime_v4                  # its folder: <results>/<name>/
    algos: [bc, dagger]              # every setting's algorithms, unless the setting names its own
    seeds: 5                         # seeds 0..n-1
    overrides: [experiment=paper]    # every setting's overrides
    settings:                        # name -> its overrides, or {overrides: [...], algos: [...]}
      linear: [algo_presets.dagger.beta_schedule=linear]
      indicator: {overrides: [algo_presets.dagger.beta_schedule=indicator], algos: [dagger]}
    table: regime                    # what the study writes: regime (DAgger - BC per setting,
    baseline: linear                 # report.regime), pairing every setting with this one's BC
    preregistered:                   # optional: the seeds and claims declared before any run
      seeds: 5                       # (runs.records.preregistration; the report holds to it)
      claims: [{first: dagger, second: bc, metric: test_l2, select: validation,
                side: below, words: DAgger below BC}]

Each setting is one ``compare`` grid (runs.grid.plan) in ``<results>/<name>/<setting>/``, so its
runs are laid out as any other (``<experiment>/<algo>/seed_<S>/``) and ``sdagger report`` reads
a setting's folder as it reads a compare's. Every setting's jobs are planned, and so checked,
before any runs; then they run as one grid on the same executors as compare, a finished job
skipped and an interrupted one resumed. Every problem of the spec is one line naming the file
and the field (:func:`parse_study_spec`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_plain_yaml
from sdagger_cli.runs.jobs import Job
from sdagger_cli.runs.records.preregistration import Preregistration, parse_preregistration

MAX_SPEC_BYTES = 1 << 20
"""A spec is a few hundred bytes; a file over 1 MiB is refused before it is read."""
MAX_STUDY_SEEDS = 1000
"""``seeds``: as compare's --seeds."""
MAX_SETTINGS = 100
TABLES = ("regime", "none")
"""``table``'s values: regime (report.regime: DAgger - BC per setting and selection rule, and
the per-iteration figure), none (the runs only)."""
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
"""A study's or a setting's name: a folder name (letters, digits, ``_ . -``), 1 to 64 long."""
_KEYS = {"name", "algos", "seeds", "overrides", "settings", "table", "baseline",
         "preregistered"}
_REQUIRED = {"name", "algos", "seeds", "settings"}
_SETTING_KEYS = {"overrides", "algos"}


@dataclass(frozen=True)
class Setting:
    """One cell of the sweep: its overrides (after the study's) and its algorithms."""

    name: str
    overrides: tuple[str, ...]
    algos: tuple[str, ...]


@dataclass(frozen=True)
class StudySpec:
    """A parsed and checked spec file (module docstring)."""

    source: str
    name: str
    seeds: int
    settings: tuple[Setting, ...]
    table: str = "regime"
    baseline: str = ""
    """The setting whose BC runs the regime table pairs every setting's DAgger with."""
    preregistered: Preregistration | None = None
    """The claims and seeds declared before any run (runs.records.preregistration), or None."""

    def folder(self, results: Path) -> Path:
        """``<results>/<name>/``: the study's settings and its table."""
        return Path(results) / self.name

    def setting_folder(self, results: Path, setting: Setting) -> Path:
        """``<results>/<name>/<setting>/``: one compare's base folder."""
        return self.folder(results) / setting.name


def _names(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise UserInputError(f"{where} must be a non-empty list of algorithm names, got "
                             f"{value!r}")
    if not all(isinstance(item, str) and item.strip() for item in value):
        raise UserInputError(f"{where} must hold algorithm names, got {value!r}")
    names = tuple(item.strip() for item in value)
    twice = next((n for k, n in enumerate(names) if n in names[:k]), None)
    if twice is not None:
        raise UserInputError(f"{where} lists {twice!r} twice")
    return names


def _overrides(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(item, str) and "=" in item
                                              for item in value):
        raise UserInputError(f"{where} must be a list of key=value overrides, got {value!r}")
    return tuple(value)


def _unknown(raw: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(str(key) for key in raw if key not in allowed)
    if unknown:
        raise UserInputError(f"{where}: unknown key {unknown[0]!r} (expected "
                             f"{', '.join(sorted(allowed))})")


def parse_study_spec(raw: Any, source: str) -> StudySpec:
    """Check keys, types and values of a parsed spec file; one UserInputError line naming
    ``source`` and the field otherwise. Algorithm names and overrides are checked when the
    study is planned (:func:`plan_study`), by the config loader."""
    if not isinstance(raw, dict):
        keys = ", ".join(sorted(_REQUIRED))
        raise UserInputError(f"{source}: the top level must be a mapping ({keys}, ...), got "
                             f"{type(raw).__name__}")
    _unknown(raw, _KEYS, source)
    missing = sorted(_REQUIRED - set(raw))
    if missing:
        raise UserInputError(f"{source}: missing key {missing[0]!r}")
    name = raw["name"]
    if not isinstance(name, str) or not NAME.match(name):
        raise UserInputError(f"{source}: name must be a folder name (letters, digits, _ . -; "
                             f"at most 64), got {name!r}")
    algos = _names(raw["algos"], f"{source}: algos")
    seeds = raw["seeds"]
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_STUDY_SEEDS:
        raise UserInputError(f"{source}: seeds must be an integer in [1, {MAX_STUDY_SEEDS}], "
                             f"got {seeds!r}")
    common = _overrides(raw.get("overrides"), f"{source}: overrides")
    settings_raw = raw["settings"]
    if not isinstance(settings_raw, dict) or not settings_raw:
        raise UserInputError(f"{source}: settings must be a non-empty mapping of name -> "
                             f"overrides, got {settings_raw!r}")
    if len(settings_raw) > MAX_SETTINGS:
        raise UserInputError(f"{source}: {len(settings_raw)} settings, at most {MAX_SETTINGS}")
    settings = []
    for key, value in settings_raw.items():
        where = f"{source}: settings.{key}"
        if not isinstance(key, str) or not NAME.match(key):
            raise UserInputError(f"{source}: settings: {key!r} is not a folder name (letters, "
                                 "digits, _ . -; at most 64)")
        own_algos = algos
        if isinstance(value, dict):
            _unknown(value, _SETTING_KEYS, where)
            if "algos" in value:
                own_algos = _names(value["algos"], f"{where}.algos")
            value = value.get("overrides")
        settings.append(Setting(key, (*common, *_overrides(value, where)), own_algos))
    table = raw.get("table", "regime")
    if table not in TABLES:
        raise UserInputError(f"{source}: table must be one of {', '.join(TABLES)}, got "
                             f"{table!r}")
    baseline = raw.get("baseline", settings[0].name)
    if table == "regime":
        named = {s.name: s for s in settings}
        if baseline not in named:
            raise UserInputError(f"{source}: baseline must name a setting "
                                 f"({', '.join(named)}), got {baseline!r}")
        if "bc" not in named[baseline].algos:
            raise UserInputError(f"{source}: baseline {baseline!r} runs no bc, which the regime "
                                 "table pairs every setting's dagger with")
        lacking = next((s.name for s in settings if "dagger" not in s.algos), None)
        if lacking is not None:
            raise UserInputError(f"{source}: settings.{lacking} runs no dagger, which the "
                                 "regime table compares with bc (or give table: none)")
    declared = None
    if "preregistered" in raw:
        declared = parse_preregistration(raw["preregistered"], f"{source}: preregistered")
        if declared.seeds != seeds:
            raise UserInputError(f"{source}: preregistered.seeds ({declared.seeds}) must be "
                                 f"the study's seeds ({seeds}): the verdicts are read at the "
                                 "seeds that run")
        for k, claim in enumerate(declared.claims):
            lacking = next((s.name for s in settings for algo in (claim.first, claim.second)
                            if algo not in s.algos), None)
            if lacking is not None:
                raise UserInputError(f"{source}: preregistered.claims[{k}] compares "
                                     f"{claim.first} and {claim.second}, which settings."
                                     f"{lacking} does not run both of")
    return StudySpec(source, name, seeds, tuple(settings), table, str(baseline), declared)


def read_study_spec(path: Path) -> StudySpec:
    """A spec file, read defensively (io.read_plain_yaml) and checked."""
    path = Path(path)
    return parse_study_spec(read_plain_yaml(path, "a study spec", MAX_SPEC_BYTES), str(path))


def plan_study(spec: StudySpec, results: Path, workers: int,
               executor: str = "local") -> tuple[list[Job], dict[str, Path]]:
    """Every setting's compare grid (runs.grid.check_grid and plan: the executor, configs,
    algorithms, tracks and runs on disk checked), setting by setting; nothing is written. A
    setting's error names the spec file and the setting. Returns the jobs and each setting's
    runs folder (:func:`experiment_folder`), by setting name."""
    from sdagger_cli.runs.grid import check_grid, plan

    jobs: list[Job] = []
    folders: dict[str, Path] = {}
    for setting in spec.settings:
        try:
            check_grid(list(setting.algos), spec.seeds, executor)
            folder = folders[setting.name] = experiment_folder(spec, results, setting)
            jobs += plan(list(setting.algos), list(range(spec.seeds)), list(setting.overrides),
                         folder, workers)
        except UserInputError as error:
            raise UserInputError(f"{spec.source}: settings.{setting.name}: {error}") from None
    return jobs, folders


def experiment_folder(spec: StudySpec, results: Path, setting: Setting) -> Path:
    """Where a setting's runs go: ``<results>/<name>/<setting>/<experiment>/``, as compare
    lays out its base folder."""
    from sdagger_cli.config.load import load_config

    experiment = load_config(list(setting.overrides)).experiment
    return spec.setting_folder(results, setting) / experiment
