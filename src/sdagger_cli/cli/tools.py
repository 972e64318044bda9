"""The commands that look at the pieces before any experiment: the shipped tracks, one drive,
the speed of this machine and the registered algorithms."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.cli.options import (
    AsJson,
    Overrides,
    Seed,
    config_of,
    finite,
    json_line,
    not_with,
)
from sdagger_cli.errors import escaped
from sdagger_cli.outputs import output_path

MAX_DRIVE_SECONDS = 86400.0
"""drive --seconds: at most a day of simulated driving (864,000 steps at 10 Hz)."""
MAX_BENCH_SECONDS = 600.0
"""bench --seconds: each of its three timed parts measures at most 10 minutes."""


def _make_env(track: str, overrides: list[str] | None, cameras: list[str] | None = None):
    """The environment of ``track`` under the overrides; the track and its road texture are
    checked first, so that a bad track is one line, not a failure inside the simulator."""
    from sdagger_cli.api import make_env
    from sdagger_cli.sim.camera import texture_shape
    from sdagger_cli.sim.env import load_track_for

    config = config_of(overrides)
    if cameras is not None:
        config.env.cameras = cameras
    texture_shape(load_track_for(track, config.vehicle), config.camera.texture_resolution_m)
    return make_env(track, config)


def tracks_list(as_json: Annotated[bool, typer.Option("--json")] = False) -> None:
    """The shipped tracks with their length and turn mix."""
    from sdagger_cli.tools.tracks import track_rows, track_table

    rows = track_rows(config_of([]).vehicle)
    if as_json:
        print(json_line(rows, "tracks list"))
        return
    for line in track_table(rows):
        print(line)


def tracks_show(
    track: Annotated[str, typer.Argument(help="A shipped track name or a track YAML path.")],
    out: Annotated[Path, typer.Option("--out", help="Output image (.png or .pdf).")],
    overrides: Overrides = None,
) -> None:
    """A top-down map coloured by maneuver class (the road's), with a camera strip."""
    from sdagger_cli.tools.viz import save_track_figure

    out = output_path(out, (".png", ".pdf"), "--out")
    not_with(overrides, "env.cameras", "tracks show renders no observation")
    env = _make_env(track, overrides, cameras=[])
    counts = save_track_figure(env, out)
    print(f"wrote {escaped(out)}  (expert lap samples per class: {counts})")


DRIVE_JSON_KEYS = ("distance_m", "laps", "offroad_events", "mean_abs_lateral_m")
"""What drive --json prints of the drive's summary."""


def drive(
    track: Annotated[str, typer.Option("--track", help="Track name or YAML path.")] = "train",
    policy: Annotated[
        str, typer.Option("--policy", help="'expert' or a checkpoint path.")
    ] = "expert",
    seconds: Annotated[
        float, typer.Option("--seconds", min=0.1, max=MAX_DRIVE_SECONDS, callback=finite)
    ] = 60.0,
    seed: Seed = 0,
    video: Annotated[Path | None, typer.Option("--video", help="Write an .mp4.")] = None,
    as_json: AsJson = False,
    overrides: Overrides = None,
) -> None:
    """Drive a track and report distance, laps, off-road events and mean |lateral offset|."""
    from sdagger_cli.tools.drive import check_policy_name, driver_for
    from sdagger_cli.tools.drive import drive as run_drive

    check_policy_name(policy)
    if video is not None:
        video = output_path(video, (".mp4",), "--video")
    env = _make_env(track, overrides)
    # A checkpoint is loaded and checked here, before driving starts.
    driver = driver_for(policy, env)
    summary = run_drive(env, driver, seconds, seed=seed, video_path=video, progress=not as_json)
    if as_json:
        result = summary.to_dict()
        print(json_line({key: result[key] for key in DRIVE_JSON_KEYS}, "drive"))
        return
    print(
        f"{escaped(env.track.name)}: {summary.distance_m:.0f} m in {summary.seconds:.0f} s, "
        f"{summary.laps} laps, {summary.offroad_events} off-road events, "
        f"mean |lateral| {summary.mean_abs_lateral_m:.3f} m"
    )
    if video is not None:
        print(f"video: {escaped(video)}")


def bench(
    as_json: AsJson = False,
    seconds: Annotated[
        float, typer.Option("--seconds", min=0.2, max=MAX_BENCH_SECONDS, callback=finite)
    ] = 3.0,
    overrides: Overrides = None,
) -> None:
    """Measure env, camera and training speed, with highway-env's racetrack-v0 as baseline."""
    from sdagger_cli.runs.loop import check_derived
    from sdagger_cli.tools.bench import run_bench
    from sdagger_cli.tools.learning_bench import bench_learning

    config = config_of(overrides)
    # The device, the network and the texture are checked before anything is timed.
    check_derived(config, ["train"])
    result = run_bench(config, seconds=seconds)
    result.update(bench_learning(config))
    if as_json:
        print(json_line(result, "bench"))
        return
    for key, value in result.items():
        print(f"{key:>36}: {value}")


def algos() -> None:
    """The registered algorithms, in the order tables list them."""
    from sdagger_cli.algorithms import available, get_algorithm

    for name in available():
        cls = get_algorithm(name)
        print(f"{name:<15} {cls.title:<21} {cls.cite}".rstrip())
