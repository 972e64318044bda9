"""``sdagger eval``: one policy's closed-loop evaluation on one track, printed as a summary or
as one JSON line."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.cli.options import AsJson, Overrides, Seed, config_of, json_line, not_with
from sdagger_cli.errors import UserInputError, escaped

MAX_SAMPLES = 10_000_000
"""eval --samples: the bound of eval.samples."""

EVAL_JSON_KEYS = ("mean_l2", "unsafe_share", "detector", "per_class", "offroad_per_km",
                  "mean_abs_lateral_m", "distance_m")
"""What eval --json prints of the evaluation."""


def evaluate(
    checkpoint: Annotated[Path, typer.Option(
        "--checkpoint", help="A policy .pt or a run's iter_*/ or best/ folder.")],
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    samples: Annotated[int | None, typer.Option("--samples", min=1, max=MAX_SAMPLES)] = None,
    seed: Seed = 0,
    as_json: AsJson = False,
    overrides: Overrides = None,
) -> None:
    """Closed-loop evaluation: the policy drives alone; the expert labels but never acts."""
    import numpy as np

    from sdagger_cli.api import load_policy
    from sdagger_cli.learning.evaluate import evaluate_closed_loop
    from sdagger_cli.sim.env import load_track_for

    if not checkpoint.exists():
        raise UserInputError(f"--checkpoint {escaped(checkpoint)}: no such file or folder")
    if samples is not None:
        not_with(overrides, "eval.samples", "--samples sets eval.samples")
    config = config_of(overrides)
    if samples is not None and samples < config.eval.cars:
        raise UserInputError(f"--samples {samples} is below eval.cars ({config.eval.cars}): "
                             "a car would drive no step")
    load_track_for(track, config.vehicle)
    learner = load_policy(checkpoint, config)
    # Absurd weights give non-finite numbers: refused below, not warned about.
    with np.errstate(all="ignore"):
        result = evaluate_closed_loop(learner, config, np.random.default_rng(seed), track,
                                      samples)

    # The evaluation as read by this command, in one place: the JSON line (a non-finite
    # result is refused, printed or not), then the summary lines.
    figures = result.to_dict()
    line = json_line({key: figures[key] for key in EVAL_JSON_KEYS},
                     f"--checkpoint {escaped(checkpoint)}", UserInputError)
    if as_json:
        print(line)
        return
    print(f"{escaped(result.track)}: mean l2 {result.mean_l2:.4f} over "
          f"{result.samples} samples, "
          f"{result.distance_m:.0f} m, {result.offroad_events} off-road "
          f"({result.offroad_per_km or 0:.2f}/km), mean |lateral| "
          f"{result.mean_abs_lateral_m:.3f} m")
    detector = {k: "-" if v is None else f"{v:.3f}" for k, v in figures["detector"].items()}
    print(f"  unsafe on {100 * result.unsafe_share:.1f}% of the states; unsafe detector "
          f"AUROC {detector['auroc']}, precision {detector['precision']} and recall "
          f"{detector['recall']} at P(unsafe) > 0.5")
    print("  mean l2 per maneuver class (safe and unsafe samples), and over the safe states:")
    for name, row in result.per_class.items():
        mean = "-" if row["mean_l2"] is None else f"{row['mean_l2']:.4f}"
        print(f"  {name:<5} mean l2 {mean:>8}  n={row['count']}")
