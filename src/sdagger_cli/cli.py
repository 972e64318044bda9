"""The ``sdagger`` command line: a thin Typer layer over the core modules.

Hydra overrides go as trailing arguments, e.g. ``sdagger drive --track test2 expert.v_cruise=12``.
Bad input of any kind prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.environment import check_environment
from sdagger_cli.errors import RunFailed, UserInputError, escaped, os_error_line
from sdagger_cli.outputs import creatable, make_results, output_path, results_base

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Interactive imitation learning for self-driving on highway-env tracks: Selective "
    "SafeDAgger and every algorithm it is compared with (`sdagger algos` lists them, from "
    "the registry).",
)
tracks_app = typer.Typer(no_args_is_help=True, help="List and show the tracks.")
app.add_typer(tracks_app, name="tracks")

MAX_DRIVE_SECONDS = 86400.0
"""drive --seconds: at most a day of simulated driving (864,000 steps at 10 Hz)."""
MAX_BENCH_SECONDS = 600.0
"""bench --seconds: each of its three timed parts measures at most 10 minutes."""
MAX_SAMPLES = 10_000_000
"""eval --samples: the bound of eval.samples."""
MAX_SEEDS = 1000
"""compare --seeds."""
MAX_WORKERS = 256
"""compare and demo --workers."""


def _finite(value: float | None) -> float | None:
    """A float option's callback: NaN passes Click's range check, so refuse it here."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, got {value}")
    return value


def _seed_option():
    from sdagger_cli.config.schema import MAX_SEED

    return typer.Option("--seed", min=0, max=MAX_SEED)


Executor = Annotated[str, typer.Option("--executor", help="local or ray.")]
Address = Annotated[str | None, typer.Option("--address", help="Ray cluster address.")]
Workers = Annotated[int, typer.Option("--workers", min=1, max=MAX_WORKERS)]
Results = Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
PlanOnly = Annotated[bool, typer.Option(
    "--plan", help="List the jobs and which are finished; run nothing, write nothing.")]
Overrides = Annotated[
    list[str] | None, typer.Argument(help="Hydra overrides, key=value (e.g. expert.v_cruise=12).")
]


def _config(overrides: list[str] | None):
    from sdagger_cli.api import load_config

    return load_config(overrides or [])


def _not_with(overrides: list[str] | None, key: str, why: str) -> None:
    """Refuse an override of ``key`` where the command sets or ignores it (``why``): it
    would be silently overwritten."""
    for item in overrides or []:
        if item.split("=", 1)[0].lstrip("+~") == key:
            raise UserInputError(f"override {item!r}: {why}; drop the override")


def _make_env(track: str, overrides: list[str] | None, cameras: list[str] | None = None):
    from sdagger_cli.api import make_env
    from sdagger_cli.sim.camera import texture_shape
    from sdagger_cli.sim.env import load_track_for

    config = _config(overrides)
    if cameras is not None:
        config.env.cameras = cameras
    texture_shape(load_track_for(track, config.vehicle), config.camera.texture_resolution_m)
    return make_env(track, config)


def _load_learner(path: Path, config):
    from sdagger_cli.api import load_policy

    return load_policy(path, config)


@tracks_app.command("list")
def tracks_list(as_json: Annotated[bool, typer.Option("--json")] = False) -> None:
    """The shipped tracks with their length and turn mix."""
    from sdagger_cli.tools.tracks import track_rows, track_table

    rows = track_rows(_config([]).vehicle)
    if as_json:
        print(_json(rows, "tracks list"))
        return
    for line in track_table(rows):
        print(line)


@tracks_app.command("show")
def tracks_show(
    track: Annotated[str, typer.Argument(help="A shipped track name or a track YAML path.")],
    out: Annotated[Path, typer.Option("--out", help="Output image (.png or .pdf).")],
    overrides: Overrides = None,
) -> None:
    """A top-down map coloured by maneuver class (the road's), with a camera strip."""
    from sdagger_cli.tools.viz import save_track_figure

    out = output_path(out, (".png", ".pdf"), "--out")
    _not_with(overrides, "env.cameras", "tracks show renders no observation")
    env = _make_env(track, overrides, cameras=[])
    counts = save_track_figure(env, out)
    print(f"wrote {escaped(out)}  (expert lap samples per class: {counts})")


