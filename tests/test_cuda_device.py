"""A CUDA run as seen from a CPU-only machine: torch.cuda's availability and device properties
monkeypatched, so the suite checks what a GPU run resolves, pins and records without a GPU:
auto becomes CUDA, bf16 is chosen by compute capability, the numerics are pinned (and restored
after each test: the flags are process-wide), and config.yaml and the shared start's key carry
the device, so a CPU run, old or new, never resumes or is reused on a GPU."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest
import torch
import yaml

from sdagger_cli.config.load import check_same_config, load_config, save_config
from sdagger_cli.errors import UserInputError
from sdagger_cli.learning import cuda
from sdagger_cli.learning import precision as precision_module
from sdagger_cli.learning.policy import resolve_device
from sdagger_cli.learning.precision import resolve_precision
from sdagger_cli.runs.loop import Run, resolve_hardware
from sdagger_cli.runs.shared import shared_key

GPUS = {"ampere": ("NVIDIA A100-SXM4-40GB", (8, 0)), "volta": ("Tesla V100-SXM2-16GB", (7, 0))}
TINY = ["experiment=smoke", "loop.iterations=1", "data.d0_samples=60", "train.epochs=1",
        "train.class_epochs=1", "eval.samples=20", "loop.validation_samples=20",
        "loop.queries_per_iteration=8"]


@pytest.fixture
def restored_numerics():
    """The process-wide flags pin_numerics sets, put back as they were after the test."""
    before = ([b.fp32_precision for b in cuda.fp32_backends()],
              torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark,
              torch.are_deterministic_algorithms_enabled(),
              torch.is_deterministic_algorithms_warn_only_enabled(),
              os.environ.get("CUBLAS_WORKSPACE_CONFIG"))
    yield
    precisions, deterministic, benchmark, algorithms, warn_only, workspace = before
    for backend, value in zip(cuda.fp32_backends(), precisions, strict=True):
        backend.fp32_precision = value
    torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = deterministic, benchmark
    torch.use_deterministic_algorithms(algorithms, warn_only=warn_only)
    if workspace is None:
        os.environ.pop("CUBLAS_WORKSPACE_CONFIG", None)
    else:
        os.environ["CUBLAS_WORKSPACE_CONFIG"] = workspace


def fake_gpu(monkeypatch, kind: str) -> None:
    """One CUDA device of ``kind`` (:data:`GPUS`): torch.cuda answers as on that machine;
    is_bf16_supported counts emulation as torch does on a GPU older than Ampere."""
    name, capability = GPUS[kind]
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda device=None: name)
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda device=None: capability)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported",
                        lambda including_emulation=True: including_emulation
                        or capability >= (8, 0))
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)


@pytest.fixture
def ampere(monkeypatch, restored_numerics):
    fake_gpu(monkeypatch, "ampere")


def test_auto_resolves_to_cuda_and_pins_its_numerics(ampere):
    assert resolve_device("auto") == torch.device("cuda")
    assert [b.fp32_precision for b in cuda.fp32_backends()] == ["ieee"] * 3
    assert torch.backends.cudnn.deterministic and not torch.backends.cudnn.benchmark
    assert torch.are_deterministic_algorithms_enabled()
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == cuda.CUBLAS_WORKSPACE


def test_the_cpu_pins_nothing(restored_numerics):
    before = [b.fp32_precision for b in cuda.fp32_backends()]
    assert resolve_device("cpu") == torch.device("cpu")
    assert [b.fp32_precision for b in cuda.fp32_backends()] == before
    assert not torch.are_deterministic_algorithms_enabled()


@pytest.mark.parametrize(("kind", "expected"), [("ampere", "bf16"), ("volta", "fp32")])
def test_auto_precision_is_bf16_only_where_the_gpu_has_it_natively(monkeypatch,
                                                                   restored_numerics, kind,
                                                                   expected):
    fake_gpu(monkeypatch, kind)
    monkeypatch.setattr(precision_module, "cpu_has_bf16", lambda: False)
    assert resolve_precision("auto", torch.device("cuda")) == expected
    config = resolve_hardware(load_config(["train.precision=auto"]))
    assert (config.train.device, config.train.device_name, config.train.precision) == (
        "cuda:0", GPUS[kind][0], expected)


def test_config_yaml_and_the_shared_key_carry_the_device(ampere, tmp_path):
    gpu = resolve_hardware(load_config([]))
    save_config(gpu, tmp_path / "config.yaml")
    train = yaml.safe_load((tmp_path / "config.yaml").read_text())["train"]
    assert (train["device"], train["device_name"]) == ("cuda:0", GPUS["ampere"][0])
    cpu = resolve_hardware(load_config(["train.device=cpu"]))
    assert (cpu.train.device, cpu.train.device_name) == ("cpu", None)
    other_gpu = replace(gpu, train=replace(gpu.train, device_name="Tesla V100-SXM2-16GB"))
    assert len({shared_key(cpu), shared_key(gpu), shared_key(other_gpu)}) == 3


def test_a_cpu_key_is_the_key_of_before_runs_recorded_their_device():
    """The committed records' config (train.device auto) and a resolved CPU config share one
    shared start: resolving the device moves no CPU key."""
    unresolved = load_config([])
    assert unresolved.train.device == "auto"
    resolved = resolve_hardware(unresolved)
    assert resolved.train.device == "cpu"
    assert shared_key(resolved) == shared_key(unresolved)
    assert shared_key(resolve_hardware(load_config(["train.device=cpu"]))) == shared_key(
        unresolved)


def _as_an_older_record(config_yaml) -> None:
    """config.yaml as runs wrote it before they recorded their device: auto, no device_name."""
    tree = yaml.safe_load(config_yaml.read_text())
    tree["train"]["device"] = "auto"
    del tree["train"]["device_name"]
    config_yaml.write_text(yaml.safe_dump(tree, sort_keys=False))


def test_a_cpu_run_resumes_on_the_cpu_and_is_refused_on_a_gpu(monkeypatch, restored_numerics,
                                                              tmp_path):
    config = load_config(TINY, algo="bc")
    summary = Run(config, 0, tmp_path).execute(progress=False)
    config_yaml = tmp_path / "bc" / "seed_0" / "config.yaml"
    assert yaml.safe_load(config_yaml.read_text())["train"]["device"] == "cpu"
    for older in (False, True):
        if older:
            _as_an_older_record(config_yaml)
        assert Run(config, 0, tmp_path, resume=True).execute(progress=False) == summary
        with monkeypatch.context() as gpu:
            fake_gpu(gpu, "ampere")
            with pytest.raises(UserInputError) as refused:
                Run(config, 0, tmp_path, resume=True).execute(progress=False)
        assert "\n" not in str(refused.value)
        assert "train.device: 'cpu' -> 'cuda:0'" in str(refused.value)


def test_an_older_auto_record_reads_as_the_cpu(tmp_path, monkeypatch, restored_numerics):
    saved = tmp_path / "config.yaml"
    save_config(resolve_hardware(load_config([])), saved)
    _as_an_older_record(saved)
    check_same_config(resolve_hardware(load_config([])), saved)
    fake_gpu(monkeypatch, "ampere")
    with pytest.raises(UserInputError, match="train.device: 'cpu' -> 'cuda:0'"):
        check_same_config(resolve_hardware(load_config([])), saved)


def test_checkpoints_name_cuda_and_cudnn_on_cuda_only():
    assert cuda.cuda_versions(torch.device("cpu")) == {}
    assert set(cuda.cuda_versions(torch.device("cuda:0"))) == {"cuda", "cudnn"}


def test_a_ray_task_asks_for_the_gpu_its_device_takes(ampere, tmp_path):
    from sdagger_cli.runs.grid import plan

    gpu_jobs = plan(["bc"], [0], ["experiment=smoke"], tmp_path, 1)
    cpu_jobs = plan(["bc"], [0], ["experiment=smoke", "train.device=cpu"], tmp_path, 1)
    assert [job.gpus for job in gpu_jobs + cpu_jobs] == [1, 0]
