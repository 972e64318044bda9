"""The config loader: the only module that touches Hydra and OmegaConf.

:func:`load_config` composes ``conf/`` with Hydra's compose API, merges the result onto the
typed dataclasses of config.schema (so unknown keys and ill-typed values fail) and validates
it once, up front; the rest of the code only ever sees the dataclasses. Every failure is one
UserInputError line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sdagger_cli.config.schema import PROTOCOL_VERSION, RUN_ONLY_KEYS, Config
from sdagger_cli.errors import UserInputError
from sdagger_cli.paths import conf_dir


def _hydra_compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


NOT_OVERRIDES = {
    "seed": "give the seed with --seed (run) or --seeds (compare)",
    "protocol_version": f"it is this code's version ({PROTOCOL_VERSION}), recorded in each "
                        "run's config.yaml",
    "loop.algo": "give the algorithm with --algo (run) or --algos (compare)",
}
"""Config keys that the command line sets, never an override: the override would be ignored
or, worse, recorded beside what ran."""


def _check_override_key(item: str) -> None:
    key = item.split("=", 1)[0].lstrip("+~")
    if key in NOT_OVERRIDES:
        raise UserInputError(f"override {item!r}: {key} is not a config override; "
                             f"{NOT_OVERRIDES[key]}")
    if "=" not in item:
        raise UserInputError(
            f"override {item!r} is not of the form key=value (e.g. expert.v_cruise=12)"
        )
    if not key:
        raise UserInputError(
            f"override {item!r} has no key before '=' (e.g. expert.v_cruise=12)"
        )


def load_config(overrides: list[str] | None = None, algo: str | None = None) -> Config:
    """Compose ``conf/`` with Hydra overrides (``key=value``), type-check, and validate.

    ``algo`` selects an algorithm: ``loop.algo`` and, when ``conf/algo/<algo>.yaml`` exists,
    its parameters as ``algo``. Every failure (an unknown key, a bad type, an unparsable
    override, a value out of range) becomes one ``UserInputError`` line.
    """
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    overrides = list(overrides or [])
    for item in overrides:
        _check_override_key(item)
    from sdagger_cli.environment import check_environment

    check_environment()  # SDAGGER_KERNELS is refused as a bad override is
    if algo is not None:
        prefix = [f"loop.algo={algo}"]
        if (conf_dir() / "algo" / f"{algo}.yaml").is_file():
            prefix.append(f"+algo={algo}")
        overrides = prefix + overrides
    try:
        composed = _hydra_compose(overrides)
        _apply_algo_presets(composed, algo, overrides)
        strict_bools(Config, OmegaConf.to_container(composed, resolve=False), "config: ")
        schema = OmegaConf.structured(Config)
        merged = OmegaConf.merge(schema, composed)
        config = OmegaConf.to_object(merged)
    except (HydraException, OmegaConfBaseException, ValueError) as error:
        raise UserInputError(f"config: {_one_line(error)}") from None
    assert isinstance(config, Config)
    return config.validate()


PRESET_ALGO_KEY = "algo_presets"
"""An experiment preset's per-algorithm parameters: ``algo_presets: {NAME: {KEY: VALUE}}``
sets ``algo.KEY`` when ``NAME`` runs under that preset, over the algorithm's own default
(``conf/algo/NAME.yaml``); an override ``algo.KEY=...`` still wins. Not a config field: the
values it sets are recorded in ``algo`` as any other."""


def _apply_algo_presets(composed: Any, algo: str | None, overrides: list[str]) -> None:
    """Move the preset's ``algo_presets`` entry for ``algo`` into ``composed.algo`` (keys the
    user did not override) and drop the section (PRESET_ALGO_KEY)."""
    from omegaconf import open_dict

    with open_dict(composed):
        presets = composed.pop(PRESET_ALGO_KEY, None) or {}
        chosen = presets.get(algo) if algo is not None else None
        if not chosen:
            return
        given = {item.lstrip("+~").split("=", 1)[0] for item in overrides}
        for key, value in chosen.items():
            if f"algo.{key}" not in given:
                composed.algo[key] = value


def strict_bools(cls: type, raw: Any, where: str, prefix: str = "") -> None:
    """A bool field of the dataclass ``cls`` (at any depth) takes true or false only:
    OmegaConf alone would read ``2`` or ``"yes"`` as true; a list-of-pairs field holds lists
    (OmegaConf's own message would not name the field)."""
    import dataclasses

    if not isinstance(raw, dict) or not dataclasses.is_dataclass(cls):
        return
    for item in dataclasses.fields(cls):
        if item.name not in raw:
            continue
        value, key = raw[item.name], f"{prefix}{item.name}"
        if isinstance(value, str) and value.startswith("${"):
            continue  # an interpolation: OmegaConf resolves and checks it
        if str(item.type) == "bool" and not isinstance(value, bool):
            raise UserInputError(f"{where}{key} must be true or false, got {value!r}")
        if str(item.type).startswith("list[list[") and isinstance(value, list) and any(
                not isinstance(entry, list) for entry in value):
            raise UserInputError(f"{where}{key} must be a list of [h, w] pairs, got {value!r}")
        nested = item.default_factory if item.default_factory is not dataclasses.MISSING \
            else None
        if isinstance(nested, type):
            strict_bools(nested, value, where, f"{key}.")


IN_CONFIG = "In 'config': "


def _one_line(error: Exception) -> str:
    """Hydra and OmegaConf spread their messages over lines; keep what names the problem, and
    the options of a config group on the same line (``...; available: default, demo``)."""
    text = str(error).strip()
    options = getattr(error, "options", None)
    if options is not None:  # MissingConfigException: the options follow the message
        text = text.split("Available options", 1)[0].strip()
        listed = ", ".join(str(option) for option in options) or "none"
        text = f"{text.removeprefix(IN_CONFIG)}; available: {listed}"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    lines = [line for line in lines if not line.startswith(
        ("full_key:", "object_type", "reference_type", "Visit", "See https", "Config search",
         "provider="))]
    override = getattr(error, "override", None)
    if override:  # OverrideParseException: name the override it could not parse
        lines = [f"override {override!r}:", *lines]
    key = getattr(error, "full_key", None)
    cause = getattr(error, "__cause__", None)
    if cause is not None and getattr(cause, "full_key", None):
        key = cause.full_key
    message = " ".join(lines[:2]) or type(error).__name__
    return f"{key}: {message}" if key and key not in message else message


def save_config(config: Config, path: Path) -> None:
    """Write the resolved config as YAML, atomically."""
    import yaml

    from sdagger_cli.io import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(config.to_dict(), sort_keys=False))


