"""The config loader: the only module that touches Hydra and OmegaConf.

:func:`load_config` composes ``conf/`` with Hydra's compose API, merges the result onto the
typed dataclasses of config.schema (so unknown keys and ill-typed values fail) and validates
it once, up front; the rest of the code only ever sees the dataclasses. Every failure is one
UserInputError line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sdagger_cli.config.schema import RUN_ONLY_KEYS, Config
from sdagger_cli.errors import UserInputError
from sdagger_cli.paths import conf_dir


def _hydra_compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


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
        if "=" not in item:
            raise UserInputError(
                f"override {item!r} is not of the form key=value (e.g. expert.v_cruise=12)"
            )
        if not item.split("=", 1)[0].lstrip("+~"):
            raise UserInputError(
                f"override {item!r} has no key before '=' (e.g. expert.v_cruise=12)"
            )
    if algo is not None:
        prefix = [f"loop.algo={algo}"]
        if (conf_dir() / "algo" / f"{algo}.yaml").is_file():
            prefix.append(f"+algo={algo}")
        overrides = prefix + overrides
    try:
        composed = _hydra_compose(overrides)
        schema = OmegaConf.structured(Config)
        merged = OmegaConf.merge(schema, composed)
        config = OmegaConf.to_object(merged)
    except (HydraException, OmegaConfBaseException, ValueError) as error:
        raise UserInputError(f"config: {_one_line(error)}") from None
    assert isinstance(config, Config)
    return config.validate()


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


def _flatten(tree, prefix: str = "") -> dict:
    if not isinstance(tree, dict):
        return {prefix: tree}
    flat = {}
    for key, value in tree.items():
        flat.update(_flatten(value, f"{prefix}{key}." if isinstance(value, dict) else
                             f"{prefix}{key}"))
    return flat


def check_same_config(config: Config, saved: Path,
                      remedy: str = "resume with the same overrides or use --force") -> None:
    """A resumed (or, in compare, reused) run must go on with the configuration it started
    with: the first key that differs from the saved config.yaml is named. Settings that
    change no metric (:data:`RUN_ONLY_KEYS`, the tracker) may differ."""
    import yaml

    if not saved.exists():
        return
    before = _flatten(yaml.safe_load(saved.read_text()) or {})
    now = _flatten(config.to_dict())
    changed = sorted(k for k in before.keys() | now.keys()
                     if before.get(k) != now.get(k) and k not in RUN_ONLY_KEYS)
    if changed:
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
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), raw)
        return OmegaConf.to_object(merged)
    except (OmegaConfBaseException, ValueError, TypeError) as error:
        raise UserInputError(f"{where}: {_one_line(error)}") from None
