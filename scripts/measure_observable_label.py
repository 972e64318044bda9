"""Does an observable label make pi_0's unsafe detector work? (issue 23, item 1)

    PYTHONPATH=src .venv/bin/python scripts/measure_observable_label.py \
        [--preset demo] [--seed 0] [--results /tmp/observable_label] [--settings a,b,...]

For each setting, the shared start of one seed (runs.shared.shared_start: D0 collected by the
expert, the front-camera validation set, pi_0 trained on D0, then pi_0 driving alone on the
train track with the expert labelling every visited state, learning.evaluate's
``evaluate_closed_loop``). Printed per setting: on the validation set (D0's distribution)
pi_0's mean l2, unsafe share and the class head's AUROC; on pi_0's own drive its mean l2,
unsafe share, the detector's AUROC and recall at P(unsafe) > 0.5 (Eq. l2_norm_metric's true
label), and off-road events per km. The settings are today's default, the two observable-label
variants (a: ``model.wheel_angle_input=true``; b: ``expert.heading_feedback=body``), each with
and without ``data.steering_noise=0``, and each under ``data=expert_only`` (the regime
without perturbations, ``off``). Shared starts are cached under ``--results`` (a rerun
only prints). One seed is one sample: it says which variant to measure over seeds, no more.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from sdagger_cli.config.load import load_config
from sdagger_cli.labels import SAFE, scaled_l2
from sdagger_cli.learning.evaluate import detector_metrics, torch_threads
from sdagger_cli.runs.loop import with_seed
from sdagger_cli.runs.shared import shared_start

SETTINGS = {
    "default": [],
    "a_wheel": ["model.wheel_angle_input=true"],
    "b_body": ["expert.heading_feedback=body"],
    "default_noise0": ["data.steering_noise=0"],
    "a_wheel_noise0": ["model.wheel_angle_input=true", "data.steering_noise=0"],
    "b_body_noise0": ["expert.heading_feedback=body", "data.steering_noise=0"],
    "off": ["data=expert_only"],
    "a_wheel_off": ["model.wheel_angle_input=true", "data=expert_only"],
    "b_body_off": ["expert.heading_feedback=body", "data=expert_only"],
}


def measure(name: str, preset: str, seed: int, results: Path) -> dict:
    config = with_seed(load_config([f"experiment={preset}", *SETTINGS[name]], algo="bc"), seed)
    start = time.perf_counter()
    _, validation, pi0, _, evaluation = shared_start(config, seed, results, log=lambda _: None)
    out = pi0.predict(validation)
    unsafe = scaled_l2(out.actions, validation.actions, config.labels) > config.labels.tau_safe
    l2 = scaled_l2(out.actions, validation.actions, config.labels)
    detector = evaluation["detector"]
    return {
        "setting": name,
        "overrides": " ".join(SETTINGS[name]) or "-",
        "val_l2": float(l2.mean()),
        "val_unsafe": float(unsafe.mean()),
        "val_auroc": detector_metrics(1.0 - out.class_probs[:, SAFE], unsafe)["auroc"],
        "drive_l2": evaluation["mean_l2"],
        "drive_unsafe": evaluation["unsafe_share"],
        "drive_auroc": detector["auroc"],
        "drive_recall": detector["recall"],
        "offroad_per_km": evaluation["offroad_per_km"],
        "wall_s": time.perf_counter() - start,
    }


def fmt(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--results", type=Path, default=Path("/tmp/observable_label"))
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--json", type=Path, help="also write the rows here, one JSON per line")
    args = parser.parse_args()
    names = args.settings.split(",")
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        sys.exit(f"measure_observable_label: error: unknown setting {unknown[0]!r} "
                 f"(one of {', '.join(SETTINGS)})")
    columns = ("val_l2", "val_unsafe", "val_auroc", "drive_l2", "drive_unsafe", "drive_auroc",
               "drive_recall", "offroad_per_km")
    print(f"preset {args.preset}, seed {args.seed} (pi_0 on the train track)")
    print("| setting | overrides | " + " | ".join(columns) + " |")
    print("|---|---|" + "---|" * len(columns))
    for name in names:
        row = measure(name, args.preset, args.seed, args.results)
        print(f"| {row['setting']} | {row['overrides']} | "
              + " | ".join(fmt(row[c]) for c in columns) + " |", flush=True)
        if args.json:
            with args.json.open("a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    with torch_threads(load_config([]).train.threads):  # as runs pin it (train.threads: 1)
        main()