MAX_CONFIG_DEPTH = 16
"""A config mapping nested deeper than this is not a config.yaml (save_config writes 3)."""


def flat_config(tree: dict, where: str = "the config") -> dict:
    """``group.key`` -> value of a config mapping (lists are values); a mapping nested deeper
    than :data:`MAX_CONFIG_DEPTH` is one line naming ``where``."""
    flat: dict = {}

    def walk(node: dict, prefix: str, depth: int) -> None:
        if depth > MAX_CONFIG_DEPTH or len(flat) > 100_000:
            raise UserInputError(f"{where}: not a config.yaml (nested too deeply)")
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.", depth + 1)
            else:
                flat[f"{prefix}{key}"] = value

    walk(tree, "", 0)
    return flat


KEYS_ADDED_WITH_DEFAULT = {"train.precision": "fp32", "expert.heading_feedback": "course",
                           "model.wheel_angle_input": False, "train.last_batch": "keep",
                           "loop.select": "validation", "train.device_name": None,
                           "loop.budget_fill": "tail"}
"""Keys added after records were made, with the value every older record ran: a config.yaml
without the key is that value (the observable-label variants, fp32 the only precision; before
protocol 3, a kept last partial batch and selection on the validation set; the CPU, no GPU;
the tail fill of a budget-matched round)."""

UNRESOLVED_DEVICE_RAN_ON = "cpu"
"""What a ``train.device: auto`` of a record made before runs recorded their device means: the
CPU, where every committed record without a recorded device ran. A resolved config never holds
auto, so such a record resumes, is reused and is reported beside newer seeds on the CPU, and
is refused on a GPU."""
ALGO_KEYS_ADDED_WITH_DEFAULT = {
    ("safedagger", "selective"): {"algo.detector": "holdout", "algo.detector_labels": 100,
                                  "algo.detector_stride": 10, "algo.detector_epochs": 50,
                                  "algo.detector_lr": 1e-3,
                                  "algo.detector_network": "shared_head"},
    ("selective",): {"algo.weakness_on": "validation"},
    ("ensembledagger",): {"algo.bootstrap": False},
    ("bc", "dagger", "hgdagger", "lazydagger", "safedagger", "selective"): {
        "algo.members": 1, "algo.bootstrap": False},
}
"""The same for algorithm parameters, per the algorithms that have them (``loop.algo``): the
class head's own-drive detector (algorithms.detector), which every older record of SafeDAgger
and Selective SafeDAgger ran as ``holdout``, Selective SafeDAgger's weakness coefficients,
which every older record took on the validation set, and the learner
(algorithms.base.LearnerParams): one network for the others, EnsembleDAgger's members
unbagged."""


