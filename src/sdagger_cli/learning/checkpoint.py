"""Checkpoints: a policy as a plain dict (state_dict of tensors plus metadata: resolved config,
model config, normalisation, versions) written with torch.save and read with
``weights_only=True`` (no pickled code runs); a learner as a folder of ``policy_<k>.pt``, one
per member.
"""

from __future__ import annotations

import errno
import math
import pickle
import platform
import re
import shutil
import warnings
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from sdagger_cli import __version__
from sdagger_cli.config.schema import Config, ModelConfig
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write
from sdagger_cli.learning.cuda import cuda_versions
from sdagger_cli.learning.model import MultiTaskNet, check_model
from sdagger_cli.learning.policy import (
    EnsemblePolicy,
    GatedPolicy,
    Learner,
    Normalisation,
    Policy,
    resolve_device,
)

CHECKPOINT_FORMAT = "sdagger-policy-v1"


def save_checkpoint(policy: Policy, path: Path, meta: dict | None = None) -> None:
    """state_dict + metadata as a plain dict, written atomically."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "state_dict": {k: v.detach().cpu() for k, v in policy.model.state_dict().items()},
        "model_config": asdict(policy.model_config),
        "normalisation": asdict(policy.norm),
        "config": policy.config,
        "roi_shape": list(policy.model.roi_shape),
        "versions": {
            "sdagger": __version__,
            "torch": str(torch.__version__),
            "numpy": np.__version__,
            "python": platform.python_version(),
            **cuda_versions(policy.device),
        },
        "meta": meta or {},
    }
    atomic_write(Path(path), lambda tmp: _torch_save(payload, tmp))


def _torch_save(payload: dict, tmp: Path) -> None:
    """torch.save, its failed writes as OSError: torch's zip writer reports a full disk as a
    RuntimeError without errno or file ("unexpected pos 576 vs 534"), which the CLI would
    show as a traceback; this one names the file (io.atomic_write) and the space left."""
    try:
        torch.save(payload, tmp)
    except RuntimeError as error:
        try:
            free = f"{shutil.disk_usage(tmp.parent).free} bytes free there"
        except OSError:
            free = "its free space unknown"
        torch_said = str(error).strip().splitlines()[0] if str(error).strip() else "no reason"
        raise OSError(errno.EIO, f"torch.save could not write it ({free}; torch: "
                                 f"{torch_said})") from error


ZIP_MAGIC = b"PK\x03\x04"
"""torch.save's file format is a zip archive; anything else is not a checkpoint of ours."""
_PAYLOAD_TYPES = {"state_dict": dict, "model_config": dict, "normalisation": dict,
                  "config": dict, "roi_shape": list}
MAX_ROI_SIDE = 4096


