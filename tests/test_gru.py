"""gru_sequence computes nn.GRU: the same outputs, final state and gradients, in float and in double."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from pipeline.models.gru import _GRUSequence, gru_sequence


def make_gru(inputs: int, hidden: int, dtype=torch.float32) -> nn.GRU:
    torch.manual_seed(0)
    return nn.GRU(inputs, hidden, num_layers=1, batch_first=True).to(dtype)


@pytest.mark.parametrize("shape", [(3, 7, 5, 6), (1, 1, 4, 8), (4, 64, 40, 32)])
def test_matches_nn_gru_outputs_and_gradients(shape):
    b, t, i, h = shape
    gru = make_gru(i, h)
    x = torch.randn(b, t, i, requires_grad=True)
    h0 = torch.randn(1, b, h, requires_grad=True)
    weights = torch.randn(b, t, h)  # a loss that weighs every output differently, and the final state too

    def grads(fn):
        gru.zero_grad()
        x.grad = h0.grad = None
        out, last = fn(x, h0)
        ((out * weights).sum() + 0.5 * (last**2).sum()).backward()
        return out.detach(), last.detach(), [x.grad, h0.grad] + [p.grad.clone() for p in gru.parameters()]

    ref_out, ref_last, ref_grads = grads(gru)
    out, last, got = grads(lambda a, s: gru_sequence(gru, a, s))
    torch.testing.assert_close(out, ref_out, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(last, ref_last, atol=1e-6, rtol=1e-5)
    for mine, theirs in zip(got, ref_grads, strict=True):
        torch.testing.assert_close(mine, theirs, atol=1e-5, rtol=1e-4)


def test_gradcheck_in_double():
    """The hand-derived backward against finite differences, for every input and weight."""
    gru = make_gru(3, 4, torch.float64)
    x = torch.randn(2, 5, 3, dtype=torch.float64, requires_grad=True)
    h0 = torch.randn(2, 4, dtype=torch.float64, requires_grad=True)
    weights = tuple(p.detach().clone().requires_grad_(True) for p in gru.parameters())  # w_ih, w_hh, b_ih, b_hh
    assert torch.autograd.gradcheck(_GRUSequence.apply, (x, h0, *weights))


def test_only_the_last_state_used():
    """A loss on the final state alone: the unused outputs come back as zero gradients."""
    gru = make_gru(5, 6)
    x = torch.randn(2, 9, 5, requires_grad=True)
    h0 = torch.zeros(1, 2, 6)
    gru_sequence(gru, x, h0)[1].sum().backward()
    mine = x.grad.clone()
    x.grad = None
    gru(x, h0)[1].sum().backward()
    torch.testing.assert_close(mine, x.grad, atol=1e-6, rtol=1e-5)


def test_refuses_what_it_does_not_compute():
    with pytest.raises(ValueError, match="single-layer"):
        gru_sequence(nn.GRU(3, 4, num_layers=2, batch_first=True), torch.zeros(1, 2, 3), torch.zeros(2, 1, 4))
    with pytest.raises(ValueError, match="batch-first"):
        gru_sequence(nn.GRU(3, 4), torch.zeros(1, 2, 3), torch.zeros(1, 1, 4))
