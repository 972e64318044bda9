"""An ensemble's members trained side by side: :func:`train_members`, from the seeds
:func:`member_seeds` draws, each on all of D_i or, bagged, on its own bootstrap resample
(:func:`bootstrap_indices`).

Each member is train.train_policy on one torch thread, from ``torch.Generator().manual_seed``
of its own seed (and its own warm start), so its weights depend on nothing but its inputs:
training them in ``workers`` processes at once gives bit-identical members to training them one
after another in this process (tests/test_members.py). With ``workers`` = 1 they are trained
here, one after another, on one thread. The processes are spawned once and kept for the
process's life (one pool, reused by every later call with as many workers).

When two ``compare`` workers share two cores and the other one is busy, the member processes
and that job share the cores (the scheduler's affair; no member's numbers change); when the
other is idle (a seed's last job), the members have both cores to themselves.
"""

from __future__ import annotations

import io
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict

import numpy as np
import torch

from sdagger_cli.config.schema import Config
from sdagger_cli.data.samples import Samples
from sdagger_cli.learning.evaluate import torch_threads
from sdagger_cli.learning.model import MultiTaskNet
from sdagger_cli.learning.policy import Normalisation, Policy, resolve_device
from sdagger_cli.learning.train import train_policy

_POOL: dict[int, ProcessPoolExecutor] = {}


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_member_workers(config: Config, members: int | None = None) -> int:
    """``train.member_workers``, or when null one per CPU (1 on a CUDA device); never more
    than ``members`` when given."""
    workers = config.train.member_workers
    if workers is None:
        cuda = resolve_device(config.train.device).type != "cpu"
        workers = 1 if cuda else cpu_count()
    return max(1, min(workers, members)) if members else workers


def member_seeds(generator: torch.Generator, count: int) -> list[int]:
    """``count`` member seeds drawn from ``generator``, one per member."""
    return [int(s) for s in torch.randint(0, 2**62, (count,), generator=generator).tolist()]


def bootstrap_indices(n: int, generator: torch.Generator) -> np.ndarray:
    """n draws with replacement from range(n) (a bootstrap resample), sorted so the resample
    keeps D_i's order; the same for the same generator state."""
    return np.sort(torch.randint(0, n, (n,), generator=generator).numpy())


def train_members(samples: Samples, config: Config, seeds: list[int],
                  inits: list[Policy | None] | None = None,
                  workers: int | None = None, bootstrap: bool = False,
                  class_rows: np.ndarray | None = None) -> list[Policy]:
    """One policy per seed, trained on ``samples`` under ``config`` (warm-started from
    ``inits[k]`` when given), each on one torch thread; ``workers`` processes at once
    (default :func:`resolve_member_workers`; 1, or any device but the CPU: here, in order).
    ``bootstrap``: member k fits a bootstrap resample of ``samples`` drawn first from its
    seed's generator (then trained from that generator); ``class_rows``: as
    learning.train.train_policy's (not with ``bootstrap``). The members are the same whatever
    ``workers`` is."""
    if bootstrap and class_rows is not None:
        raise ValueError("class_rows index D_i, which a bootstrap resample reorders")
    inits = list(inits) if inits is not None else [None] * len(seeds)
    if len(inits) != len(seeds):
        raise ValueError(f"{len(seeds)} seeds but {len(inits)} warm starts")
    workers = min(resolve_member_workers(config, len(seeds)) if workers is None else workers,
                  len(seeds))
    if workers <= 1 or resolve_device(config.train.device).type != "cpu":
        with torch_threads(1):
            return [_train_one(samples, config, seed, init, bootstrap, class_rows)
                    for seed, init in zip(seeds, inits, strict=True)]
    tasks = [[(k, seeds[k], _pack(inits[k])) for k in range(w, len(seeds), workers)]
             for w in range(workers)]
    pool = _pool(workers)
    trained: dict[int, bytes] = {}
    try:
        futures = [pool.submit(_train_chunk, samples, config, chunk, bootstrap, class_rows)
                   for chunk in tasks]
        for future in futures:
            trained.update(future.result())
    except BaseException:  # a dead or interrupted pool is not reused: the next call starts one
        _POOL.pop(workers, None)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    return [_unpack(trained[k], config) for k in range(len(seeds))]


def _train_one(samples: Samples, config: Config, seed: int, init: Policy | None,
               bootstrap: bool = False, class_rows: np.ndarray | None = None) -> Policy:
    generator = torch.Generator().manual_seed(seed)
    if bootstrap:
        samples = samples.take(bootstrap_indices(len(samples), generator))
    return train_policy(samples, config, generator, init, class_rows=class_rows).policy


def _pool(workers: int) -> ProcessPoolExecutor:
    if workers not in _POOL:
        from multiprocessing import get_context

        _POOL[workers] = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                             initializer=torch.set_num_threads, initargs=(1,))
    return _POOL[workers]


def _train_chunk(samples: Samples, config: Config, chunk, bootstrap: bool,
                 class_rows: np.ndarray | None) -> dict[int, bytes]:
    """In a worker: train its members one after another on one thread."""
    out = {}
    with torch_threads(1):
        for k, seed, packed in chunk:
            init = None if packed is None else _unpack(packed, config)
            out[k] = _pack(_train_one(samples, config, seed, init, bootstrap, class_rows))
    return out


def _pack(policy: Policy | None) -> bytes | None:
    """A policy's weights, normalisation and model config as bytes (exact, torch.save)."""
    if policy is None:
        return None
    buffer = io.BytesIO()
    torch.save({"state_dict": policy.model.state_dict(), "norm": asdict(policy.norm),
                "model_config": policy.model_config, "roi_shape": policy.model.roi_shape,
                "precision": policy.precision}, buffer)
    return buffer.getvalue()


def _unpack(data: bytes, config: Config) -> Policy:
    payload = torch.load(io.BytesIO(data), weights_only=False)
    model = MultiTaskNet(payload["model_config"], payload["roi_shape"])
    model = model.to(memory_format=torch.channels_last)
    model.load_state_dict(payload["state_dict"])
    return Policy(model, Normalisation(**payload["norm"]), payload["model_config"],
                  config.to_dict(), resolve_device(config.train.device),
                  precision=payload["precision"])
