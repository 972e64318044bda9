"""Would EnsembleDAgger train faster as one grouped network? (issue 11)

    .venv/bin/python scripts/bench_grouped_ensemble.py [--members 5] [--batch 32] [--reps 5]

Times one training step (forward and backward) of the default network's convolutions, the
bulk of its FLOPs, for K members: K separate networks, each on its own batch, against one
network whose convolutions have ``groups=K``, each member's batch entering as its own
channel group (channels_last and contiguous). One torch thread; the median of ``--reps``
timings of 10 steps each, the variants interleaved, as ratios measured in one process.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from sdagger_cli.config.schema import ModelConfig


def convolutions(cfg: ModelConfig, groups: int, layout: torch.memory_format) -> nn.Module:
    layers: list[nn.Module] = []
    channels = 3
    for width, kernel, stride in zip(cfg.conv_channels, cfg.conv_kernels, cfg.conv_strides,
                                     strict=True):
        layers += [nn.Conv2d(channels * groups, width * groups, tuple(kernel), tuple(stride),
                             groups=groups), nn.ReLU()]
        channels = width
    return nn.Sequential(*layers).to(memory_format=layout)


def seconds_per_step(step) -> float:
    began = time.perf_counter()
    for _ in range(10):
        step()
    return (time.perf_counter() - began) / 10


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=5)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--reps", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg, k = ModelConfig(), args.members
    last = torch.channels_last
    separate = [convolutions(cfg, 1, last) for _ in range(k)]
    batches = [torch.rand(args.batch, 3, 59, 255).contiguous(memory_format=last)
               for _ in range(k)]

    def separate_step() -> None:
        for net, batch in zip(separate, batches, strict=True):
            net(batch).sum().backward()

    steps = {f"{k} separate networks": separate_step}
    for name, layout in (("channels_last", last), ("contiguous", torch.contiguous_format)):
        grouped = convolutions(cfg, k, layout)
        stacked = torch.cat(batches, dim=1).contiguous(memory_format=layout)
        steps[f"one grouped network ({name})"] = (
            lambda g=grouped, x=stacked: g(x).sum().backward())
    for step in steps.values():
        step()  # warm-up
    times: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(args.reps):  # interleaved, so that a change in the load hits all alike
        for name, step in steps.items():
            times[name].append(seconds_per_step(step))
    base = statistics.median(next(iter(times.values())))
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name}: {median * 1e3:.1f} ms per step, speed-up {base / median:.2f}x")


if __name__ == "__main__":
    main()
