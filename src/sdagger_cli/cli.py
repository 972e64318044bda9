"""The ``sdagger`` command line: a thin Typer layer over the core modules.

Hydra overrides go as trailing arguments, e.g. ``sdagger drive --track test2 expert.v_cruise=12``.
Bad input of any kind prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.errors import UserInputError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Interactive imitation learning for self-driving: DAgger, SafeDAgger, "
    "EnsembleDAgger and Selective SafeDAgger on highway-env tracks.",
)
tracks_app = typer.Typer(no_args_is_help=True, help="List and show the tracks.")
app.add_typer(tracks_app, name="tracks")

Overrides = Annotated[
    list[str] | None, typer.Argument(help="Hydra overrides, key=value (e.g. expert.v_cruise=12).")
]


def _config(overrides: list[str] | None):
    from sdagger_cli.config.load import load_config

    return load_config(overrides or [])


def _output_path(path: Path, suffixes: tuple[str, ...], option: str) -> Path:
    """Check an output path up front: right suffix, not a directory, parent creatable."""
    if path.suffix.lower() not in suffixes:
        raise UserInputError(f"{option} {path}: expected a file ending in {' or '.join(suffixes)}")
    if path.is_dir():
        raise UserInputError(f"{option} {path}: is a directory")
    parent = path.parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise UserInputError(f"{option} {path}: {existing} is a file, not a directory")
    parent.mkdir(parents=True, exist_ok=True)
    return path


def _make_env(track: str, overrides: list[str] | None, cameras: list[str] | None = None):
    from sdagger_cli.sim.env import TrackEnv

    config = _config(overrides)
    if cameras is not None:
        config.env.cameras = cameras
    return TrackEnv(track=track, config=config)


def _check_policy(name: str) -> None:
    if name != "expert" and not Path(name).exists():
        raise UserInputError(
            f"--policy {name}: give 'expert', a checkpoint (.pt) or a run's iter_*/best folder"
        )


def _load_learner(path: Path, config):
    from sdagger_cli.learning.checkpoint import load_learner

    return load_learner(path, config)


def _policy(name: str, env):
    from sdagger_cli.tools.drive import ExpertPolicy, LearnedDriver

    _check_policy(name)
    if name == "expert":
        return ExpertPolicy(env)
    return LearnedDriver(_load_learner(Path(name), env.cfg))


@tracks_app.command("list")
def tracks_list(as_json: Annotated[bool, typer.Option("--json")] = False) -> None:
    """The shipped tracks with their length and turn mix."""
    from sdagger_cli.sim.env import load_track_for
    from sdagger_cli.sim.track import shipped_track_names

    vehicle = _config([]).vehicle
    rows = []
    for name in shipped_track_names():
        track = load_track_for(name, vehicle)
        mix = track.turn_mix()
        arcs = [p for p in track.pieces if p.is_arc]
        rows.append({
            "name": name, "length_m": round(track.length, 1), "width_m": track.width,
            "left_m": round(mix["left_m"], 1), "right_m": round(mix["right_m"], 1),
            "straight_m": round(mix["straight_m"], 1),
            "min_radius_m": round(min(p.radius for p in arcs), 1) if arcs else None,
        })
    if as_json:
        print(json.dumps(rows))
        return
    header = f"{'track':<8} {'length':>8} {'left':>7} {'right':>7} {'straight':>9} {'min R':>6}"
    print(header)
    for r in rows:
        print(
            f"{r['name']:<8} {r['length_m']:>7.0f}m {r['left_m']:>6.0f}m {r['right_m']:>6.0f}m "
            f"{r['straight_m']:>8.0f}m {r['min_radius_m'] or 0:>5.0f}m"
        )


@tracks_app.command("show")
def tracks_show(
    track: Annotated[str, typer.Argument(help="A shipped track name or a track YAML path.")],
    out: Annotated[Path, typer.Option("--out", help="Output image (.png or .pdf).")],
    overrides: Overrides = None,
) -> None:
    """A top-down map coloured by maneuver class (the road's), with a camera strip."""
    from sdagger_cli.tools.viz import save_track_figure

    out = _output_path(out, (".png", ".pdf"), "--out")
    env = _make_env(track, overrides, cameras=[])
    counts = save_track_figure(env, out)
    print(f"wrote {out}  (expert lap samples per class: {counts})")


@app.command()
def drive(
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    policy: Annotated[str, typer.Option("--policy", help="'expert' or a checkpoint path.")] = (
        "expert"
    ),
    seconds: Annotated[float, typer.Option("--seconds", min=0.1)] = 60.0,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    video: Annotated[Path | None, typer.Option("--video", help="Write an .mp4.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    overrides: Overrides = None,
) -> None:
    """Drive a track and report distance, laps, off-road events and mean |lateral offset|."""
    from sdagger_cli.tools.drive import drive as run_drive

    _check_policy(policy)
    if video is not None:
        video = _output_path(video, (".mp4",), "--video")
    env = _make_env(track, overrides)
    driver = _policy(policy, env)
    summary = run_drive(env, driver, seconds, seed=seed, video_path=video, progress=not as_json)
    result = summary.to_dict()
    if as_json:
        print(json.dumps({k: result[k] for k in
                          ("distance_m", "laps", "offroad_events", "mean_abs_lateral_m")}))
        return
    print(
        f"{env.track.name}: {summary.distance_m:.0f} m in {summary.seconds:.0f} s, "
        f"{summary.laps} laps, {summary.offroad_events} off-road events, "
        f"mean |lateral| {summary.mean_abs_lateral_m:.3f} m"
    )
    if video is not None:
        print(f"video: {video}")


@app.command()
def bench(
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    seconds: Annotated[float, typer.Option("--seconds", min=0.2)] = 3.0,
    overrides: Overrides = None,
) -> None:
    """Measure env, camera and training speed, with highway-env's racetrack-v0 as baseline."""
    from sdagger_cli.tools.bench import run_bench
    from sdagger_cli.tools.learning_bench import bench_learning

    config = _config(overrides)
    result = run_bench(config, seconds=seconds)
    result.update(bench_learning(config))
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        print(f"{key:>36}: {value}")


def _results_base(results: Path | None) -> Path:
    if results is None:
        return Path("results")
    if not results.is_dir():
        raise UserInputError(f"--results {results}: no such directory (create it first)")
    return results


@app.command("eval")
def evaluate(
    checkpoint: Annotated[Path, typer.Option("--checkpoint", help="A policy .pt or a run's "
                                             "iter_*/ or best/ folder.")],
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    samples: Annotated[int | None, typer.Option("--samples", min=1)] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    overrides: Overrides = None,
) -> None:
    """Closed-loop evaluation: the policy drives alone; the expert labels but never acts."""
    import numpy as np

    from sdagger_cli.learning.evaluate import evaluate_closed_loop
    from sdagger_cli.sim.track import resolve_track_path

    if not checkpoint.exists():
        raise UserInputError(f"--checkpoint {checkpoint}: no such file or folder")
    config = _config(overrides)
    resolve_track_path(track)
    learner = _load_learner(checkpoint, config)
    result = evaluate_closed_loop(learner, config, np.random.default_rng(seed), track, samples)
    if as_json:
        keys = ("mean_l2", "unsafe_share", "detector", "per_class", "offroad_per_km",
                "mean_abs_lateral_m", "distance_m")
        print(json.dumps({k: result[k] for k in keys}))
        return
    print(f"{result['track']}: mean l2 {result['mean_l2']:.4f} over {result['samples']} samples, "
          f"{result['distance_m']:.0f} m, {result['offroad_events']} off-road "
          f"({result['offroad_per_km'] or 0:.2f}/km), mean |lateral| "
          f"{result['mean_abs_lateral_m']:.3f} m")
    detector = {k: "-" if v is None else f"{v:.3f}" for k, v in result["detector"].items()}
    print(f"  unsafe on {100 * result['unsafe_share']:.1f}% of the states; unsafe detector "
          f"AUROC {detector['auroc']}, precision {detector['precision']} and recall "
          f"{detector['recall']} at P(unsafe) > 0.5")
    print("  mean l2 per maneuver class (safe and unsafe samples), and over the safe states:")
    for name, row in result["per_class"].items():
        mean = "-" if row["mean_l2"] is None else f"{row['mean_l2']:.4f}"
        print(f"  {name:<5} mean l2 {mean:>8}  n={row['count']}")


@app.command()
def run(
    algo: Annotated[str, typer.Option("--algo", help="Algorithm name (see `sdagger algos`).")],
    seed: Annotated[int, typer.Option("--seed")] = 0,
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an unfinished run.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Delete an existing run first.")] = False,
    overrides: Overrides = None,
) -> None:
    """One algorithm, one seed: D0, pi_0, N aggregation iterations, the best pi_i on the tests."""
    from sdagger_cli.config.load import load_config
    from sdagger_cli.runs.loop import run_experiment
    from sdagger_cli.runs.rundir import RunDir

    base = _results_base(results)
    config = load_config(overrides or [], algo=_algorithm_name(algo))
    out = base / config.experiment
    summary = run_experiment(config, seed, out, resume=resume, force=force)
    run_dir = RunDir.of(out, summary["algo"], seed).path
    tests = ", ".join(f"{k} {v:.4f}" for k, v in summary["test_mean_l2"].items())
    print(f"{summary['algo']} seed {seed}: {summary['queries_total']} queries, best iteration "
          f"{summary['best_iteration']}, test mean l2: {tests}  ({summary['wall_s']:.0f} s)")
    print(f"run directory: {run_dir}")


def _algorithm_name(name: str) -> str:
    from sdagger_cli.algorithms import get_algorithm

    get_algorithm(name)
    return name


@app.command()
def algos() -> None:
    """The registered algorithms."""
    from sdagger_cli.algorithms import available, get_algorithm

    for name in available():
        module = sys.modules[get_algorithm(name).__module__]
        print(f"{name:<15} {(module.__doc__ or '').strip().splitlines()[0]}")


DEFAULT_ALGOS = "selective,safedagger,ensembledagger,dagger,bc"


@app.command()
def compare(
    algos: Annotated[str, typer.Option("--algos", help="Comma-separated algorithm names.")]
    = DEFAULT_ALGOS,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Seeds 0..N-1.")] = 1,
    executor: Annotated[str, typer.Option("--executor", help="local or ray.")] = "local",
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address.")]
    = None,
    workers: Annotated[int, typer.Option("--workers", min=1)] = 2,
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    overrides: Overrides = None,
) -> None:
    """Run the grid of algorithms x seeds as independent jobs; finished jobs are skipped."""
    from sdagger_cli.runs.grid import compare as run_compare

    base = _results_base(results)
    names = [_algorithm_name(a.strip()) for a in algos.split(",") if a.strip()]
    if not names:
        raise UserInputError("--algos: give at least one algorithm")
    experiment = _config(overrides).experiment
    run_compare(names, seeds, overrides or [], base / experiment, executor, address, workers)
    print(f"results: {base / experiment}  (next: sdagger report {base / experiment})")


@app.command()
def report(
    directory: Annotated[Path, typer.Argument(help="An experiment folder, e.g. results/smoke.")]
    = Path("results/default"),
) -> None:
    """Regenerate the paper's tables and figures from the files of a results folder."""
    from sdagger_cli.report.build import write_report

    result = write_report(directory)
    print(f"report: {result.report_dir}  ({len(result.written)} files)")
    for item in result.skipped:
        print(f"  skipped {item}")
    for warning in result.warnings:
        print(warning)
    if not result.complete:
        raise UserInputError(result.missing_line())


@app.command()
def demo(
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    workers: Annotated[int, typer.Option("--workers", min=1)] = 2,
    overrides: Overrides = None,
) -> None:
    """The main job: every algorithm on the demo preset, the report, track maps and videos."""
    from sdagger_cli.tools.demo import run_demo

    run_demo(_results_base(results), workers, overrides or [])


def main() -> None:
    """Entry point: one line and exit code 2 for any bad input, never a traceback."""
    try:
        app()
    except UserInputError as error:
        print(f"sdagger: error: {error}", file=sys.stderr)
        sys.exit(UserInputError.exit_code)
    except OSError as error:
        print(f"sdagger: error: {error.strerror or error}: {error.filename or ''}".rstrip(": "),
              file=sys.stderr)
        sys.exit(2)
