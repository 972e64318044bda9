"""Where should the unsafe detector learn? pi_0's class head, retrained on its own drives
(issue 23, item 2; algorithms.detector).

    PYTHONPATH=src .venv/bin/python scripts/measure_detector.py --results results/regime/off/paper \
        experiment=paper data=expert_only [--seed 0] [--labels 100,300,1000] \
        [--strides 1,10] [--fits 50:1e-3] [--eval 3000]

For one seed's shared start (runs.shared.shared_start; cached under ``--results``, the
experiment's folder, computed if absent): pi_0 drives alone on the train track and the expert
labels its states (algorithms.detector.label_own_drive, seed stream ("detector", 0)),
``--labels`` of them, one car-step in every k of ``--strides``; its class head is retrained on
them (retrain_class_head) at each ``--fits`` (epochs, learning rate);
each detector is scored (AUROC, recall at P(unsafe) > 0.5, flagged share) on a separate drive
of ``--eval`` states from the stream ("eval", 0), which trains nothing. The first row is pi_0's
class head as trained on D0's held-out split (``algo.detector=holdout``). One seed is one
sample.

With ``--dedicated EPOCHS:LR`` (issue 23: "where a dedicated safety network beats the shared
class head"), a second table on one expert-labelled drive of ``--eval`` states of pi_0 (stream
("eval", 0), every car-step; both detectors are scored on the same states, whose truth is
pi_0's own error): per ``--labels`` (first stride), the shared class head retrained as above
(first ``--fits``) against a dedicated safety network (EPOCHS:LR, each given one or more,
comma-separated), a separate copy of pi_0's whole network (initialised from
it; Zhang and Cho's safety network reads the primary policy's features) trained end to end on
the class loss alone, with the same labels. pi_0 drives either way; only P(unsafe) differs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sdagger_cli.algorithms.detector import (
    label_own_drive,
    retrain_class_head,
    train_dedicated_detector,
)
from sdagger_cli.config.load import load_config
from sdagger_cli.labels import SAFE, is_unsafe
from sdagger_cli.learning.evaluate import detector_metrics, evaluate_closed_loop, torch_threads
from sdagger_cli.runs.loop import with_seed
from sdagger_cli.runs.seeds import numpy_rng, torch_rng
from sdagger_cli.runs.shared import shared_start
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*")
    parser.add_argument("--results", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--labels", default="100,300,1000")
    parser.add_argument("--fits", default="10:1e-5,50:1e-3,200:1e-3",
                        help="epochs:lr pairs for the class head's retraining")
    parser.add_argument("--eval", type=int, default=3000)
    parser.add_argument("--strides", default="1",
                        help="label one car-step in every k of the own drive, per k listed")
    parser.add_argument("--dedicated", default=None,
                        help="EPOCHS:LR,... of a dedicated safety network against the shared head")
    args = parser.parse_args()
    config = with_seed(load_config(args.overrides, algo="safedagger"), args.seed)
    _, _, pi0, _, _ = shared_start(config, args.seed, args.results, log=lambda _: None)
    env = make_env("train", config)
    expert = Expert(env.track, config.expert)

    def score(policy) -> dict:
        result = evaluate_closed_loop(policy, config, numpy_rng(args.seed, "eval", 0), "train",
                                      args.eval)
        return {**result["detector"], "unsafe_share": result["unsafe_share"],
                "mean_l2": result["mean_l2"]}

    print(f"seed {args.seed}, {' '.join(args.overrides)}; scored on {args.eval} states of "
          "pi_0's own drive (stream eval 0)")
    print("| head trained on | labels | epochs | lr | AUROC | recall | flagged share | "
          "unsafe share | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    base = score(pi0)
    print(f"| D0's held-out split (holdout) | - | {config.train.class_epochs} | "
          f"{config.train.class_lr:g} | {base['auroc']:.3f} | {base['recall']:.3f} | "
          f"{base['flagged_share']:.3f} | {base['unsafe_share']:.3f} | - |", flush=True)
    for stride in (int(k) for k in args.strides.split(",")):
        for n in (int(n) for n in args.labels.split(",")):
            drive = label_own_drive(pi0, env, expert, config,
                                    numpy_rng(args.seed, "detector", 0), n, stride)
            for fit in args.fits.split(","):
                epochs, lr = fit.split(":")
                start = time.perf_counter()
                head = retrain_class_head(pi0, drive, config,
                                          torch_rng(args.seed, "detector", 0), int(epochs),
                                          float(lr))
                wall = time.perf_counter() - start
                result = score(head)
                print(f"| own drive, stride {stride} | {n} | {epochs} | {float(lr):g} | "
                      f"{result['auroc']:.3f} | {result['recall']:.3f} | "
                      f"{result['flagged_share']:.3f} | {result['unsafe_share']:.3f} | "
                      f"{wall:.1f} |", flush=True)
    if args.dedicated:
        compare_dedicated(args, config, pi0, env, expert)


def compare_dedicated(args, config, pi0, env, expert) -> None:
    shared_fit = args.fits.split(",")[0]
    fits = [("shared class head", retrain_class_head, shared_fit)] + [
        ("dedicated network", train_dedicated_detector, fit) for fit in args.dedicated.split(",")]
    stride = int(args.strides.split(",")[0])
    scored = label_own_drive(pi0, env, expert, config, numpy_rng(args.seed, "eval", 0),
                             args.eval)
    truth = is_unsafe(pi0.predict(scored).actions, scored.actions, config.labels)
    print(f"\nscored on {len(scored)} expert-labelled states of pi_0's own drive (stream eval "
          f"0), unsafe share {truth.mean():.3f}")
    print("| labels | detector | epochs | lr | AUROC | recall | flagged share | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for n in (int(n) for n in args.labels.split(",")):
        drive = label_own_drive(pi0, env, expert, config, numpy_rng(args.seed, "detector", 0),
                                n, stride)
        for name, fit, epochs_lr in fits:
            epochs, lr = epochs_lr.split(":")
            start = time.perf_counter()
            detector = fit(pi0, drive, config, torch_rng(args.seed, "detector", 0), int(epochs),
                           float(lr))
            wall = time.perf_counter() - start
            p_unsafe = 1.0 - detector.predict(scored).class_probs[:, SAFE]
            m = detector_metrics(p_unsafe, truth)
            print(f"| {n} | {name} | {epochs} | {float(lr):g} | {m['auroc']:.3f} | "
                  f"{m['recall']:.3f} | {np.mean(p_unsafe > 0.5):.3f} | {wall:.1f} |",
                  flush=True)


if __name__ == "__main__":
    with torch_threads(load_config([]).train.threads):  # as runs pin it (train.threads: 1)
        main()
