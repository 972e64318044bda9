"""The hostile-value corpus (classes 1, 3, 4 and 5): every config field and every
numeric CLI option given 0, a negative, NaN, infinity, a huge integer, a wrong type, a bool
for a number, a list for a scalar, a derived shape that cannot work (an ROI outside the
frame, a kernel larger than the ROI, a device the machine lacks), a duplicate list entry, an
unwritable output path, or a name that would forge a line.

Each case runs the CLI in this process (conftest.call_main) with the work of every command
replaced by a sentinel that fails the test (test_bad_input's ``sentinels``): "refused before
work" is shown by what was never called and never written (no output folder, nothing in the
working folder, no _shared/), not by a clock.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from conftest import call_main
from test_bad_input import sentinels  # noqa: F401  (the fixture: every command's work)

OUT = "{out}"
R = ["--results", f"{OUT}/results"]
RUN = ["run", "--algo", "bc", *R, "experiment=smoke"]
FORGED = "bad\nsdagger: error: fake"


CASES = [
    # --- class 1: camera (frame memory, texture memory, ROI inside the frame)
    ("camera_huge_frame", [*RUN, "camera.width=100000", "camera.height=100000"],
     ["camera.width", "[16, 4096]"]),
    ("camera_frame_over_bound", [*RUN, "camera.width=4096", "camera.height=4096"],
     ["camera.width x camera.height", "12 MiB"]),
    ("camera_texture_tiny", [*RUN, "camera.texture_resolution_m=0.0001"],
     ["camera.texture_resolution_m"]),
    ("camera_texture_over_bound", [*RUN, "camera.texture_resolution_m=0.01"],
     ["camera.texture_resolution_m", "ground texture", "train"]),
    ("camera_texture_show", ["tracks", "show", "train", "--out", f"{OUT}/m.png",
                             "camera.texture_resolution_m=0.01"], ["ground texture"]),
    ("camera_pitch_up", [*RUN, "camera.pitch_deg=-60"], ["camera ROI", "144-row frame"]),
    ("camera_pitch_down", ["drive", "camera.pitch_deg=60"], ["camera ROI"]),
    ("camera_roi_below", [*RUN, "camera.roi_top=500"], ["camera ROI", "roi_top 500"]),
    ("camera_roi_wide", ["drive", "camera.roi_width=300"], ["camera.roi_width"]),
    ("camera_hfov_end", ["drive", "camera.hfov_deg=170"], ["camera.hfov_deg", "[1, 170)"]),
    ("camera_hfov_denormal", ["drive", "camera.hfov_deg=1e-320"], ["camera.hfov_deg"]),
    ("labels_denormal", [*RUN, "labels.tau_safe=1e-320"], ["labels.tau_safe"]),
    ("list_of_names_nested", [*RUN, "loop.test_tracks=[[test1,test2]]"],
     ["loop.test_tracks", "list of names"]),
    ("camera_nan", ["drive", "camera.mount_height_m=nan"], ["camera.mount_height_m", "nan"]),
    ("camera_inf", ["bench", "camera.side_yaw_deg=inf"], ["camera.side_yaw_deg"]),
    ("camera_bool_for_int", [*RUN, "camera.width=true"], ["camera.width"]),
    ("camera_float_for_int", [*RUN, "camera.height=1.5"], ["camera.height"]),
    ("camera_list_for_scalar", [*RUN, "camera.hfov_deg=[90]"], ["camera.hfov_deg"]),
    # --- the network against the ROI, built on the meta device before any work
    ("model_kernel_over_roi", [*RUN, "model.conv_kernels=[[64,64],[5,5]]"],
     ["model.conv_kernels", "59 x 255 camera ROI"]),
    ("model_too_many_parameters", [*RUN, "model.conv_channels=[1024,1024]",
                                   "model.conv_strides=[[1,1],[1,1]]", "model.visual_fc=[4096]"],
     ["parameters"]),
    ("model_one_layer", [*RUN, "model.conv_channels=[4]"], ["model.conv_channels", "2 to 8"]),
    ("model_zero_width", [*RUN, "model.visual_fc=[0]"], ["model.visual_fc[0]"]),
    ("model_kernel_flat", [*RUN, "model.conv_kernels=[7,11]"], ["model.conv_kernels", "pairs"]),
    ("model_kernel_triple", [*RUN, "model.conv_kernels=[[7,11,1],[5,5]]"],
     ["model.conv_kernels", "[h, w]"]),
    ("model_huge_int", [*RUN, "model.head_fc=99999999999999999999999"], ["model.head_fc"]),
    # --- training, evaluation, loop
    ("device_missing", [*RUN, "train.device=cuda:99"], ["train.device=cuda:99", "CUDA"]),
    ("device_ill_formed", [*RUN, "train.device=cuda:x"], ["train.device", "cuda:N"]),
    ("device_bench", ["bench", "train.device=cuda:99"], ["train.device=cuda:99"]),
    ("train_lr_zero", [*RUN, "train.lr=0"], ["train.lr", "(0, 1]"]),
    ("train_beta_one", [*RUN, "train.beta1=1.0"], ["train.beta1", "[0, 1)"]),
    ("train_batch_negative", [*RUN, "train.batch_size=-1"], ["train.batch_size"]),
    ("train_threads_zero", [*RUN, "train.threads=0"], ["train.threads"]),
    ("eval_cars_over_samples", [*RUN, "eval.cars=100", "eval.samples=10"],
     ["eval.cars (100) exceeds eval.samples (10)"]),
    ("eval_samples_huge", [*RUN, "eval.samples=99999999999"], ["eval.samples"]),
    ("loop_float_for_int", [*RUN, "loop.iterations=1e3"], ["loop.iterations"]),
    ("loop_query_rate_one", [*RUN, "loop.query_rate=1"], ["loop.query_rate", "(0, 1)"]),
    ("loop_bool_as_int", [*RUN, "loop.warm_start=2"], ["loop.warm_start", "true or false"]),
    ("loop_stress_below_cars", [*RUN, "loop.stress_tracks=[stress_tight]",
                                "loop.stress_samples=2"], ["loop.stress_samples", "eval.cars"]),
    ("env_dt_zero", ["drive", "env.dt=0"], ["env.dt"]),
    ("data_rho_one", [*RUN, "data.noise_rho=1"], ["data.noise_rho"]),
    ("data_over_memory_bound", [*RUN, "data.d0_samples=1000000"], ["dataset", "8 GiB"]),
    ("data_string_for_int", [*RUN, "data.d0_samples=abc"], ["data.d0_samples"]),
    ("vehicle_negative", ["drive", "vehicle.max_speed=-5"], ["vehicle.max_speed"]),
    ("expert_overflow", ["drive", "expert.k_speed=1e400"], ["expert.k_speed"]),
    ("seed_negative", ["run", "--algo", "bc", "--seed", "-1", *R], ["--seed"]),
    ("seed_as_override", [*RUN, "seed=-1"], ["seed", "not a config override", "--seed"]),
    # --- each algorithm's Params, by the same mechanism
    ("algo_members_one", ["run", "--algo", "ensembledagger", *R, "algo.members=1"],
     ["algo.members", "[2, 64]"]),
    ("algo_threshold_zero", ["run", "--algo", "safedagger", *R, "algo.unsafe_threshold=0"],
     ["algo.unsafe_threshold", "(0, 1)"]),
    ("algo_bool_as_int", ["run", "--algo", "ensembledagger", *R, "algo.discrepancy=3"],
     ["discrepancy", "true or false"]),
    ("algo_dominant_seven", ["run", "--algo", "selective", *R, "algo.dominant_classes=7"],
     ["algo.dominant_classes", "[1, 6]"]),
    ("algo_rate_half", ["compare", "--algos", "thriftydagger", *R, "algo.target_rate=0.5"],
     ["algo.target_rate"]),
    ("algo_nan", ["run", "--algo", "dagger", *R, "algo.beta_decay=nan"], ["algo.beta_decay"]),
    ("algo_noise_inf", ["run", "--algo", "lazydagger", *R, "algo.noise_std=inf"],
     ["algo.noise_std"]),
    ("algo_handback_over", ["run", "--algo", "hgdagger", *R, "algo.handback_lateral_m=1"],
     ["handback_lateral_m"]),
    ("record_every_over_episode", [*RUN, "data.record_every=400"],
     ["data.record_every (400)", "data.episode_steps (120)"]),
    ("max_seconds_below_a_step", [*RUN, "env.max_seconds=0.05"],
     ["env.max_seconds (0.05)", "one step"]),
    ("last_batch_unknown", [*RUN, "train.last_batch=drop"], ["train.last_batch", "merge"]),
    ("select_unknown", [*RUN, "loop.select=best"], ["loop.select", "closed_loop"]),
    ("beta_schedule_unknown", ["run", "--algo", "dagger", *R, "algo.beta_schedule=cubic"],
     ["algo.beta_schedule", "indicator"]),
    # --- numeric CLI options
    ("drive_seconds_huge", ["drive", "--seconds", "1e300"], ["--seconds", "86400"]),
    ("drive_seconds_nan", ["drive", "--seconds", "nan"], ["--seconds"]),
    ("bench_seconds_huge", ["bench", "--seconds", "1e300"], ["--seconds", "600"]),
    ("bench_seconds_nan", ["bench", "--seconds", "nan"], ["--seconds"]),
    ("drive_seed_huge", ["drive", "--seed", "99999999999"], ["--seed"]),
    ("run_seed_huge", ["run", "--algo", "bc", "--seed", "99999999999", *R], ["--seed"]),
    ("eval_samples_huge_option", ["eval", "--checkpoint", f"{OUT}", "--samples",
                                  "99999999999"], ["--samples"]),
    ("compare_seeds_huge", ["compare", "--algos", "bc", "--seeds", "100000", *R], ["--seeds"]),
    ("compare_workers_huge", ["compare", "--algos", "bc", "--workers", "100000", *R],
     ["--workers"]),
    ("demo_workers_zero", ["demo", "--workers", "0", *R], ["--workers"]),
    # --- class 5: lists whose entries key a record hold each entry once
    ("duplicate_test_tracks", [*RUN, "loop.test_tracks=[test1,test1]"],
     ["loop.test_tracks", "'test1' twice"]),
    ("duplicate_stress_tracks", [*RUN, "loop.stress_tracks=[stress_tight,stress_tight]"],
     ["loop.stress_tracks", "twice"]),
    ("duplicate_query_cameras", [*RUN, "loop.query_cameras=[front,front]"],
     ["loop.query_cameras"]),
    ("duplicate_data_cameras", [*RUN, "data.cameras=[front,left,front]"], ["data.cameras"]),
    ("duplicate_env_cameras", ["drive", "env.cameras=[left,left]"], ["env.cameras"]),
    ("duplicate_compare", ["compare", "--algos", "bc,dagger", *R, "experiment=smoke",
                           "loop.test_tracks=[test2,test2]"], ["loop.test_tracks"]),
    # --- class 4: output paths checked before work, named as given
    ("video_sysfs", ["drive", "--video", "/sys/x.mp4"], ["--video /sys/x.mp4", "not writable"]),
    ("map_sysfs", ["tracks", "show", "train", "--out", "/sys/x.png"],
     ["--out /sys/x.png", "not writable"]),
    ("map_procfs", ["tracks", "show", "train", "--out", "/proc/x.pdf"], ["--out /proc/x.pdf"]),
    ("run_results_sysfs", ["run", "--algo", "bc", "--results", "/sys/r"], ["--results /sys/r"]),
    ("compare_results_sysfs", ["compare", "--algos", "bc", "--results", "/sys/r/s"],
     ["--results /sys/r/s"]),
    ("demo_results_sysfs", ["demo", "--results", "/sys/r"], ["--results /sys/r"]),
    # --- class 3: a name from the user or a file never forges a line
    ("forged_track_path", ["drive", "--track", f"{OUT}/{FORGED}.yaml"],
     ["bad\\nsdagger: error: fake.yaml"]),
    ("forged_policy_path", ["drive", "--policy", f"{OUT}/{FORGED}.pt"], ["--policy"]),
]


def test_the_corpus_is_large_and_names_are_unique():
    assert len(CASES) >= 45
    assert len({case[0] for case in CASES}) == len(CASES)


def _run(monkeypatch, capsys, tmp_path, args):
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # a command without --results would write results/ here
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        code, stdout, stderr = call_main(monkeypatch, capsys,
                                         *[a.replace(OUT, str(out)) for a in args])
    shown = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    return out, cwd, code, stdout, stderr, shown


@pytest.mark.usefixtures("sentinels")
@pytest.mark.parametrize(("case", "args", "fragments"), CASES, ids=[c[0] for c in CASES])
def test_hostile_value_is_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys, case,
                                                          args, fragments):
    out, cwd, code, stdout, stderr, shown = _run(monkeypatch, capsys, tmp_path, args)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, (stdout, stderr)
    assert len(lines) == 1 and lines[0].startswith("sdagger: error: "), stderr
    assert "Traceback" not in stdout + stderr and stdout == ""
    assert not shown, shown
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert not out.exists(), sorted(str(p) for p in out.rglob("*"))
    assert list(cwd.iterdir()) == []  # no results/, no _shared/, no probe file left


def test_defaults_and_every_preset_load_for_every_algorithm():
    """Not over-refused: the defaults, each preset, each algorithm's parameters, each derived
    check (device, network against the ROI, textures) pass. Every preset with every
    algorithm that preset names in its algo_presets and one that it does not, and every
    algorithm under the paper preset (a preset and an algorithm meet nowhere else)."""
    import yaml

    from sdagger_cli.algorithms import available
    from sdagger_cli.config.load import load_config
    from sdagger_cli.runs.loop import preflight

    for path in sorted((Path(__file__).parents[1] / "conf" / "experiment").glob("*.yaml")):
        named = sorted((yaml.safe_load(path.read_text()) or {}).get("algo_presets", {}))
        for algo in [*named, "selective"]:
            preflight(load_config([f"experiment={path.stem}"], algo=algo))
    for algo in available():
        preflight(load_config(["experiment=paper"], algo=algo))


def test_a_presets_algorithm_parameters_apply_to_that_algorithm_only_and_yield_to_overrides():
    """conf/experiment/*.yaml's algo_presets: every name is a registered algorithm; its values
    reach config.algo under that preset only; algo.KEY=... on the command line wins."""
    import yaml

    from sdagger_cli.algorithms import available
    from sdagger_cli.config.load import load_config

    presets = {p.stem: (yaml.safe_load(p.read_text()) or {}).get("algo_presets", {})
               for p in (Path(__file__).parents[1] / "conf" / "experiment").glob("*.yaml")}
    assert presets["smoke"] == {"ensembledagger": {"members": 3}, "bc_x5": {"members": 3},
                                "dagger_x5": {"members": 3},
                                "thriftydagger": {"members": 3, "risk_updates": 250},
                                "safedagger": {"detector_labels": 6},
                                "selective": {"detector_labels": 6}}
    assert all(name in available() for chosen in presets.values() for name in chosen)
    assert load_config(["experiment=smoke"], "thriftydagger").algo["risk_updates"] == 250
    assert load_config(["experiment=paper"], "thriftydagger").algo["risk_updates"] == 12500
    assert load_config(["experiment=paper"], "ensembledagger").algo["members"] == 5
    assert load_config(["experiment=paper"], "dagger_x5").algo == {
        "beta_schedule": "indicator", "beta_decay": 0.5, "members": 5, "bootstrap": False}
    assert load_config(["experiment=paper_v2"], "dagger_x5").algo["beta_schedule"] == "linear"
    given = load_config(["experiment=smoke", "algo.risk_updates=7"], "thriftydagger")
    assert given.algo["risk_updates"] == 7
    assert "risk_updates" not in load_config(["experiment=smoke"], "lazydagger").algo
    assert load_config(["experiment=demo"], "selective").algo["detector_labels"] == 50
    assert load_config(["experiment=paper"], "selective").algo["detector_labels"] == 100
    assert "detector_labels" not in load_config(["experiment=smoke"], "lazydagger").algo


@pytest.mark.parametrize("overrides", [
    ["camera.pitch_deg=30"],  # the horizon just above the frame: the ROI starts at row 0
    ["camera.texture_resolution_m=0.05"],
    ["camera.width=320", "camera.height=180"],
    ["loop.warm_start=false", "train.threads=2"],
    ["data.cameras=[front,left,right]", "train=paper", "train.class_epochs=0"],
], ids=["horizon_above_frame", "fine_texture", "wider_frame", "edges", "three_cameras"])
def test_odd_but_valid_values_pass(overrides):
    from sdagger_cli.config.load import load_config
    from sdagger_cli.runs.loop import preflight

    preflight(load_config(["experiment=smoke", *overrides], algo="selective"))


def test_the_roi_of_a_horizon_above_the_frame_renders():
    """camera.pitch_deg=30 puts the horizon above the frame: every row is ground, and the
    ROI lies at the top of the frame, where the schema says it is."""
    from sdagger_cli.config.load import load_config
    from sdagger_cli.sim.camera import CameraRig
    from sdagger_cli.sim.env import load_track_for

    config = load_config(["camera.pitch_deg=30", "camera.texture_resolution_m=0.5"])
    rig = CameraRig(load_track_for("test1", config.vehicle), config.camera)
    frame = rig.render(0.0, 0.0, 0.0)
    assert frame.shape == (144, 256, 3)
    assert rig.roi(frame).shape == (59, 255, 3)
    assert rig.roi_rows() == slice(0, 59)


def test_every_numeric_field_declares_a_range():
    """Every int or float field (or list of them) of every config group and every
    algorithm's Params is declared with config.ranges.ranged, so check_ranges sees it."""
    import dataclasses

    from sdagger_cli.algorithms import available, get_algorithm
    from sdagger_cli.config import loop, schema, world

    classes = [c for module in (schema, loop, world) for c in vars(module).values()
               if isinstance(c, type) and dataclasses.is_dataclass(c)
               and c.__module__ == module.__name__]
    assert {schema.Config, loop.LoopConfig, world.CameraConfig} <= set(classes)
    classes += [get_algorithm(name).Params for name in available()]
    missing = [f"{cls.__name__}.{item.name}" for cls in classes
               for item in dataclasses.fields(cls)
               if any(word in str(item.type) for word in ("int", "float"))
               and "range" not in item.metadata]
    assert missing == []


def test_a_forged_track_name_is_printed_escaped(tmp_path, monkeypatch, capsys):
    """A track whose name holds a newline and a fake error line: the successful drive prints
    it escaped on one line, and no line of stdout or stderr (the progress) starts with
    ``sdagger: error``."""
    track = tmp_path / "forged.yaml"
    track.write_text('name: "ok\\nsdagger: error: fake"\nwidth: 7\n'
                     "start: {x: 0, y: 0, heading_deg: 0}\nsegments:\n"
                     "  - straight: 100\n  - left: {radius: 40, angle_deg: 180}\n"
                     "  - straight: 100\n  - left: {radius: 40, angle_deg: 180}\n")
    monkeypatch.chdir(tmp_path)
    code, stdout, stderr = call_main(monkeypatch, capsys, "drive", "--track", str(track),
                                     "--seconds", "0.5", "env.cameras=[]")
    assert code == 0, stderr
    assert len(stdout.splitlines()) == 1 and stdout.startswith("ok\\nsdagger: error: fake: ")
    assert not [line for line in (stdout + stderr).splitlines()
                if line.startswith("sdagger: error")], stderr  # the progress lines too


def test_eval_json_of_absurd_weights_is_one_clean_error(tmp_path, monkeypatch, capsys):
    """Finite but absurd weights make non-finite metrics: `eval --json` refuses in one line
    (no NaN or Infinity printed, no RuntimeWarning) instead of printing non-JSON."""
    import torch

    from sdagger_cli.config.schema import ModelConfig
    from sdagger_cli.learning.checkpoint import save_checkpoint
    from sdagger_cli.learning.model import MultiTaskNet
    from sdagger_cli.learning.policy import Normalisation, Policy

    model_config = ModelConfig()
    model = MultiTaskNet(model_config, (59, 255))
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.fill_(1e30)
    save_checkpoint(Policy(model, Normalisation(0.0, 1.0, 10.0, 2.0), model_config, {}),
                    tmp_path / "absurd.pt")
    _, _, code, stdout, stderr, shown = _run(
        monkeypatch, capsys, tmp_path, ["eval", "--checkpoint", str(tmp_path / "absurd.pt"),
                                        "--json", "--samples", "8", "eval.cars=4"])
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2 and stdout == "", (stdout, stderr)
    assert len(lines) == 1 and lines[0].startswith("sdagger: error: "), stderr
    assert "not a finite number" in lines[0] and "absurd.pt" in lines[0]
    assert not shown, shown


def test_a_real_process_sees_the_same_line(tmp_path):
    """The in-process harness against the real entry point, for one hostile value."""
    result = subprocess.run([sys.executable, "-m", "sdagger_cli", "drive", "--seconds", "1e300"],
                            capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdagger: error: ") and "--seconds" in lines[0]
    assert list(tmp_path.iterdir()) == []
