"""Speed and learning checks of the learning core (issue: Speed, Learning must work).

``bench_learning(config)``: train samples/s through the real pipeline (train.train_policy:
uint8 batches, /255, brightness augmentation, NAdam) in fp32 and in bf16 (``train.precision``)
and their ratio, and through a plain PyTorch loop over the same network on in-memory float
tensors, in the same process; the FLOP utilisation of the real pipeline (its FLOP/s over the
matmul peak of the precision in use, fp32 and bf16 peaks both measured in the same run, on the
same threads); the inference rate of Policy.act by batch (the eval batch ``eval.cars`` among
them) on one thread, as evaluation and rollouts run it; and the seconds to evaluate 10000
closed-loop samples (render, expert, policy inference).

``check_learning(config)``: BC on D0, then the mean l2 on the train track of the trained and of
an untrained network, the trained one's closed-loop figures (off-road per km, ...) and
evaluate.lap_test: one full lap from the start line without leaving the road.

``seeds_table(config, seeds)``: check_learning for each seed, one compact row per seed (mean l2,
off-road events per km, full lap, ...) and their mean: front-only against three cameras is

    python -m sdagger_cli.tools.learning_bench --learning --seeds 0,1,2 \
        "data.cameras=[front,left,right]"

    python -m sdagger_cli.tools.learning_bench [--learning [--seeds 0,1,2]] [overrides...]

check_learning trains on ``train.threads`` torch threads, as a run does; bench_learning measures
speed on min(2, cpus) threads, whatever ``train.threads`` says.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

import numpy as np
import torch

from sdagger_cli.config.load import load_config
from sdagger_cli.config.schema import Config
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.data.samples import profile_length
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import strict_json
from sdagger_cli.learning.evaluate import evaluate_closed_loop, lap_test, torch_threads
from sdagger_cli.learning.model import build_model, multitask_loss
from sdagger_cli.learning.policy import Normalisation, resolve_device
from sdagger_cli.learning.precision import cpu_has_bf16, device_has_bf16, resolve_precision
from sdagger_cli.learning.train import train_policy, untrained_policy


def train_flops_per_sample(config: Config, roi_shape=(59, 255)) -> float:
    """Forward plus backward FLOPs of one training sample of the regression heads, as torch's
    FlopCounterMode counts them at ``train.batch_size`` (convolutions and matmuls; the LSTM's
    few are not counted)."""
    from torch.utils.flop_counter import FlopCounterMode

    batch = config.train.batch_size
    model = build_model(config.model, torch.Generator().manual_seed(0), roi_shape)
    images = torch.rand(batch, 3, *roi_shape).contiguous(memory_format=torch.channels_last)
    speeds = torch.zeros(batch, profile_length(config))
    with FlopCounterMode(display=False) as counter:
        losses = multitask_loss(model(images, speeds), torch.zeros(batch), torch.zeros(batch))
        losses["total"].backward()
    return counter.get_total_flops() / batch


def matmul_peak_flops(seconds: float = 1.0, n: int = 1024,
                      dtype: torch.dtype = torch.float32) -> float:
    """FLOP/s of an n x n torch.mm in ``dtype`` on the current torch threads: the best of
    repeated timed rounds of 4 products, after one warm-up (2 n^3 FLOPs a product)."""
    a, b = torch.rand(n, n).to(dtype), torch.rand(n, n).to(dtype)
    return best_rate(lambda: torch.mm(a, b), 2 * n**3, 4, seconds)


def best_rate(work, units: float, calls: int, seconds: float) -> float:
    """Units per second of ``work`` (``units`` a call): one warm-up call, then the best of
    timed rounds of ``calls`` calls for ``seconds`` (at least one round)."""
    work()
    best, start = 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        began = time.perf_counter()
        for _ in range(calls):
            work()
        best = max(best, calls * units / (time.perf_counter() - began))
    return best


def reference_samples_per_s(samples, config: Config, epochs: int, generator) -> float:
    """Plain loop: the same network and optimiser on pre-normalised in-memory float tensors."""
    device = resolve_device(config.train.device)
    model = build_model(config.model, generator, samples.images.shape[1:3]).to(device)
    norm = Normalisation.fit(samples.actions)
    images = torch.from_numpy(samples.images).permute(0, 3, 1, 2).float().div(255).to(device)
    speeds = norm.speeds(samples.speeds, config.model.wheel_angle_input).to(device)
    steering, speed = (t.to(device) for t in norm.targets(samples.actions))
    train = config.train
    params = [p for name, p in model.named_parameters() if not name.startswith("class_head")]
    optimizer = torch.optim.NAdam(params, lr=train.lr, betas=(train.beta1, train.beta2),
                                  foreach=True)
    start = time.perf_counter()
    for _ in range(epochs):
        order = torch.randperm(len(samples), generator=generator).to(device)
        for i in range(0, len(order), train.batch_size):
            idx = order[i : i + train.batch_size]
            losses = multitask_loss(model(images[idx], speeds[idx]), steering[idx], speed[idx])
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimizer.step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return epochs * len(samples) / (time.perf_counter() - start)


INFER_BATCHES = (1, 4, 8, 16, 32)
"""Batches of the inference bench (``eval.cars`` is added when not among them)."""


def inference_samples_per_s(policy, data, batch: int, seconds: float = 0.5) -> float:
    """Policy.act's samples/s on batches of ``batch`` stored frames (numpy in, numpy out, as a
    Fleet calls it), on the current torch threads: the best of timed rounds of 8 calls."""
    frames, speeds = data.images[:batch], data.speeds[:batch]
    return best_rate(lambda: policy.act(frames, speeds), batch, 8, seconds)


def _median(values: list[float]) -> float:
    return float(np.median(values))


def bench_learning(config: Config, samples: int = 1600, repeats: int = 3,
                   eval_samples: int = 10000, matmul_n: int = 1024) -> dict:
    """train_samples_per_s (in ``train.precision``), train_samples_per_s_fp32 / _bf16 and
    train_bf16_over_fp32 (medians of ``repeats``, interleaved), train_reference_samples_per_s,
    train_flop_utilization (the real pipeline's FLOP/s over the matmul peak of the precision
    in use, both on the same threads), matmul_peak_gflops (fp32) and matmul_peak_gflops_bf16,
    infer_samples_per_s at the eval batch and infer_samples_per_s_by_batch, eval_10k_s;
    training on min(2, cpus) torch threads, inference on one."""
    rng = np.random.default_rng(config.seed)
    data = collect_expert_data(config, samples, rng)
    device = resolve_device(config.train.device)
    precision = resolve_precision(config.train.precision, device)
    # Emulated bf16 (a CPU without AMX or AVX512-BF16) is ~10x slower than fp32: time it on a
    # fifth of the samples (the same batches, so the same samples/s), not for minutes.
    subset = {"fp32": data, "bf16": data if device_has_bf16(device) else
              data.take(np.arange(min(len(data), max(samples // 5, 2 * config.train.batch_size))))}
    quick = {p: replace(config, train=replace(config.train, epochs=1, class_holdout=0.0,
                                              precision=p)) for p in ("fp32", "bf16")}
    rates: dict[str, list[float]] = {"fp32": [], "bf16": []}
    reference, policies = [], {}
    flops = train_flops_per_sample(config, data.images.shape[1:3])
    with torch_threads(min(2, os.cpu_count() or 1)):
        peak = {"fp32": matmul_peak_flops(n=matmul_n),
                "bf16": matmul_peak_flops(n=matmul_n, dtype=torch.bfloat16)}
        for repeat in range(repeats):
            generator = torch.Generator().manual_seed(config.seed + repeat)
            reference.append(reference_samples_per_s(data, quick["fp32"], 1, generator))
            for name in ("fp32", "bf16") if repeat % 2 == 0 else ("bf16", "fp32"):
                generator = torch.Generator().manual_seed(config.seed + repeat)
                result = train_policy(subset[name], quick[name], generator)
                rates[name].append(result.train_samples_per_s)
                policies[name] = result.policy
    batches = sorted({*INFER_BATCHES, config.eval.cars})
    with torch_threads(1):
        by_batch = {name: {str(b): round(inference_samples_per_s(policy, data, b), 1)
                           for b in batches} for name, policy in policies.items()}
    evaluation = evaluate_closed_loop(policies[precision], config, rng, samples=eval_samples)
    train_rate = {name: _median(values) for name, values in rates.items()}
    return {
        "train_precision": precision,
        "train_samples_per_s": round(train_rate[precision], 1),
        "train_samples_per_s_fp32": round(train_rate["fp32"], 1),
        "train_samples_per_s_bf16": round(train_rate["bf16"], 1),
        "train_bf16_over_fp32": round(train_rate["bf16"] / train_rate["fp32"], 3),
        "train_reference_samples_per_s": round(_median(reference), 1),
        "train_pipeline_ratio": round(train_rate["fp32"] / _median(reference), 3),
        "train_mflop_per_sample": round(flops / 1e6, 2),
        "matmul_peak_gflops": round(peak["fp32"] / 1e9, 1),
        "matmul_peak_gflops_bf16": round(peak["bf16"] / 1e9, 1),
        "train_flop_utilization": round(train_rate[precision] * flops / peak[precision], 3),
        "cpu_native_bf16": cpu_has_bf16(),
        "infer_batch": config.eval.cars,
        "infer_samples_per_s": by_batch[precision][str(config.eval.cars)],
        "infer_samples_per_s_by_batch": by_batch,
        "eval_10k_s": round(evaluation.wall_s, 2),
    }


def check_learning(config: Config, seed: int | None = None) -> dict:
    """BC on D0 (data.d0_samples): trained vs untrained mean l2 on the train track."""
    seed = config.seed if seed is None else seed
    from sdagger_cli.runs.seeds import numpy_rng, torch_rng

    data = collect_expert_data(config, config.data.d0_samples, numpy_rng(seed, "d0"))
    generator = torch_rng(seed, "pi0")
    with torch_threads(config.train.threads):
        result = train_policy(data, config, generator)
        untrained = untrained_policy(config, generator, data)
    trained_eval = evaluate_closed_loop(result.policy, config, numpy_rng(seed, "eval0"))
    untrained_eval = evaluate_closed_loop(untrained, config, numpy_rng(seed, "eval0"))
    lap = lap_test(result.policy, config)
    return {
        "train_s": round(result.wall_s, 1),
        "lap": lap,
        "trained": trained_eval.to_dict(),  # the bench's JSON: every figure by name
        "untrained": untrained_eval.to_dict(),
        "trained_mean_l2": trained_eval.mean_l2,
        "untrained_mean_l2": untrained_eval.mean_l2,
        "full_lap": lap["full_lap"],
    }


ROW_KEYS = ("mean_l2", "offroad_per_km", "offroad_events", "distance_m",
            "mean_abs_steering_error_deg", "mean_abs_speed_error_ms", "mean_speed_ms")


def seeds_table(config: Config, seeds: list[int]) -> dict:
    """check_learning for each seed: one row per seed (the trained policy's closed-loop figures,
    the lap test) and the mean over seeds (full_lap: the share of seeds with a full lap)."""
    rows = []
    for seed in seeds:
        out = check_learning(config, seed)
        trained = out["trained"]
        row = {"seed": seed, **{key: trained[key] for key in ROW_KEYS}}
        row.update(full_lap=out["full_lap"], lap_progress_m=out["lap"]["progress_m"],
                   lap_left_road=out["lap"]["left_road"],
                   untrained_mean_l2=out["untrained_mean_l2"], train_s=out["train_s"])
        rows.append(row)
    mean = {key: float(np.mean([np.nan if row[key] is None else row[key] for row in rows]))
            for key in ("mean_l2", "offroad_per_km", "mean_abs_steering_error_deg",
                        "mean_abs_speed_error_ms", "mean_speed_ms")}
    mean["full_lap"] = float(np.mean([row["full_lap"] for row in rows]))
    return {
        "cameras": list(config.data.cameras),
        "side_camera_labels": config.data.side_camera_labels,
        "side_steering_offset_deg": config.data.side_steering_offset_deg,
        "p_speed": config.data.p_speed,
        "seeds": rows,
        "mean": mean,
    }


def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` -> [0, 1, 2]; anything else is one UserInputError line."""
    try:
        seeds = [int(item) for item in text.split(",") if item.strip()]
    except ValueError:
        seeds = []
    if not seeds:
        raise UserInputError(f"--seeds must be a comma-separated list of integers, got {text!r}")
    return seeds


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    learning = "--learning" in argv
    seeds, overrides = None, []
    items = iter(a for a in argv if a != "--learning")
    for item in items:
        if item == "--seeds":
            seeds = parse_seeds(next(items, ""))
        elif item.startswith("--seeds="):
            seeds = parse_seeds(item.split("=", 1)[1])
        else:
            overrides.append(item)
    if seeds is not None and not learning:
        raise UserInputError("--seeds needs --learning")
    config = load_config(overrides)
    if seeds is not None:
        out = seeds_table(config, seeds)
    else:
        out = check_learning(config) if learning else bench_learning(config)
    print(strict_json(out, "learning bench"))


if __name__ == "__main__":
    main()
