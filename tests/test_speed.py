"""The speed means: train.precision (bf16 autocast, fp32 master weights), an ensemble's members
trained side by side (learning.members) and the bench's figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sdagger_cli.config.load import load_config
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.errors import UserInputError
from sdagger_cli.learning import precision as precision_module
from sdagger_cli.learning.members import train_members
from sdagger_cli.learning.precision import autocast, resolve_precision
from sdagger_cli.learning.train import train_policy

TINY = ["experiment=smoke", "data.d0_samples=80", "train.epochs=1", "train.class_epochs=1",
        "train.device=cpu", "eval.samples=40"]


@pytest.fixture(scope="module")
def config():
    return load_config(TINY)


@pytest.fixture(scope="module")
def data(config):
    return collect_expert_data(config, 80, np.random.default_rng(0))


@pytest.mark.parametrize("override,field", [
    ("train.precision=fp16", "train.precision"),
    ("train.precision=bfloat16", "train.precision"),
    ("train.member_workers=0", "train.member_workers"),
])
def test_bad_precision_and_member_workers_are_refused_up_front(override, field):
    with pytest.raises(UserInputError, match=field):
        load_config([override])


@pytest.mark.parametrize("value", ["fp32", "bf16", "auto"])
def test_every_precision_is_accepted_and_fp32_is_the_default(value):
    assert load_config([]).train.precision == "fp32"
    assert load_config([f"train.precision={value}"]).train.precision == value


@pytest.mark.parametrize("native,expected", [(True, "bf16"), (False, "fp32")])
def test_auto_picks_bf16_only_where_the_cpu_has_it(monkeypatch, native, expected):
    monkeypatch.setattr(precision_module, "cpu_has_bf16", lambda: native)
    cpu = torch.device("cpu")
    assert resolve_precision("auto", cpu) == expected
    assert resolve_precision("fp32", cpu) == "fp32"
    assert resolve_precision("bf16", cpu) == "bf16"


def test_an_isa_cap_below_avx512_bf16_means_no_native_bf16(monkeypatch):
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: frozenset({"avx512_bf16"}))
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX512_CORE_BF16")
    assert precision_module.cpu_has_bf16()
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")  # the default cap
    assert not precision_module.cpu_has_bf16()
    assert resolve_precision("auto", torch.device("cpu")) == "fp32"


def test_a_run_records_the_resolved_precision_and_member_workers(monkeypatch):
    import sdagger_cli.learning.members as members_module
    from sdagger_cli.runs.loop import resolve_hardware

    monkeypatch.setattr(precision_module, "cpu_has_bf16", lambda: False)
    monkeypatch.setattr(members_module, "cpu_count", lambda: 3)
    config = resolve_hardware(load_config(["train.precision=auto", "train.device=cpu",
                                           "train.member_workers=null"]))
    assert config.train.precision == "fp32"
    assert config.train.member_workers == 3  # null: one per CPU, the CPUs monkeypatched
    pinned = resolve_hardware(load_config(["train.device=cpu", "train.member_workers=2"]))
    assert pinned.train.member_workers == 2


def test_bf16_autocast_runs_the_convolutions_in_bf16_and_keeps_the_lstm_fp32(config, data):
    policy = train_policy(data, config, torch.Generator().manual_seed(0)).policy
    model, cpu = policy.model, torch.device("cpu")
    images = torch.rand(4, 3, *model.roi_shape).contiguous(memory_format=torch.channels_last)
    speeds = torch.rand(4, config.env.speed_history)
    seen = []
    model.lstm.register_forward_hook(lambda module, args, out: seen.append(out[1][0].dtype))
    with autocast("bf16", cpu):
        assert model.conv(images).dtype == torch.bfloat16
        steering, speed, logits = model(images, speeds)
    assert steering.dtype == torch.bfloat16  # the callers cast outputs up before the losses
    with autocast("fp32", cpu):
        assert model.conv(images).dtype == torch.float32
        assert model(images, speeds)[0].dtype == torch.float32
    assert seen == [torch.float32, torch.float32]


def test_bf16_training_keeps_fp32_weights_and_gives_finite_outputs(config, data):
    from dataclasses import replace

    bf16 = replace(config, train=replace(config.train, precision="bf16"))
    result = train_policy(data, bf16, torch.Generator().manual_seed(0))
    policy = result.policy
    assert policy.precision == "bf16"
    assert {p.dtype for p in policy.model.parameters()} == {torch.float32}
    assert all(math.isfinite(row["loss"]) for row in result.history)
    out = policy.act(data.images[:8], data.speeds[:8])
    for values in (out.steering, out.speed, out.class_probs):
        assert values.dtype == np.float64 and np.isfinite(values).all()
    np.testing.assert_allclose(out.class_probs.sum(axis=1), 1.0, atol=1e-9)
    fp32 = train_policy(data, config, torch.Generator().manual_seed(0)).policy
    assert fp32.precision == "fp32"


def _same_members(a, b) -> None:
    assert len(a) == len(b)
    for left, right in zip(a, b, strict=True):
        assert left.norm == right.norm
        one, two = left.model.state_dict(), right.model.state_dict()
        assert one.keys() == two.keys()
        for name in one:
            assert torch.equal(one[name], two[name]), name


def test_members_trained_side_by_side_are_bit_identical_to_one_after_another(config, data):
    seeds = [11, 12]
    serial = train_members(data, config, seeds, workers=1)
    parallel = train_members(data, config, seeds, workers=2)
    _same_members(serial, parallel)
    assert not torch.equal(serial[0].model.steering.weight, serial[1].model.steering.weight)
    warm_serial = train_members(data, config, [21, 22], serial, workers=1)
    warm_parallel = train_members(data, config, [21, 22], parallel, workers=2)
    _same_members(warm_serial, warm_parallel)


@pytest.mark.slow
def test_bench_reports_both_precisions(config):
    """A measurement harness (11 s of timed training and inference), checked for consistency:
    ``slow``, as the bench command's own test is (``pytest -m slow -k both_precisions``)."""
    from sdagger_cli.tools.learning_bench import bench_learning

    # a 256 x 256 product: emulated bf16 (no AMX) runs a 1024 one at about 1 GFLOP/s
    figures = bench_learning(config, samples=80, repeats=1, eval_samples=40, matmul_n=256)
    for key in ("matmul_peak_gflops", "matmul_peak_gflops_bf16", "train_samples_per_s_fp32",
                "train_samples_per_s_bf16", "train_samples_per_s", "infer_samples_per_s"):
        assert math.isfinite(figures[key]) and figures[key] > 0, key
    assert figures["train_precision"] == "fp32"
    assert figures["train_samples_per_s"] == figures["train_samples_per_s_fp32"]
    assert figures["train_bf16_over_fp32"] == pytest.approx(
        figures["train_samples_per_s_bf16"] / figures["train_samples_per_s_fp32"],
        rel=0.02)  # both rates are rounded to 0.1 samples/s, the ratio is not
    # The utilization is two timings' ratio: under load the peak can be measured low, so it is
    # checked against the figures it is made of, never against 1 (CI stop 31 read 2.484). Each
    # figure is rounded (rates to 0.1, MFLOP to 0.01, the utilization to 0.001): the check
    # spans the values they could have been rounded from.
    rate, mflop, peak = (figures[k] for k in ("train_samples_per_s", "train_mflop_per_sample",
                                              "matmul_peak_gflops"))
    low = (rate - 0.05) * (mflop - 0.005) / ((peak + 0.05) * 1e3) - 5e-4
    high = (rate + 0.05) * (mflop + 0.005) / ((peak - 0.05) * 1e3) + 5e-4
    assert low <= figures["train_flop_utilization"] <= high
    by_batch = figures["infer_samples_per_s_by_batch"]
    assert set(by_batch) == {"fp32", "bf16"}
    assert str(config.eval.cars) in by_batch["fp32"]
    assert figures["infer_samples_per_s"] == by_batch["fp32"][str(config.eval.cars)]
