"""ThriftyDAgger's Q_risk on a CUDA learner, traced on fake CUDA tensors (FakeTensorMode
computes devices and shapes, no numbers, and needs no GPU): every tensor of its fit and its
values stays on the learner's device, so a device mismatch shows in the CPU-only suite."""

from __future__ import annotations

import types

import numpy as np
import pytest
import torch
from torch import nn
from torch._subclasses.fake_tensor import FakeTensorMode

from sdagger_cli.learning import risk
from sdagger_cli.learning.policy import Normalisation

CUDA = torch.device("cuda:0")
FEATURES = 6
STEPS = 40


@pytest.fixture
def fake_cuda_learner(monkeypatch):
    """A learner whose member 0 computes its trunk features on (fake) CUDA; Q_risk's batches
    come from a fixed numpy draw (the real draw reads CPU tensors with .numpy(), which fake
    tensors do not have), and autograd is off and backward skipped (recording a graph on fake
    CUDA tensors needs a real device; the forward pass is where devices mix); the Bellman
    target network is copied within the fake mode (copy.deepcopy would give it another)."""
    monkeypatch.setattr(risk.RiskCritic, "features",
                        lambda self, frames, speeds: torch.zeros(len(frames), FEATURES,
                                                                 device=CUDA))
    monkeypatch.setattr(risk, "_batch", lambda positive, negative, size, share, generator:
                        np.concatenate([positive, negative])[np.arange(size) % 30])
    monkeypatch.setattr(torch.Tensor, "backward", lambda self, *args, **kwargs: None)
    monkeypatch.setattr(risk, "copy", types.SimpleNamespace(deepcopy=_copy_in_mode))
    policy = types.SimpleNamespace(norm=Normalisation(0.0, 1.0, 5.0, 2.0), device=CUDA)
    return types.SimpleNamespace(
        members=[policy],
        act=lambda frames, speeds: types.SimpleNamespace(
            actions=np.zeros((len(frames), 2), np.float32)))


def _copy_in_mode(net: risk.TwinQ) -> risk.TwinQ:
    twin = risk.TwinQ(1, 1, torch.Generator(), len(net.weights[0]))
    twin.weights = nn.ParameterList([nn.Parameter(w.detach().clone()) for w in net.weights])
    twin.biases = nn.ParameterList([nn.Parameter(b.detach().clone()) for b in net.biases])
    return twin


def _drive():
    left_road = np.zeros(STEPS, bool)
    left_road[[10, 30]] = True
    return risk.drive_of(np.zeros((STEPS, 2, 2, 3), np.uint8), np.zeros((STEPS, 4), np.float32),
                         np.zeros((STEPS, 2), np.float32), np.zeros(STEPS, int), left_road)


@pytest.mark.parametrize("target", ["bellman", "horizon"])
def test_q_risk_fits_and_answers_on_the_learners_device(fake_cuda_learner, target):
    params = types.SimpleNamespace(gamma=0.99, risk_target=target, risk_horizon=5,
                                   risk_hidden=8, risk_updates=3, risk_batch=8,
                                   risk_positive_share=0.1)
    with FakeTensorMode(), torch.no_grad():
        critic, failures = risk.fit_risk_critic(fake_cuda_learner, [_drive()], params, 20,
                                                torch.Generator().manual_seed(0))
        values = critic.values(critic.inputs(torch.zeros(STEPS, FEATURES, device=CUDA),
                                             np.zeros((STEPS, 2), np.float32)))
    assert failures == 2
    assert {p.device for p in critic.net.parameters()} == {CUDA}
    assert (values.device, tuple(values.shape)) == (CUDA, (STEPS,))


def test_twin_q_draws_its_weights_on_the_cpu_and_places_them_on_its_device():
    with FakeTensorMode(), torch.no_grad():
        net = risk.TwinQ(FEATURES + 2, 8, torch.Generator().manual_seed(0), device=CUDA)
        out = net(torch.zeros(5, FEATURES + 2, device=CUDA))
    assert {p.device for p in net.parameters()} == {CUDA}
    assert (out.device, tuple(out.shape)) == (CUDA, (2, 5))
    on_cpu = risk.TwinQ(FEATURES + 2, 8, torch.Generator().manual_seed(0))
    again = risk.TwinQ(FEATURES + 2, 8, torch.Generator().manual_seed(0), device="cpu")
    assert all(torch.equal(a, b) for a, b in zip(on_cpu.parameters(), again.parameters(),
                                                  strict=True))