def _read_payload(path: Path) -> dict:
    """torch.load with ``weights_only=True`` (tensors and plain data only: no pickled code
    runs), after checking that the file is a torch zip archive at all."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(4)
    except OSError as error:
        raise UserInputError(f"checkpoint {path}: cannot be read ({error.strerror})") from None
    if not head:
        raise UserInputError(f"checkpoint {path}: empty file, not an sdagger checkpoint")
    if head != ZIP_MAGIC:  # a raw pickle, an image...: never unpickled
        raise UserInputError(f"checkpoint {path}: not an sdagger checkpoint (not a torch.save "
                             "file)")
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError, ValueError):
        raise UserInputError(f"checkpoint {path}: corrupt or truncated (an incomplete torch.save "
                             "file)") from None
    if not any(name.endswith("/data.pkl") or name == "data.pkl" for name in names):
        raise UserInputError(f"checkpoint {path}: not an sdagger checkpoint (a zip file, but "
                             "not a torch.save one)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise UserInputError(f"checkpoint {path}: not an sdagger checkpoint (it holds Python "
                             "objects other than tensors and plain data; none was loaded)") \
            from None
    except Exception:  # torch raises RuntimeError, EOFError, KeyError... on damaged archives
        raise UserInputError(f"checkpoint {path}: corrupt or truncated (torch cannot read "
                             "it)") from None


def _check_payload(payload, path: Path) -> tuple[ModelConfig, tuple[int, int], Normalisation]:
    """Our format tag, then every key the policy needs, with its type; one line each."""
    from sdagger_cli.config.load import structured

    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise UserInputError(f"checkpoint {path}: not an sdagger checkpoint (no "
                             f"format: {CHECKPOINT_FORMAT} tag)")
    where = f"checkpoint {path}"
    for key, kind in _PAYLOAD_TYPES.items():
        if key not in payload:
            raise UserInputError(f"{where}: corrupt: no {key!r} entry")
        if not isinstance(payload[key], kind):
            raise UserInputError(f"{where}: corrupt: {key!r} is a {type(payload[key]).__name__}, "
                                 f"expected a {kind.__name__}")
    if not isinstance(payload.get("meta", {}), dict):
        raise UserInputError(f"{where}: corrupt: 'meta' is not a dict")
    state = payload["state_dict"]
    bad = next((k for k, v in state.items()
                if not isinstance(k, str) or not isinstance(v, torch.Tensor)), None)
    if bad is not None or not state:
        raise UserInputError(f"{where}: corrupt: 'state_dict' is not a mapping of names to "
                             "tensors")
    model_config = structured(ModelConfig, payload["model_config"], f"{where}: model_config")
    try:
        model_config.validate()
    except UserInputError as error:
        raise UserInputError(f"{where}: model_config: {error}") from None
    roi = payload["roi_shape"]
    if (len(roi) != 2 or any(isinstance(v, bool) or not isinstance(v, int) for v in roi)
            or not all(0 < v <= MAX_ROI_SIDE for v in roi)):
        raise UserInputError(f"{where}: corrupt: 'roi_shape' {roi!r} is not [height, width]")
    norm_raw = payload["normalisation"]
    fields = ("steering_mean", "steering_std", "speed_mean", "speed_std")
    if set(norm_raw) != set(fields) or not all(
            isinstance(norm_raw[f], int | float) and not isinstance(norm_raw[f], bool)
            and math.isfinite(norm_raw[f]) for f in fields) \
            or norm_raw["steering_std"] <= 0 or norm_raw["speed_std"] <= 0:
        raise UserInputError(f"{where}: corrupt: 'normalisation' is not {', '.join(fields)} "
                             "as finite numbers (positive std)")
    return model_config, (roi[0], roi[1]), Normalisation(**{f: float(norm_raw[f])
                                                             for f in fields})


def _check_fits(state: dict, model_config: ModelConfig, roi: tuple[int, int], path: Path):
    """The saved tensors must be exactly the network's: names and shapes (checked on a
    network built on torch's meta device, which allocates nothing)."""
    where = f"checkpoint {path}"
    check_model(model_config, roi, f"{where}: model_config")
    with torch.device("meta"):
        shapes = {k: tuple(v.shape) for k, v in
                  MultiTaskNet(model_config, roi).state_dict().items()}
    missing = sorted(set(shapes) - set(state))
    unexpected = sorted(set(state) - set(shapes))
    if missing or unexpected:
        what = (f"missing {missing[0]!r}" if missing else f"unexpected {unexpected[0]!r}")
        raise UserInputError(f"{where}: the state_dict does not fit the model ({what}; "
                             f"{len(missing)} missing, {len(unexpected)} unexpected)")
    for key, shape in shapes.items():
        if tuple(state[key].shape) != shape:
            raise UserInputError(f"{where}: the state_dict does not fit the model ({key} is "
                                 f"{list(state[key].shape)}, the model's is {list(shape)})")
        if not state[key].is_floating_point():
            raise UserInputError(f"{where}: corrupt: {key} is not a float tensor")
        if not bool(torch.isfinite(state[key]).all()):
            raise UserInputError(f"{where}: corrupt: {key} holds NaN or infinite weights")


def load_checkpoint(path: Path, device: str = "auto") -> Policy:
    """The Policy saved by :func:`save_checkpoint` (``weights_only=True``: no pickled code).

    Anything else is one UserInputError line naming the file: not a torch.save file, a
    truncated or corrupt one, a foreign one (another program's state_dict or objects), or one
    with our format tag whose entries are missing, ill-typed or do not fit the network.
    """
    path = Path(path)
    if path.is_dir():
        raise UserInputError(f"checkpoint {path} is a directory, not a .pt file")
    if not path.is_file():
        raise UserInputError(f"checkpoint {path} does not exist")
    payload = _read_payload(path)
    model_config, roi, norm = _check_payload(payload, path)
    state = payload["state_dict"]
    _check_fits(state, model_config, roi, path)
    model = MultiTaskNet(model_config, roi)
    model.load_state_dict(state)
    model = model.to(memory_format=torch.channels_last)
    return Policy(
        model, norm, model_config, payload["config"], resolve_device(device),
        payload.get("meta", {}),
    )