@app.command()
def drive(
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    policy: Annotated[str, typer.Option("--policy", help="'expert' or a checkpoint path.")] = (
        "expert"
    ),
    seconds: Annotated[float, typer.Option("--seconds", min=0.1, max=MAX_DRIVE_SECONDS,
                                           callback=_finite)] = 60.0,
    seed: Annotated[int, _seed_option()] = 0,
    video: Annotated[Path | None, typer.Option("--video", help="Write an .mp4.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    overrides: Overrides = None,
) -> None:
    """Drive a track and report distance, laps, off-road events and mean |lateral offset|."""
    from sdagger_cli.tools.drive import check_policy_name, driver_for
    from sdagger_cli.tools.drive import drive as run_drive

    check_policy_name(policy)
    if video is not None:
        video = output_path(video, (".mp4",), "--video")
    env = _make_env(track, overrides)
    driver = driver_for(policy, env)  # a checkpoint is loaded and checked before driving starts
    summary = run_drive(env, driver, seconds, seed=seed, video_path=video, progress=not as_json)
    result = summary.to_dict()
    if as_json:
        print(_json({k: result[k] for k in
                     ("distance_m", "laps", "offroad_events", "mean_abs_lateral_m")}, "drive"))
        return
    print(
        f"{escaped(env.track.name)}: {summary.distance_m:.0f} m in {summary.seconds:.0f} s, "
        f"{summary.laps} laps, {summary.offroad_events} off-road events, "
        f"mean |lateral| {summary.mean_abs_lateral_m:.3f} m"
    )
    if video is not None:
        print(f"video: {escaped(video)}")


@app.command()
def bench(
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    seconds: Annotated[float, typer.Option("--seconds", min=0.2, max=MAX_BENCH_SECONDS,
                                           callback=_finite)] = 3.0,
    overrides: Overrides = None,
) -> None:
    """Measure env, camera and training speed, with highway-env's racetrack-v0 as baseline."""
    from sdagger_cli.runs.loop import check_derived
    from sdagger_cli.tools.bench import run_bench
    from sdagger_cli.tools.learning_bench import bench_learning

    config = _config(overrides)
    check_derived(config, ["train"])  # the device, the network, the texture: before timing
    result = run_bench(config, seconds=seconds)
    result.update(bench_learning(config))
    if as_json:
        print(_json(result, "bench"))
        return
    for key, value in result.items():
        print(f"{key:>36}: {value}")


@app.command("eval")
def evaluate(
    checkpoint: Annotated[Path, typer.Option("--checkpoint", help="A policy .pt or a run's "
                                             "iter_*/ or best/ folder.")],
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    samples: Annotated[int | None, typer.Option("--samples", min=1, max=MAX_SAMPLES)] = None,
    seed: Annotated[int, _seed_option()] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")] = False,
    overrides: Overrides = None,
) -> None:
    """Closed-loop evaluation: the policy drives alone; the expert labels but never acts."""
    import numpy as np

    from sdagger_cli.learning.evaluate import evaluate_closed_loop
    from sdagger_cli.sim.env import load_track_for

    if not checkpoint.exists():
        raise UserInputError(f"--checkpoint {escaped(checkpoint)}: no such file or folder")
    if samples is not None:
        _not_with(overrides, "eval.samples", "--samples sets eval.samples")
    config = _config(overrides)
    if samples is not None and samples < config.eval.cars:
        raise UserInputError(f"--samples {samples} is below eval.cars ({config.eval.cars}): a "
                             "car would drive no step")
    load_track_for(track, config.vehicle)
    learner = _load_learner(checkpoint, config)
    with np.errstate(all="ignore"):  # absurd weights: refused below, not warned about
        result = evaluate_closed_loop(learner, config, np.random.default_rng(seed), track,
                                      samples)
    keys = ("mean_l2", "unsafe_share", "detector", "per_class", "offroad_per_km",
            "mean_abs_lateral_m", "distance_m")
    figures = result.to_dict()
    line = _json({k: figures[k] for k in keys}, f"--checkpoint {escaped(checkpoint)}",
                 UserInputError)  # a non-finite result is refused, printed or not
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


@app.command()
def run(
    algo: Annotated[str, typer.Option("--algo", help="Algorithm name (see `sdagger algos`).")],
    seed: Annotated[int, _seed_option()] = 0,
    results: Results = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an unfinished run.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Delete an existing run first.")] = False,
    overrides: Overrides = None,
) -> None:
    """One algorithm, one seed: D0, pi_0, N aggregation iterations, the best pi_i on the tests."""
    from sdagger_cli.api import load_config
    from sdagger_cli.runs.loop import Run

    config = load_config(overrides or [], _algorithm_name(algo))
    base = results_base(results)
    experiment = Run(config, seed, base / config.experiment, resume, force)  # checks, no write
    make_results(base)
    summary = experiment.execute()
    run_dir = experiment.dir.path
    tests = ", ".join(f"{k} {v:.4f}" for k, v in summary["test_mean_l2"].items())
    print(f"{summary['algo']} seed {seed}: {summary['queries_total']} queries, best iteration "
          f"{summary['best_iteration']}, test mean l2: {tests}  ({summary['wall_s']:.0f} s)")
    print(f"run directory: {escaped(run_dir)}")


def _algorithm_name(name: str) -> str:
    from sdagger_cli.algorithms import get_algorithm

    get_algorithm(name)
    return name


@app.command()
def algos() -> None:
    """The registered algorithms, in the order tables list them."""
    from sdagger_cli.algorithms import available, get_algorithm

    for name in available():
        cls = get_algorithm(name)
        print(f"{name:<15} {cls.title:<21} {cls.cite}".rstrip())


ALL_ALGOS = "all"
"""compare's default: every registered algorithm (`sdagger algos`)."""


@app.command()
def compare(
    algos: Annotated[str, typer.Option(
        "--algos", help="Comma-separated algorithm names, or all (every one `sdagger algos` "
                        "lists).")] = ALL_ALGOS,
    seeds: Annotated[int, typer.Option("--seeds", min=1, max=MAX_SEEDS,
                                       help="Seeds 0..N-1.")] = 1,
    executor: Executor = "local",
    address: Address = None,
    workers: Workers = 2,
    results: Results = None,
    plan_only: PlanOnly = False,
    overrides: Overrides = None,
) -> None:
    """Run the grid of algorithms x seeds as independent jobs; finished jobs are skipped."""
    from sdagger_cli.api import plan_grid

    names = [a.strip() for a in algos.split(",") if a.strip()]
    grid = plan_grid(None if names == [ALL_ALGOS] else names, seeds, overrides or [],
                     results or Path("results"), executor, workers)
    if plan_only:
        print("\n".join(escaped(line) for line in grid.lines()))
        return
    make_results(results_base(results))  # last: no other mistake hides behind it
    grid.run(address)
    print(f"results: {escaped(grid.folder)}  (next: sdagger report {escaped(grid.folder)})")


@app.command()
def study(
    spec: Annotated[Path, typer.Argument(help="A study spec, e.g. studies/regime_v4.yaml.")],
    executor: Executor = "local",
    address: Address = None,
    workers: Workers = 2,
    results: Results = None,
    plan_only: PlanOnly = False,
) -> None:
    """Run a declared sweep (settings x algorithms x seeds) and write its table and figure."""
    from sdagger_cli.tools.study import plan, run

    planned = plan(spec, results or Path("results"), executor, workers)
    for line in planned.lines():
        print(escaped(line))
    if plan_only:
        return
    make_results(results_base(results))  # last: no other mistake hides behind it
    run(planned, address)


@app.command()
def report(
    directory: Annotated[Path, typer.Argument(help="An experiment folder, e.g. results/smoke.")]
    = Path("results/default"),
    docs: Annotated[list[Path] | None, typer.Option(
        "--doc", "--readme", help="Also rewrite this folder's generated blocks (between their "
        "marker lines) in this Markdown file, e.g. README.md or docs/results.md; repeatable.")]
    = None,
    tables_only: Annotated[bool, typer.Option(
        "--tables-only", help="Rewrite the tables (and --doc blocks) but draw no figure: each "
        "figure's files stay as they were. Seconds, where the figures of a study take a "
        "minute.")] = False,
    cost: Annotated[bool, typer.Option("--cost", help="Also write report/cost.md: minutes per "
                                       "seed and algorithm, and each log's host.")] = False,
    complete_seeds: Annotated[bool, typer.Option(
        "--complete-seeds", help="Report only the seeds every algorithm has finished (a study "
        "published seed by seed while later seeds run); the rest are named, not missing.")]
    = False,
) -> None:
    """Regenerate the paper's tables and figures from the files of a results folder."""
    from sdagger_cli.api import write_report
    from sdagger_cli.report.read import discover_runs

    found = discover_runs(directory)  # every run read and checked first: a damaged file is
    from sdagger_cli.report.readme import check_markers, readme_folder, update_doc

    folders = {doc: readme_folder(doc, directory) for doc in docs or []}
    for doc, folder in folders.items():  # one line, before any report output; so is a
        check_markers(doc, folder)  # document without its markers, or one not writable
    from sdagger_cli.runs.rundir import report_dir

    creatable(report_dir(directory), "report", directory, "the report")  # before any figure
    result = write_report(directory, found=found, tables_only=tables_only, cost=cost,
                          complete_seeds_only=complete_seeds)
    print("\n".join(result.lines()))
    for doc, folder in folders.items():
        for kind, changed in update_doc(doc, folder, result.reported, result.tables).items():
            print(f"doc: {doc}, {kind} block of {folder} "
                  f"{'rewritten' if changed else 'unchanged'}")
    if not result.complete:
        raise UserInputError(result.missing_line())


@app.command()
def demo(
    results: Results = None,
    workers: Workers = 2,
    overrides: Overrides = None,
) -> None:
    """The main job: the paper's five algorithms on the demo preset, the report, track maps
    and videos."""
    from sdagger_cli.tools.demo import plan_demo, run_demo

    demo_plan = plan_demo(results or Path("results"), workers, overrides or [])
    make_results(results_base(results))  # last: no other mistake hides behind it
    run_demo(demo_plan)


def _json(payload, where: str, error: type[Exception] = RunFailed) -> str:
    """One line of standard JSON (no NaN or Infinity): io.strict_json."""
    from sdagger_cli.io import strict_json

    return strict_json(payload, where, error)


@app.command("cli-reference", hidden=True)
def cli_reference_command() -> None:
    """Print docs/cli.md (the command reference) on stdout."""
    print(cli_reference(), end="")


def cli_reference() -> str:
    """docs/cli.md, generated from this module's commands (tools.cli_reference)."""
    from sdagger_cli.tools.cli_reference import reference

    return reference(app, "sdagger")


def _usage_line(error) -> str:
    """A command-line usage error (an unknown option, a bad value, a missing argument) as one
    line: the command, Click's message and where the help is."""
    message = " ".join(line.strip() for line in error.format_message().splitlines()
                       if line.strip())
    ctx = getattr(error, "ctx", None)
    if ctx is None:
        return message
    command = ctx.command_path.split(" ", 1)[1] if " " in ctx.command_path else ""
    hint = f" (see {ctx.command_path} --help)"
    return f"{command}: {message}{hint}" if command else f"{message}{hint}"


def main() -> None:
    """Entry point: one line and exit code 2 for any bad input, never a traceback."""
    try:
        check_environment()  # SDAGGER_KERNELS and the like, as an override is checked
        code = app(standalone_mode=False)
    except typer.TyperException as error:  # Click's usage errors: bad options and arguments
        if type(error).__name__ == "NoArgsIsHelpError":
            sys.exit(2)  # no arguments: Typer printed the help
        print(f"sdagger: error: {escaped(_usage_line(error))}", file=sys.stderr)
        sys.exit(error.exit_code)
    except typer.Abort:
        print("sdagger: error: aborted", file=sys.stderr)
        sys.exit(1)
    except (UserInputError, RunFailed) as error:
        print(f"sdagger: error: {escaped(error)}", file=sys.stderr)
        sys.exit(error.exit_code)  # 2; 1, or 128 + signal for a stopped compare
    except OSError as error:  # a full disk, a read-only folder: named (errors.os_error_line)
        print(f"sdagger: error: {escaped(os_error_line(error))}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)