def recorded_config(tree: dict, where: str = "the config") -> dict:
    """A run's config.yaml as ``{dotted key: value}`` (:func:`flat_config`), with what a record
    made before a key existed means: no ``protocol_version`` is version 1, ``train.device``
    auto is :data:`UNRESOLVED_DEVICE_RAN_ON`, and a key of
    :data:`KEYS_ADDED_WITH_DEFAULT` (or of :data:`ALGO_KEYS_ADDED_WITH_DEFAULT`, for its
    algorithms) missing is its value there."""
    flat = flat_config(tree, where)
    flat.setdefault("protocol_version", 1)
    if flat.get("train.device") == "auto":
        flat["train.device"] = UNRESOLVED_DEVICE_RAN_ON
    for key, value in KEYS_ADDED_WITH_DEFAULT.items():
        flat.setdefault(key, value)
    for algos, keys in ALGO_KEYS_ADDED_WITH_DEFAULT.items():
        if flat.get("loop.algo") in algos:
            for key, value in keys.items():
                flat.setdefault(key, value)
    return flat


_ABSENT = object()


def config_differences(before: dict, after: dict, ignore: tuple[str, ...] = ()) -> list[str]:
    """The dotted keys whose values differ between two flattened configs (a key missing on one
    side differs), sorted, less ``ignore`` (e.g. ``seed`` between the seeds of a study)."""
    return sorted(k for k in before.keys() | after.keys()
                  if k not in ignore and before.get(k, _ABSENT) != after.get(k, _ABSENT))


def saved_config(saved: Path) -> dict[str, Any]:
    """A saved config.yaml as :func:`recorded_config` reads it (flat, dotted keys); empty when
    there is no file."""
    import yaml

    if not saved.exists():
        return {}
    return recorded_config(yaml.safe_load(saved.read_text()) or {})


def changed_keys(config: Config, saved: Path, ignore: tuple[str, ...] = ()) -> list[str]:
    """The dotted keys in which ``config`` differs from the saved config.yaml (none when there
    is no file), less :data:`RUN_ONLY_KEYS` and ``ignore``, sorted."""
    if not saved.exists():
        return []
    return config_differences(saved_config(saved), recorded_config(config.to_dict()),
                              ignore=RUN_ONLY_KEYS + ignore)


def check_same_config(config: Config, saved: Path,
                      remedy: str = "resume with the same overrides or use --force",
                      ignore: tuple[str, ...] = ()) -> None:
    """A resumed (or, in compare, reused) run must go on with the configuration it started
    with, seed, ``train.threads`` and ``protocol_version`` included: the first key that
    differs from the saved config.yaml is named. Settings that change no metric
    (:data:`RUN_ONLY_KEYS`, the tracker) may differ, and so may ``ignore``, keys the caller
    knows the run does not read (runs.grid.plan)."""
    changed = changed_keys(config, saved, ignore)
    if changed:
        before = saved_config(saved)
        now = recorded_config(config.to_dict())
        key = changed[0].rstrip(".")
        raise UserInputError(
            f"{saved}: made with a different config ({key}: {before.get(changed[0])!r} "
            f"-> {now.get(changed[0])!r}); {remedy}"
        )


def parse_params(params_type: type, raw: dict[str, Any] | None, algo: str):
    """An algorithm's typed parameters (its ``Params`` dataclass) from ``config.algo``: unknown
    keys and ill-typed values fail in one line, then the dataclass's ``validate()`` runs."""
    params = structured(params_type, raw or {}, f"config: algo ({algo})")
    check = getattr(params, "validate", None)
    if check is not None:
        check()
    return params


def structured(cls: type, raw: Any, where: str):
    """``raw`` (a dict) as the dataclass ``cls``, type-checked field by field: a value that is
    not a dict, an unknown key or an ill-typed value fails in one line starting with
    ``where`` (an algorithm's parameters; the model config a checkpoint carries)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    if not isinstance(raw, dict):
        raise UserInputError(f"{where}: expected a mapping of {cls.__name__}'s fields, got "
                             f"{type(raw).__name__}")
    strict_bools(cls, raw, f"{where}: ")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), raw)
        return OmegaConf.to_object(merged)
    except (OmegaConfBaseException, ValueError, TypeError) as error:
        raise UserInputError(f"{where}: {_one_line(error)}") from None
