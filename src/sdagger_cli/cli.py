"""The ``sdagger`` command line: a thin Typer layer over the core modules.

Hydra overrides go as trailing arguments, e.g. ``sdagger drive --track test2 expert.v_cruise=12``.
Bad input of any kind prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.errors import RunFailed, UserInputError, escaped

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


Overrides = Annotated[
    list[str] | None, typer.Argument(help="Hydra overrides, key=value (e.g. expert.v_cruise=12).")
]


def _config(overrides: list[str] | None):
    from sdagger_cli.api import load_config

    return load_config(overrides or [])


def _creatable(folder: Path, option: str, given: Path, what: str) -> None:
    """``folder``'s nearest existing ancestor is a writable directory, so ``folder`` (and the
    ones above it) can be created later, once everything else has been checked: a probe file
    is created there and removed at once (permissions alone do not tell: root may write
    anywhere but /sys or a read-only mount). Errors name ``option`` and the path as
    ``given``."""
    import tempfile

    existing = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if existing is None:
        return
    if not existing.is_dir():
        raise UserInputError(f"{option} {escaped(given)}: {escaped(existing)} is a file, not a "
                             "directory")
    problem = None if os.access(existing, os.W_OK | os.X_OK) else "not writable"
    if problem is None:
        try:
            with tempfile.TemporaryFile(dir=existing, prefix=".sdagger-probe-"):
                pass
        except OSError as error:
            problem = f"not writable: {error.strerror or error}"
    if problem is not None:
        raise UserInputError(f"{option} {escaped(given)}: cannot write {what} there "
                             f"({escaped(existing)} is {problem})")


def _output_path(path: Path, suffixes: tuple[str, ...], option: str) -> Path:
    """Check an output path up front: right suffix, not a directory, its folder creatable and
    writable. Nothing is created here: the writer makes the folder when it writes."""
    if path.suffix.lower() not in suffixes:
        raise UserInputError(f"{option} {escaped(path)}: expected a file ending in "
                             f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise UserInputError(f"{option} {escaped(path)}: is a directory")
    _creatable(path.parent, option, path, "a file")
    return path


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


def _check_policy(name: str) -> None:
    if name != "expert" and not Path(name).exists():
        raise UserInputError(
            f"--policy {name}: no such file or folder; give 'expert', a checkpoint (.pt) or a "
            "run's iter_*/best folder"
        )


def _load_learner(path: Path, config):
    from sdagger_cli.api import load_policy

    return load_policy(path, config)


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
    from sdagger_cli.sim.track_file import shipped_track_names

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
        print(_json(rows, "tracks list"))
        return
    wide = max(len("track"), *(len(r["name"]) for r in rows))
    print(f"{'track':<{wide}} {'length':>8} {'width':>6} {'left':>7} {'right':>7} "
          f"{'straight':>9} {'min R':>6}")
    for r in rows:
        print(
            f"{r['name']:<{wide}} {r['length_m']:>7.0f}m {r['width_m']:>5.1f}m "
            f"{r['left_m']:>6.0f}m {r['right_m']:>6.0f}m {r['straight_m']:>8.0f}m "
            f"{r['min_radius_m'] or 0:>5.0f}m"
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
    from sdagger_cli.tools.drive import drive as run_drive

    _check_policy(policy)
    if video is not None:
        video = _output_path(video, (".mp4",), "--video")
    env = _make_env(track, overrides)
    driver = _policy(policy, env)  # a checkpoint is loaded and checked before driving starts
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


def _results_base(results: Path | None) -> Path:
    """The --results folder, checked but not created: an existing folder, or one that can be
    made (no file in the way, a writable ancestor). Call :func:`_make_results` once every
    other check has passed."""
    base = Path("results") if results is None else results
    if base.exists() and not base.is_dir():
        raise UserInputError(f"--results {base}: is a file, not a directory")
    _creatable(base, "--results", base, "results")
    return base


def _make_results(base: Path) -> Path:
    """Create the --results folder (and its parents), now that everything else is checked."""
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserInputError(
            f"--results {base}: cannot be created ({error.strerror or error})"
        ) from None
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserInputError(f"--results {base}: not writable")
    return base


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

    from sdagger_cli.api import evaluate as evaluate_policy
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
        result = evaluate_policy(learner, track, config, samples, seed)
    keys = ("mean_l2", "unsafe_share", "detector", "per_class", "offroad_per_km",
            "mean_abs_lateral_m", "distance_m")
    line = _json({k: result[k] for k in keys}, f"--checkpoint {escaped(checkpoint)}",
                 UserInputError)  # a non-finite result is refused, printed or not
    if as_json:
        print(line)
        return
    print(f"{escaped(result['track'])}: mean l2 {result['mean_l2']:.4f} over "
          f"{result['samples']} samples, "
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
    seed: Annotated[int, _seed_option()] = 0,
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an unfinished run.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Delete an existing run first.")] = False,
    overrides: Overrides = None,
) -> None:
    """One algorithm, one seed: D0, pi_0, N aggregation iterations, the best pi_i on the tests."""
    from sdagger_cli.api import load_config, run_experiment
    from sdagger_cli.runs.loop import preflight
    from sdagger_cli.runs.rundir import RunDir

    config = load_config(overrides or [], _algorithm_name(algo))
    algorithm = preflight(config)
    base = _results_base(results)
    out = base / config.experiment
    RunDir.of(out, algorithm.name, seed).check(resume, force)
    _make_results(base)
    summary = run_experiment(algo, seed, overrides or [], base, resume, force, config=config)
    run_dir = RunDir.of(out, summary["algo"], seed).path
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
    executor: Annotated[str, typer.Option("--executor", help="local or ray.")] = "local",
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address.")]
    = None,
    workers: Annotated[int, typer.Option("--workers", min=1, max=MAX_WORKERS)] = 2,
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    overrides: Overrides = None,
) -> None:
    """Run the grid of algorithms x seeds as independent jobs; finished jobs are skipped."""
    from sdagger_cli.api import plan_grid

    names = [a.strip() for a in algos.split(",") if a.strip()]
    grid = plan_grid(None if names == [ALL_ALGOS] else names, seeds, overrides or [],
                     results or Path("results"), executor, workers)
    _make_results(_results_base(results))  # last: no other mistake hides behind it
    grid.run(address)
    print(f"results: {escaped(grid.folder)}  (next: sdagger report {escaped(grid.folder)})")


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

    _creatable(report_dir(directory), "report", directory, "the report")  # before any figure
    result = write_report(directory, found=found, tables_only=tables_only)
    print(f"report: {result.report_dir}  ({len(result.written)} files)")
    for item in result.skipped:
        print(f"  skipped {item}")
    if result.not_redrawn:
        print(f"  not redrawn (--tables-only): {', '.join(result.not_redrawn)}")
    for warning in result.warnings:
        print(warning)
    if result.not_run:
        print(f"note: fewer seeds for some algorithms, not run: {', '.join(result.not_run)}")
    for doc, folder in folders.items():
        for kind, changed in update_doc(doc, folder, found[0], result.tables).items():
            print(f"doc: {doc}, {kind} block of {folder} "
                  f"{'rewritten' if changed else 'unchanged'}")
    if not result.complete:
        raise UserInputError(result.missing_line())


@app.command()
def demo(
    results: Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
    = None,
    workers: Annotated[int, typer.Option("--workers", min=1, max=MAX_WORKERS)] = 2,
    overrides: Overrides = None,
) -> None:
    """The main job: the paper's five algorithms on the demo preset, the report, track maps
    and videos."""
    from sdagger_cli.tools.demo import plan_demo, run_demo

    demo_plan = plan_demo(results or Path("results"), workers, overrides or [])
    _make_results(_results_base(results))  # last: no other mistake hides behind it
    run_demo(demo_plan)


def _json(payload, where: str, error: type[Exception] = RunFailed) -> str:
    """One line of standard JSON (no NaN or Infinity): io.strict_json."""
    from sdagger_cli.io import strict_json

    return strict_json(payload, where, error)


def _type_name(annotation) -> str:
    """A parameter's type in words: integer, number, text, path, flag; '...' for a list."""
    import typing

    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) is list:
        return _type_name(args[0]) + ", repeatable"
    if args and typing.get_origin(annotation) is not None:  # X | None
        return _type_name(args[0])
    return {int: "integer", float: "number", str: "text", bool: "flag", Path: "path"}.get(
        annotation, getattr(annotation, "__name__", str(annotation)))


