"""The CLI end to end, through a real subprocess, on short drives; its bad-input cases in
this process (one through a real one)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import HANG_GUARD_S, call_main


def sdagger(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sdagger_cli", *args],
        capture_output=True, text=True, cwd=cwd, timeout=HANG_GUARD_S,
    )


def assert_one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_tracks_list_shows_every_shipped_track():
    result = sdagger("tracks", "list", "--json")
    assert result.returncode == 0, result.stderr
    rows = {row["name"]: row for row in json.loads(result.stdout)}
    assert set(rows) >= {"train", "test1", "test2", "test3"}  # the paper's protocol
    stress = {"stress_chicane", "stress_clockwise", "stress_mix", "stress_narrow", "stress_tight"}
    assert set(rows) >= stress  # ours, beyond the paper (tracks/README.md)
    for row in rows.values():
        assert row["length_m"] > 500
        total = row["left_m"] + row["right_m"] + row["straight_m"]
        assert total == pytest.approx(row["length_m"], abs=0.5)
    assert rows["test3"]["right_m"] > rows["test3"]["left_m"], "test3 runs clockwise"


def test_tracks_show_writes_a_png(tmp_path):
    out = tmp_path / "figs" / "train.png"
    result = sdagger("tracks", "show", "train", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in ("LL", "HL", "LR", "HR", "LS", "HS"):
        assert f"'{name}'" in result.stdout


def test_drive_json_keys_and_expert_stays_on_road():
    result = sdagger("drive", "--track", "test2", "--policy", "expert", "--seconds", "60",
                     "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(summary) == {"distance_m", "laps", "offroad_events", "mean_abs_lateral_m"}
    assert summary["offroad_events"] == 0
    assert summary["distance_m"] > 400
    assert summary["mean_abs_lateral_m"] < 0.3


def test_drive_override_changes_the_expert():
    base = sdagger("drive", "--track", "test2", "--seconds", "30", "--json")
    slow = sdagger("drive", "--track", "test2", "--seconds", "30", "--json",
                   "expert.v_cruise=8")
    assert base.returncode == 0 and slow.returncode == 0, slow.stderr
    assert json.loads(slow.stdout)["distance_m"] < json.loads(base.stdout)["distance_m"] - 20


def test_drive_accepts_a_track_path_and_writes_a_video(tmp_path):
    track = Path(__file__).resolve().parents[1] / "tracks" / "test1.yaml"
    video = tmp_path / "drive.mp4"
    result = sdagger("drive", "--track", str(track), "--seconds", "5", "--video", str(video))
    assert result.returncode == 0, result.stderr
    import imageio.v2 as imageio

    frames = sum(1 for _ in imageio.get_reader(video))
    assert frames == 50
    assert not list(tmp_path.glob(".*partial*"))


def test_a_bad_option_from_a_real_process_is_one_line_and_exit_code_2(tmp_path):
    """A fresh interpreter (the cases below run the same entry point in this process)."""
    result = sdagger("drive", "--track", "nowhere", cwd=tmp_path)
    assert_one_line_error(result, "unknown track 'nowhere'")
    assert not any(tmp_path.iterdir()), "nothing half-written is left behind"


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("drive", "--track", "missing/track.yaml"), ("track file not found",)),
        (("drive", "expert.no_such_key=1"), ("expert.no_such_key",)),
        (("drive", "expert.v_cruise=fast"), ("expert.v_cruise",)),
        (("drive", "env.dt=-1"), ("env.dt",)),
        (("drive", "v_cruise"), ("key=value",)),
        (("drive", "--policy", "nobody"), ("--policy",)),
        (("drive", "--video", "out.avi"), (".mp4",)),
        (("tracks", "show", "train", "--out", "map.jpg"), (".png",)),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, fragments, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = call_main(monkeypatch, capsys, *args)
    assert code == 2 and out == "", err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert all(fragment in lines[0] for fragment in fragments), lines[0]
    assert not any(tmp_path.iterdir()), "nothing half-written is left behind"


def test_bad_track_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nwidth: 7\nstart: {x: 0, y: 0, heading_deg: 0}\n"
                   "segments:\n  - straight: 100\n  - left: {radius: -5, angle_deg: 90}\n")
    assert_one_line_error(sdagger("drive", "--track", str(bad)), "bad.yaml", "segments[1]",
                          "radius")


def test_output_under_a_file_is_refused(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = sdagger("tracks", "show", "train", "--out", str(blocker / "map.png"))
    assert_one_line_error(result, "is a file")


@pytest.mark.slow
def test_bench_json_has_the_peer_baselines():
    """A measurement, 20-40 s of it even at the smallest budget: slow (CI skips it)."""
    result = sdagger("bench", "--json", "--seconds", "0.2", "experiment=smoke")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    for key in ("env_steps_per_s", "camera_fps", "racetrack_v0_steps_per_s",
                "pygame_topdown_fps", "train_samples_per_s", "eval_10k_s"):
        assert figures[key] > 0
    assert within_rounding(figures["env_speedup_vs_racetrack_v0"], 0.1,
                           figures["env_steps_per_s"], figures["racetrack_v0_steps_per_s"], 0.1)
    assert within_rounding(figures["train_pipeline_ratio"], 1e-3, figures["train_samples_per_s"],
                           figures["train_reference_samples_per_s"], 0.1)


def within_rounding(ratio: float, ratio_step: float, top: float, bottom: float,
                    step: float) -> bool:
    """``ratio`` (rounded to ``ratio_step``) is top / bottom of the unrounded rates that round
    to ``top`` and ``bottom`` (each to ``step``): the ratio of the rounded rates can be off by
    more than half a ratio step (a speedup of 503.4 printed beside rates whose ratio is
    503.08)."""
    low = (top - step / 2) / (bottom + step / 2) - ratio_step / 2
    high = (top + step / 2) / (bottom - step / 2) + ratio_step / 2
    return low <= ratio <= high


def test_the_descriptions_name_no_fixed_set_of_algorithms():
    """pyproject's description names every registered algorithm; the CLI's help names none
    but defers to `sdagger algos`, the registry's list (both once named four)."""
    import tomllib

    from sdagger_cli.algorithms import titles
    from sdagger_cli.cli import app

    root = Path(__file__).resolve().parents[1]
    description = tomllib.loads((root / "pyproject.toml").read_text())["project"]["description"]
    assert all(title in description for title in titles().values()), description
    assert "`sdagger algos`" in app.info.help and "DAgger, SafeDAgger" not in app.info.help
