"""A seed reproduces, and its record says what ran (fault classes 5 and 7): config.yaml
holds the true seed, the thread count and the protocol version; the keys that the command line
sets are refused as overrides; --resume and compare compare all three; `sdagger run` and
`sdagger compare` give the same numbers for one seed; the committed records' migration
touched only those keys."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import sdagger_cli.runs.loop as loop
from conftest import call_main, load_script
from sdagger_cli.config.load import (
    NOT_OVERRIDES,
    check_same_config,
    config_differences,
    load_config,
    recorded_config,
)
from sdagger_cli.config.schema import PROTOCOL_VERSION, RUN_ONLY_KEYS
from sdagger_cli.errors import UserInputError
from sdagger_cli.learning.precision import cpu_flags
from sdagger_cli.runs.loop import Run, with_seed
from sdagger_cli.runs.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ["experiment=smoke", "train.device=cpu"]  # the records are CPU numbers
MIGRATED_FROM = "a1f7872"
"""The commit whose records scripts/migrate_records.py corrected."""


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdagger_cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


# ------------------------------------------------------------------ CPU kernels

KERNEL_PROBE = """
import sdagger_cli, torch
torch.set_num_threads(1)
torch.nn.Conv2d(3, 8, 3)(torch.randn(4, 3, 32, 32)).sum().backward()
print("aten:" + torch.backends.cpu.get_cpu_capability())
"""
"""Imports sdagger_cli, then runs one convolution forward and back with oneDNN's verbose log
on: it names the ISA oneDNN dispatched to, and ATen's kernel level is printed."""


def kernels_used(**env: str) -> tuple[str, str]:
    """(ATen's CPU capability, oneDNN's ISA) in a fresh process with none of the caps set."""
    caps = ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY", "SDAGGER_KERNELS")
    environ = {k: v for k, v in os.environ.items() if k not in caps}
    environ.update(env, ONEDNN_VERBOSE="1")
    out = subprocess.run([sys.executable, "-c", KERNEL_PROBE], env=environ, check=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         timeout=600).stdout.splitlines()
    isa = next(line.split(",isa:", 1)[1] for line in out if ",isa:" in line)
    return next(line[5:] for line in out if line.startswith("aten:")), isa


@pytest.mark.skipif("avx2" not in cpu_flags(), reason="needs an x86 host with AVX2")
def test_torch_cpu_kernels_are_capped_at_avx2_so_avx512_hosts_give_the_same_floats():
    assert kernels_used() == ("AVX2", "Intel AVX2")
    if "avx512f" in cpu_flags():  # a wider host: native takes its own kernels
        aten, isa = kernels_used(SDAGGER_KERNELS="native")
        assert aten == "AVX512" and "AVX-512" in isa, (aten, isa)


LATE_CAP_PROBE = """
import torch
torch.nn.Conv2d(3, 8, 3)(torch.randn(1, 3, 16, 16))  # a kernel before sdagger_cli's cap
from sdagger_cli.learning.policy import describe_host
print(describe_host(torch.device("cpu")))
"""