def cli_reference() -> str:
    """docs/cli.md: every command, argument and option, read from this module's Typer
    commands (their docstrings, annotations and defaults), so the page cannot drift from the
    CLI (tests/test_cli_reference.py compares the committed file)."""
    import inspect
    import typing

    out = ["# Command reference", "",
           "Generated from the command line itself by `sdagger cli-reference > docs/cli.md`; "
           "do not edit by hand. Trailing `key=value` arguments are Hydra overrides of the "
           "config (see [protocol.md](protocol.md) and `conf/`). Every command also takes "
           "`--help`.", ""]

    def cell(text) -> str:
        return " ".join(str(text).split()).replace("|", "\\|")

    def describe(typer_app: typer.Typer, path: str) -> None:
        for info in typer_app.registered_commands:
            if info.hidden:
                continue
            name = info.name or info.callback.__name__.replace("_", "-")
            hints = typing.get_type_hints(info.callback, include_extras=True)
            rows, needed, arguments = [], [], []
            for param in inspect.signature(info.callback).parameters.values():
                hint = hints[param.name]
                kind, meta = typing.get_args(hint)[0], typing.get_args(hint)[1]
                default = param.default
                required = default is inspect.Parameter.empty
                what = _type_name(kind)
                if getattr(meta, "min", None) is not None:
                    what += f" >= {meta.min}"
                if isinstance(meta, typer.models.ArgumentInfo):
                    many = "repeatable" in what
                    what = what.replace(", repeatable", "")
                    label = param.name.upper() + ("..." if many else "")
                    arguments.append(label if required else f"[{label}]")
                    label = f"`{label}`"
                else:
                    decls = [d for d in (meta.default, *(meta.param_decls or ()))
                             if isinstance(d, str) and d.startswith("-")]
                    decls = decls or [f"--{param.name.replace('_', '-')}"]
                    label = ", ".join(f"`{d}`" for d in decls)
                    if required:
                        needed.append(f"{decls[0]} {what.split()[0].upper()}")
                shown = ("" if required or default is None or default is False else
                         f"`{default.value if hasattr(default, 'value') else default}`")
                rows.append(f"| {label} | {cell(what)}{' (required)' if required else ''} | "
                            f"{shown} | {cell(meta.help or '')} |")
            usage = " ".join([f"{path} {name}", *needed, "[OPTIONS]", *arguments])
            doc = inspect.getdoc(info.callback) or ""
            out.extend([f"## `{path} {name}`", "", cell(doc), "", "```", usage, "```", ""])
            if rows:
                out.extend(["| argument or option | type | default | what |",
                            "|---|---|---|---|", *rows, ""])
        for group in typer_app.registered_groups:
            describe(group.typer_instance, f"{path} {group.name}")

    describe(app, "sdagger")
    return "\n".join(out).rstrip("\n") + "\n"


@app.command("cli-reference", hidden=True)
def cli_reference_command() -> None:
    """Print docs/cli.md (the command reference) on stdout."""
    print(cli_reference(), end="")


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
        code = app(standalone_mode=False)
    except typer.TyperException as error:  # Click's usage errors: bad options and arguments
        if type(error).__name__ == "NoArgsIsHelpError":
            sys.exit(2)  # no arguments: Typer printed the help
        print(f"sdagger: error: {escaped(_usage_line(error))}", file=sys.stderr)
        sys.exit(error.exit_code)
    except typer.Abort:
        print("sdagger: error: aborted", file=sys.stderr)
        sys.exit(1)
    except UserInputError as error:
        print(f"sdagger: error: {escaped(error)}", file=sys.stderr)
        sys.exit(UserInputError.exit_code)
    except RunFailed as error:
        print(f"sdagger: error: {escaped(error)}", file=sys.stderr)
        sys.exit(error.exit_code)  # 1; 128 + signal for a stopped compare
    except OSError as error:
        where = f"{error.filename}: " if error.filename else ""
        print(f"sdagger: error: {escaped(where)}{escaped(error.strerror or error)}",
              file=sys.stderr)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)
