"""OptimizerStepCounter counts every optimizer's steps while entered, and only then."""

from __future__ import annotations

import contextlib

import pytest
import torch

from baselines.throughput import OptimizerStepCounter


def step(optimizer: torch.optim.Optimizer, param: torch.Tensor) -> None:
    optimizer.zero_grad()
    (param ** 2).sum().backward()
    optimizer.step()


def test_it_counts_the_steps_of_every_optimizer_while_entered():
    a, b = torch.ones(3, requires_grad=True), torch.ones(2, requires_grad=True)
    adam, sgd = torch.optim.Adam([a], lr=0.1), torch.optim.SGD([b], lr=0.1)
    step(adam, a)  # before: not counted
    with OptimizerStepCounter() as counter:
        for _ in range(3):
            step(adam, a)
        step(sgd, b)
    step(sgd, b)  # after: not counted
    assert counter.count == 4
    with counter:  # entered again: goes on
        step(adam, a)
    assert counter.count == 5


def test_it_goes_on_from_a_start_and_leaves_no_hook_behind_an_exception():
    a = torch.ones(3, requires_grad=True)
    adam = torch.optim.Adam([a], lr=0.1)
    counter = OptimizerStepCounter(start=10)
    with pytest.raises(RuntimeError, match="stop"), counter:
        step(adam, a)
        raise RuntimeError("stop")
    assert counter.count == 11
    step(adam, a)
    assert counter.count == 11


def test_counting_leaves_the_parameters_the_same():
    def train(count: bool) -> torch.Tensor:
        torch.manual_seed(0)
        net = torch.nn.Linear(4, 2)
        adam = torch.optim.Adam(net.parameters(), lr=0.01)
        x = torch.randn(16, 4)
        with OptimizerStepCounter() if count else contextlib.nullcontext():
            for _ in range(5):
                adam.zero_grad()
                net(x).pow(2).mean().backward()
                adam.step()
        return torch.cat([p.detach().flatten() for p in net.parameters()])

    assert torch.equal(train(True), train(False))
