"""The shared start of one seed (Algorithm 1's first lines): D0 collected by the expert, a
separate front-camera validation set (the paper's "pre-collected dataset") and pi_0 trained on
D0. They are computed once per seed and configuration, whichever algorithm asks first, and
shared by every algorithm of a compare (runs.rundir.SharedDir), so that all start alike. An
ensemble's extra initial members, trained on D0 too, are kept there as well
(:func:`shared_members`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from contextlib import ExitStack
from pathlib import Path

from sdagger_cli.config.schema import RUN_ONLY_KEYS, Config
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.data.samples import Samples
from sdagger_cli.data.store import Dataset
from sdagger_cli.io import atomic_write_json
from sdagger_cli.learning.checkpoint import load_checkpoint, save_checkpoint
from sdagger_cli.learning.evaluate import evaluate_closed_loop, validation_report
from sdagger_cli.learning.figures import ClosedLoopEvaluation
from sdagger_cli.learning.members import resolve_member_workers, train_members
from sdagger_cli.learning.policy import Policy
from sdagger_cli.learning.train import train_policy
from sdagger_cli.runs.rundir import LockBusy, SharedDir
from sdagger_cli.runs.seeds import numpy_rng, torch_rng

SHARED_START_PACKAGES = ("config", "sim", "data", "learning")
"""The subpackages that make D0, the validation set and pi_0 (with labels.py): their source is
part of the shared start's key, so a code change there never reuses a stale cache."""


def shared_key(config: Config) -> str:
    """What the shared start depends on: the config (less the loop, the algorithm and the
    settings that change no metric), the device kind it computes on (:func:`device_key`) and
    the source of :data:`SHARED_START_PACKAGES` and ``labels.py``."""
    parts = {k: v for k, v in config.to_dict().items() if k not in ("loop", "algo", "seed")}
    parts["train"] = {k: v for k, v in parts["train"].items() if k != "device_name"}
    parts["train"]["device"] = device_key(config)
    for key in RUN_ONLY_KEYS:  # "group.key" or a top-level key
        group, _, name = key.rpartition(".")
        (parts.get(group, {}) if group else parts).pop(name, None)
    parts["loop"] = {"validation_samples": config.loop.validation_samples}
    digest = hashlib.sha256(json.dumps(parts, sort_keys=True, allow_nan=False).encode())
    package = Path(__file__).resolve().parent.parent
    sources = [package / "labels.py"]
    for name in SHARED_START_PACKAGES:
        sources += sorted((package / name).rglob("*.py"))
    for path in sources:
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def device_key(config: Config) -> str:
    """``train.device`` as the shared start's key holds it: a pi_0 trained on one device kind
    is never reused on another. On the CPU it is ``auto``, the value every key held before runs
    recorded their device, so a CPU key stays the one it was (the same config and source
    reuse the same cache, whether train.device was auto or cpu); on CUDA it is the device and
    its GPU's name (``cuda:0 NVIDIA H100 80GB HBM3``), since the floats differ between GPU
    models."""
    train = config.train
    if not train.device.startswith("cuda"):
        return "auto"
    return f"{train.device} {train.device_name}" if train.device_name else train.device


def _front_camera_only(config: Config) -> Config:
    """The validation set holds what the policy sees when it drives: front-camera frames
    labelled by the expert (no Eq. 3cam side-camera labels)."""
    return dataclasses.replace(config, data=dataclasses.replace(config.data, cameras=["front"]))


@dataclasses.dataclass(frozen=True)
class SharedStart:
    """Algorithm 1's first two lines for one seed: D0 collected by the expert, pi_0 trained on
    it, and the pre-collected validation set, with pi_0's validation report and closed-loop
    evaluation (row 0 when the algorithm starts from pi_0 itself)."""

    d0: Samples
    validation_set: Samples
    pi0: Policy
    pi0_validation: dict
    pi0_evaluation: ClosedLoopEvaluation


def shared_start(config: Config, seed: int, results: Path, log=print) -> SharedStart:
    """The seed's :class:`SharedStart`, computed once per seed and configuration, whichever
    algorithm asks first (a file lock serialises them)."""
    shared = SharedDir.of(results, shared_key(config), seed)
    with shared.locked():
        if not shared.finished:
            if shared.path.exists():
                shutil.rmtree(shared.path)
            log(f"shared start for seed {seed}: collecting D0 and the validation set")
            d0 = collect_expert_data(config, config.data.d0_samples, numpy_rng(seed, "d0"))
            Dataset(shared.d0).append(d0, "d0")
            validation = collect_expert_data(_front_camera_only(config),
                                             config.loop.validation_samples,
                                             numpy_rng(seed, "validation"))
            Dataset(shared.validation).append(validation, "validation")
            log("training pi_0 on D0")
            pi0 = train_policy(d0, config, torch_rng(seed, "pi0")).policy
            save_checkpoint(pi0, shared.pi0, {"seed": seed})
            report = validation_report(pi0, validation, config.labels)
            evaluation = evaluate_closed_loop(pi0, config, numpy_rng(seed, "eval0"), "train")
            atomic_write_json(shared.pi0_metrics, {"validation": report,
                                                   "evaluation": evaluation.to_dict()})
            shared.mark_done()
    metrics = json.loads(shared.pi0_metrics.read_text())
    return SharedStart(Dataset(shared.d0).samples, Dataset(shared.validation).samples,
                       load_checkpoint(shared.pi0, config.train.device), metrics["validation"],
                       ClosedLoopEvaluation.from_dict(metrics["evaluation"]))


def shared_members(config: Config, seed: int, results: Path, d0: Samples,
                   member_seeds: list[int]) -> list[Policy]:
    """Policies trained on D0, one from each of ``member_seeds``: an ensemble's extra initial
    members (algorithms.ensembledagger), each trained once per seed, configuration and member
    seed and kept in the shared start, so that a second ensemble algorithm, a rerun or a
    resume loads it. A process takes as many members as it has member workers
    (learning.members) among those nobody holds and trains them side by side; two processes
    that need them at once (EnsembleDAgger and ThriftyDAgger of a seed, started side by side)
    so split the work, and each waits only for those another process is still training.
    Always returned as loaded from disk, as pi_0 is."""
    shared = SharedDir.of(results, shared_key(config), seed)
    pending = [s for s in member_seeds if not shared.member(s).exists()]
    workers = resolve_member_workers(config, len(pending) or 1)
    while pending:
        with ExitStack() as held:
            mine = []
            for member_seed in pending:
                if len(mine) == workers:
                    break
                try:
                    held.enter_context(shared.member_locked(member_seed, wait=False))
                    mine.append(member_seed)
                except LockBusy:
                    continue
            _train_members(config, seed, d0, mine, shared)
        pending = [s for s in pending if s not in mine]
        if pending and not mine:  # every one left is being trained elsewhere: wait
            with shared.member_locked(pending[0]):
                _train_members(config, seed, d0, [pending[0]], shared)  # if its trainer died
            pending.pop(0)
    return [load_checkpoint(shared.member(s), config.train.device) for s in member_seeds]


def _train_members(config: Config, seed: int, d0: Samples, member_seeds: list[int],
                   shared: SharedDir) -> None:
    """Train and save the members not there already (call with their locks held)."""
    todo = [s for s in member_seeds if not shared.member(s).exists()]
    for member_seed, policy in zip(todo, train_members(d0, config, todo), strict=True):
        save_checkpoint(policy, shared.member(member_seed),
                        {"seed": seed, "member_seed": member_seed})
