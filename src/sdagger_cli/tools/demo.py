"""`sdagger demo`, the main job: the paper's five algorithms on the demo preset, the report, the
track maps and two videos (the expert on the train track, Selective SafeDAgger's best policy on
test1). The three beyond the paper run in `sdagger compare` (all eight by default)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sdagger_cli.config.load import load_config
from sdagger_cli.config.schema import Config
from sdagger_cli.learning.checkpoint import load_learner
from sdagger_cli.report.build import write_report
from sdagger_cli.runs.grid import check_grid, plan, run_grid
from sdagger_cli.runs.jobs import Job
from sdagger_cli.runs.rundir import RunDir
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.track_file import shipped_track_names
from sdagger_cli.tools.drive import ExpertPolicy, LearnedDriver, drive
from sdagger_cli.tools.viz import save_track_figure

DEMO_ALGOS = ("selective", "safedagger", "ensembledagger", "dagger", "bc")
"""The paper's five: the demo stays a few minutes on a laptop."""
VIDEO_SECONDS = 60.0


@dataclass(frozen=True)
class DemoPlan:
    """The demo, checked and planned (:func:`plan_demo`) before its results folder is made."""

    config: Config
    out: Path
    jobs: list[Job]
    workers: int


def plan_demo(base: Path, workers: int, overrides: list[str]) -> DemoPlan:
    """Every check of the demo's grid (runs.grid.plan), nothing written."""
    overrides = ["experiment=demo", *overrides]
    config = load_config(overrides)
    out = Path(base) / config.experiment
    check_grid(list(DEMO_ALGOS), 1, "local")
    return DemoPlan(config, out, plan(list(DEMO_ALGOS), [0], overrides, out, workers), workers)


def run_demo(demo: DemoPlan, log=print) -> None:
    config, out = demo.config, demo.out
    log(f"[1/3] {len(DEMO_ALGOS)} algorithms on the '{config.experiment}' preset -> {out}")
    run_grid(demo.jobs, "local", None, demo.workers)
    log("[2/3] report")
    report = write_report(out)
    log("[3/3] track maps and videos")
    for name in shipped_track_names():
        save_track_figure(TrackEnv(track=name, config=config), out / "tracks" / f"{name}.png")
    train_env = TrackEnv(track="train", config=config)
    expert_video = out / "videos" / "expert_train.mp4"
    drive(train_env, ExpertPolicy(train_env), VIDEO_SECONDS, video_path=expert_video)
    test_env = TrackEnv(track="test1", config=config)
    learner = load_learner(RunDir.of(out, "selective", 0).best, config)
    policy_video = out / "videos" / "selective_test1.mp4"
    summary = drive(test_env, LearnedDriver(learner), VIDEO_SECONDS, video_path=policy_video)
    log(f"\ntables and figures: {report.report_dir}/  (query_table.md, weakness_table.md, "
        "test_tracks_table.md, summary_table.md, convergence.png, per_class_l2.png, ...)")
    log((report.report_dir / "test_tracks_table.md").read_text().strip())
    log(f"\ntrack maps: {out / 'tracks'}/")
    log(f"videos: {expert_video} (expert), {policy_video} (Selective SafeDAgger's best "
        f"policy on unseen test1: {summary.distance_m:.0f} m in {VIDEO_SECONDS:.0f} s, "
        f"{summary.offroad_events} off-road)")