@pytest.mark.skipif("avx512f" not in cpu_flags(), reason="a late cap shows only on AVX-512")
def test_a_cap_set_after_torch_ran_a_kernel_is_named_in_the_host_line_not_claimed():
    environ = {k: v for k, v in os.environ.items()
               if k not in ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY", "SDAGGER_KERNELS")}
    line = subprocess.run([sys.executable, "-c", LATE_CAP_PROBE], env=environ, check=True,
                          capture_output=True, text=True, timeout=600).stdout
    assert "CPU capability AVX512" in line and "the AVX2 cap set too late" in line, line
    assert "oneDNN ISA at most" not in line


# ------------------------------------------------------------------ not overrides


@pytest.mark.parametrize("override", ["seed=7", "+seed=7", "++seed=7", "~seed",
                                      "protocol_version=2", "+protocol_version=2",
                                      "loop.algo=bc", "++loop.algo=bc"])
def test_keys_the_command_line_sets_are_refused_as_overrides(override):
    key = override.split("=")[0].lstrip("+~")
    with pytest.raises(UserInputError) as info:
        load_config([override])
    message = str(info.value)
    assert "\n" not in message and key in message and NOT_OVERRIDES[key] in message


@pytest.mark.parametrize(("args", "words"), [
    (["run", "--algo", "bc", "seed=7"], "--seed"),
    (["compare", "--algos", "bc", "+seed=1"], "--seeds"),
    (["compare", "--algos", "bc", "loop.algo=dagger"], "--algos"),
    (["run", "--algo", "bc", "protocol_version=2"], "not a config override"),
    (["run", "--algo", "bc", "env.cameras=[left]"], "data.cameras"),
    (["compare", "--algos", "bc", "env.cameras=[]"], "loop.query_cameras"),
    (["eval", "--checkpoint", "{dummy}", "--samples", "5", "eval.samples=9"], "--samples"),
    (["tracks", "show", "train", "--out", "{tmp}/map.png", "env.cameras=[left]"],
     "renders no observation"),
])
def test_an_override_the_command_would_ignore_is_one_line_and_nothing_is_written(
        monkeypatch, capsys, tmp_path, args, words):
    dummy = tmp_path / "policy.pt"
    dummy.write_bytes(b"")
    args = [a.format(dummy=dummy, tmp=tmp_path / "out") for a in args]
    if args[0] in ("run", "compare"):
        args[1:1] = ["--results", str(tmp_path / "out"), *SMOKE]
    code, out, err = call_main(monkeypatch, capsys, *args)
    assert code == 2 and err.startswith("sdagger: error: ") and err.count("\n") == 1, err
    assert words in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_defaults_are_the_protocol_version_and_one_thread():
    config = load_config([])
    assert config.protocol_version == PROTOCOL_VERSION == 4
    assert config.train.threads == 1 == load_config(["experiment=paper"]).train.threads
    with pytest.raises(UserInputError, match="train.threads"):
        load_config(["train.threads=null"])


# ------------------------------------------------------------------ what is recorded


class Stop(Exception):
    """Raised in place of the shared start: the run has written its config.yaml."""


@pytest.fixture
def started(tmp_path, monkeypatch):
    """run_experiment up to its config.yaml (the shared start raises Stop)."""
    def shared_start(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(loop, "shared_start", shared_start)

    def start(seed: int, *overrides: str, resume: bool = False) -> dict:
        with pytest.raises(Stop):
            Run(load_config([*SMOKE, *overrides], algo="bc"), seed, tmp_path,
                resume=resume).execute()
        return yaml.safe_load(RunDir.of(tmp_path, "bc", seed).config.read_text())

    return start


def test_config_yaml_records_the_seed_threads_and_protocol_version_that_ran(started):
    saved = started(3)
    assert saved["seed"] == 3 and saved["train"]["threads"] == 1
    assert saved["protocol_version"] == PROTOCOL_VERSION
    assert list(saved)[-2:] == ["seed", "protocol_version"]  # where the migration put it
    assert started(4, "train.threads=2")["train"]["threads"] == 2


def test_resume_refuses_another_thread_count_in_one_line_naming_it(started, tmp_path):
    started(0)
    started(0, resume=True)  # the same config resumes
    with pytest.raises(UserInputError) as info:
        started(0, "train.threads=2", resume=True)
    assert "train.threads: 1 -> 2" in str(info.value) and "\n" not in str(info.value)


def test_resume_compares_the_protocol_version_and_a_record_without_it_is_version_1(tmp_path):
    config = with_seed(load_config(SMOKE, algo="bc"), 2)
    saved = tmp_path / "config.yaml"
    old = config.to_dict()
    del old["protocol_version"]
    saved.write_text(yaml.safe_dump(old, sort_keys=False))
    with pytest.raises(UserInputError, match=f"protocol_version: 1 -> {PROTOCOL_VERSION}"):
        check_same_config(config, saved)  # no key: version 1, older than this code's
    saved.write_text(yaml.safe_dump({**config.to_dict(), "protocol_version": PROTOCOL_VERSION}))
    check_same_config(config, saved)


def test_compare_checks_each_seed_against_its_own_record(tmp_path):
    from sdagger_cli.runs.grid import plan

    config = load_config(SMOKE, algo="bc")
    out = tmp_path / "smoke"
    for seed in (0, 1):
        path = RunDir.of(out, "bc", seed).config
        path.parent.mkdir(parents=True)
        path.write_text(yaml.safe_dump(with_seed(config, seed).to_dict(), sort_keys=False))
    assert [job.seed for job in plan(["bc"], [0, 1], SMOKE, out, 2)] == [0, 1]
    path.write_text(yaml.safe_dump(with_seed(config, 0).to_dict(), sort_keys=False))
    with pytest.raises(UserInputError, match="seed: 0 -> 1"):
        plan(["bc"], [0, 1], SMOKE, out, 2)


def test_config_differences_names_every_differing_key_less_the_ignored():
    a = recorded_config({"seed": 0, "train": {"threads": 1, "lr": 0.1}})
    b = recorded_config({"seed": 3, "train": {"threads": 2, "lr": 0.1}, "protocol_version": 1})
    assert config_differences(a, b) == ["seed", "train.threads"]
    assert config_differences(a, b, ignore=("seed",)) == ["train.threads"]


# ------------------------------------------------------------------ run against compare


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(handle)]


def _summary(path: Path) -> dict:
    return {k: v for k, v in json.loads(path.read_text()).items() if k != "wall_s"}


def test_run_and_compare_give_the_same_numbers_for_one_seed(smoke_grid, tmp_path):
    """`sdagger run` (before the records were corrected: torch's default threads, the
    machine's cores) from its own shared start, in a fresh process, and the smoke grid's
    `compare` job (2 workers, cpus / workers threads): the same metrics to the bit, the same
    config.yaml."""
    assert smoke_grid["compare"].returncode == 0, smoke_grid["compare"].stderr
    ran = cli("run", "--algo", "dagger", "--results", str(tmp_path / "run"), *SMOKE)
    assert ran.returncode == 0, ran.stderr
    one = RunDir.of(tmp_path / "run" / "smoke", "dagger", 0)
    other = RunDir.of(smoke_grid["results"], "dagger", 0)
    assert _rows(one.iterations) == _rows(other.iterations)
    assert _summary(one.summary) == _summary(other.summary)
    assert one.config.read_text() == other.config.read_text()
    assert yaml.safe_load(one.config.read_text())["train"]["threads"] == 1


def test_camera_frames_do_not_depend_on_opencv_threads():
    """cv2 renders the frames (warpPerspective, fixed-point bilinear): its thread count only
    splits the rows, so it is not part of what a run records."""
    import cv2

    from sdagger_cli.sim.env import TrackEnv

    env = TrackEnv(track="train", config=load_config([]))
    before = cv2.getNumThreads()
    frames = []
    try:
        for threads in (1, 4):
            cv2.setNumThreads(threads)
            obs, _ = env.reset(seed=5)
            frames.append(np.asarray(obs["front"]).copy())
    finally:
        cv2.setNumThreads(before)
    assert frames[0].size and np.array_equal(frames[0], frames[1])


# ------------------------------------------------------------------ the committed records


def _migration():
    return load_script("migrate_records")


def _at_migration(path: Path) -> bytes | None:
    """The file as commit MIGRATED_FROM had it (None without that commit, a shallow clone)."""
    then = _migration().path_at_migration(path.relative_to(ROOT).as_posix())
    done = subprocess.run(["git", "show", f"{MIGRATED_FROM}:{then}"],
                          cwd=ROOT, capture_output=True)
    return done.stdout if done.returncode == 0 else None


def test_every_committed_record_is_migrated():
    migration = _migration()
    configs = migration.record_configs()
    assert len(configs) >= 58
    assert migration.migrate(write=False) == []  # idempotent: nothing left to change


def test_the_migration_changed_only_seed_threads_and_protocol_version():
    """Against the records before it: every other key of every config.yaml is the same, and
    every summary.json and iterations.csv is byte-identical (no metric changed)."""
    configs = _migration().record_configs()
    if _at_migration(configs[0]) is None:
        pytest.skip(f"commit {MIGRATED_FROM} is not in this clone")
    fixed = ("seed", "train.threads", "protocol_version")
    for path in configs:
        before = recorded_config(yaml.safe_load(_at_migration(path)))
        after = recorded_config(yaml.safe_load(path.read_text()))
        assert config_differences(before, after, ignore=fixed) == [], path
        assert before["seed"] == 0 and before["train.threads"] is None, path
        assert after["seed"] == int(path.parent.name.removeprefix("seed_")), path
        assert after["train.threads"] == 1 and after["protocol_version"] == 1, path
        for name in ("summary.json", "iterations.csv"):
            assert (path.parent / name).read_bytes() == _at_migration(path.parent / name), \
                path.parent / name


VERSION_1_CHANGED = ("hgdagger", "lazydagger", "thriftydagger")
"""The algorithms whose rules version 2 changed (docs/CHANGELOG.md); the paper's five compute
what they computed in version 1."""


def test_the_committed_version_1_records_differ_from_todays_config_only_where_version_2_does():
    """Each committed record's config.yaml is today's config of ``experiment=paper_v2`` (the
    preset that keeps protocol 2's settings; its name aside), algorithm and seed but for the
    protocol version and, for the three algorithms version 2 rewrote, their own
    parameters; compare refuses to reuse any of them (the version differs)."""
    configs = {}
    for path in _migration().record_configs():
        study, algo = path.parent.parent.parent, path.parent.parent.name
        if (study, algo) not in configs:
            overrides = ["experiment=paper_v2"]  # protocol 2's settings, named
            if "calibrated" in study.relative_to(ROOT).parts:
                overrides.append("loop.protocol=calibrated")
            configs[study, algo] = load_config(overrides, algo=algo)
        seed = int(path.parent.name.removeprefix("seed_"))
        today = with_seed(configs[study, algo], seed)
        before = recorded_config(yaml.safe_load(path.read_text()))
        changed = config_differences(before, recorded_config(today.to_dict()),
                                     ignore=(*RUN_ONLY_KEYS, "experiment"))
        own = [key for key in changed if key.startswith("algo.")]
        assert [k for k in changed if k not in own] == ["protocol_version"], (path, changed)
        assert bool(own) == (algo in VERSION_1_CHANGED), (path, own)
        with pytest.raises(UserInputError, match="made with a different config"):
            check_same_config(today, path)
    assert len(configs) == 8 + 5




@pytest.mark.parametrize(("algo", "saved_protocol", "finished", "reused"), [
    ("dagger", "paper", True, True),         # no gate score: the paper's run is the budget run
    ("bc", "budget_pool", True, True),
    ("dagger", "calibrated", True, False),   # calibrated is not among the alike protocols
    ("dagger", "paper", False, False),       # an unfinished run resumes only under its config
    ("safedagger", "paper", True, False),    # a gate: its rounds differ under budget matching
])
def test_a_finished_gateless_run_stands_under_a_budget_protocol(tmp_path, algo, saved_protocol,
                                                                finished, reused):
    """compare under ``loop.protocol=budget`` reuses a finished BC or DAgger run made under the
    paper's protocol (runs.grid.unread_keys), and refuses every other protocol difference."""
    from sdagger_cli.runs.grid import plan

    saved = with_seed(load_config([*SMOKE, f"loop.protocol={saved_protocol}"], algo=algo), 0)
    run = RunDir.of(tmp_path, algo, 0)
    run.config.parent.mkdir(parents=True)
    run.config.write_text(yaml.safe_dump(saved.to_dict(), sort_keys=False))
    if finished:
        run.done.write_text("")
    if reused:
        assert [job.name for job in plan([algo], [0], [*SMOKE, "loop.protocol=budget"],
                                         tmp_path, 1)] == [run.name]
    else:
        with pytest.raises(UserInputError, match=f"loop.protocol: '{saved_protocol}' -> 'budget'"):
            plan([algo], [0], [*SMOKE, "loop.protocol=budget"], tmp_path, 1)