def save_learner(learner: Learner, directory: Path, meta: dict) -> None:
    """Its members as ``policy_<k>.pt``, and a :class:`GatedPolicy`'s safety network as
    :data:`DETECTOR_FILE`."""
    members = learner.members
    for k, member in enumerate(members):
        save_checkpoint(member, directory / f"policy_{k}.pt", meta)
    if isinstance(learner, GatedPolicy):
        save_checkpoint(learner.detector, directory / DETECTOR_FILE, meta)


MEMBER_NAME = re.compile(r"^policy_(0|[1-9][0-9]{0,3})\.pt$")
DETECTOR_FILE = "detector.pt"
"""A gated learner's dedicated safety network (``algo.detector_network=dedicated``)."""
LEARNER_EXTRAS = ("eval_states.npz", DETECTOR_FILE)
"""What else a run's iter_<i>/ (and so best/) holds besides its members (runs.rundir)."""


def learner_members(folder: Path) -> list[Path]:
    """The member checkpoints of a learner folder, in order: it must hold exactly
    ``policy_0.pt`` .. ``policy_<k-1>.pt`` (:func:`save_learner`) and at most the files of
    :data:`LEARNER_EXTRAS`; anything else (a stray copy, a gap in the numbering, a folder) is
    one UserInputError line, so no stray file ever becomes an ensemble member."""
    members: dict[int, Path] = {}
    try:
        entries = sorted(folder.iterdir())
    except OSError as error:
        raise UserInputError(f"{folder}: cannot be read ({error.strerror or error})") from None
    for entry in entries:
        match = MEMBER_NAME.match(entry.name)
        if entry.name in LEARNER_EXTRAS and entry.is_file():
            continue
        if not match or not entry.is_file():
            raise UserInputError(
                f"{folder}: unexpected {'folder' if entry.is_dir() else 'file'} "
                f"{entry.name!r} in a learner folder: it holds its policy_*.pt members, "
                f"policy_0.pt ... policy_<k-1>.pt, and {', '.join(LEARNER_EXTRAS)} only; "
                "remove it, or give one .pt file")
        members[int(match.group(1))] = entry
    if not members:
        raise UserInputError(f"{folder}: no policy_*.pt checkpoints in this folder (give a "
                             "policy .pt, or a run's iter_<i>/ or best/ folder)")
    gap = next((k for k in range(len(members)) if k not in members), None)
    if gap is not None:
        raise UserInputError(f"{folder}: no policy_{gap}.pt, but policy_{max(members)}.pt: a "
                             "learner folder holds policy_0.pt ... policy_<k-1>.pt")
    return [members[k] for k in range(len(members))]


def load_learner(path: Path, config: Config):
    """A checkpoint file, or a folder of policy_*.pt (a run's iter_<i>/ or best/): one policy,
    or an ensemble when the folder holds several, gated by the folder's dedicated safety
    network where it holds :data:`DETECTOR_FILE` (:class:`GatedPolicy`). Each network must see
    the camera ROI of ``config`` and have been trained with its ``model.wheel_angle_input``
    (the input the env gives)."""
    path = Path(path)
    if path.is_file():
        members = [load_checkpoint(path, config.train.device)]
    elif path.is_dir():
        paths = learner_members(path)
        members = [load_checkpoint(p, config.train.device) for p in paths]
    else:
        raise UserInputError(f"checkpoint {path} does not exist")
    checked = list(zip(members, [path] if path.is_file() else paths, strict=True))
    detector = path / DETECTOR_FILE
    if path.is_dir() and detector.is_file():
        checked.append((load_checkpoint(detector, config.train.device), detector))
    roi = (config.camera.roi_height, config.camera.roi_width)
    for member, source in checked:
        if tuple(member.model.roi_shape) != roi:
            raise UserInputError(
                f"checkpoint {source}: trained on a {member.model.roi_shape[0]}x"
                f"{member.model.roi_shape[1]} camera ROI, but camera.roi_height x roi_width is "
                f"{roi[0]}x{roi[1]}"
            )
        wheel = member.model_config.wheel_angle_input
        if wheel != config.model.wheel_angle_input:
            raise UserInputError(
                f"checkpoint {source}: trained with model.wheel_angle_input={str(wheel).lower()}"
                f" (the input the env gives it), but the config has "
                f"{str(config.model.wheel_angle_input).lower()}: pass "
                f"model.wheel_angle_input={str(wheel).lower()}")
    learner = members[0] if len(members) == 1 else EnsemblePolicy(members, config.labels)
    return GatedPolicy(learner, checked[-1][0]) if len(checked) > len(members) else learner
