"""A single-layer GRU over whole sequences whose backward pass batches everything but the recurrence.

``nn.GRU`` on the CPU runs one autograd node per time step: its backward accumulates the (3H, H) hidden-weight
gradient once per step, and at the learner's shapes (4 episodes of 64 steps, H = 512) that per-step work, not
arithmetic, is a third of a PPO update. :func:`gru_sequence` computes exactly ``nn.GRU``'s equations (PyTorch's
gate order r, z, n; ``n = tanh(W_in x + b_in + r * (W_hn h + b_hn))``) with the module's own parameters, so
checkpoints are unchanged; its backward runs the recurrence on the hidden state alone and then forms every
weight and input gradient with one matrix product each over all (batch, time) rows.

    out, h_n = gru_sequence(module, x, h_0)     # x (B, T, I) batch-first, h_0 (1, B, H), as nn.GRU takes them

Agreement with ``nn.GRU`` (outputs and every gradient) is tested in tests/test_gru.py.
"""

from __future__ import annotations

import torch
from torch import nn


def _gates(gi_t: torch.Tensor, h: torch.Tensor, w_hh_t: torch.Tensor, b_hh: torch.Tensor):
    """One step: (r, z, n, W_hn h + b_hn, h') from the step's input projection ``gi_t`` (B, 3H), the state h and
    the transposed hidden weights (H, 3H), contiguous: at a few rows the product streams the whole matrix
    from memory each step, and the transposed view takes a slower path (about 1.7x here)."""
    gh = torch.addmm(b_hh, h, w_hh_t)
    i_r, i_z, i_n = gi_t.chunk(3, dim=1)
    h_r, h_z, h_n = gh.chunk(3, dim=1)
    r = torch.sigmoid(i_r + h_r)
    z = torch.sigmoid(i_z + h_z)
    n = torch.tanh(i_n + r * h_n)
    return r, z, n, h_n, n + z * (h - n)  # h' = (1 - z) * n + z * h


class _GRUSequence(torch.autograd.Function):
    """Forward keeps each step's gates; backward is the hand-derived chain rule of :func:`_gates`. Inside, time
    is the leading dim, so every step reads and writes contiguous (B, ...) slices."""

    @staticmethod
    def forward(ctx, x, h0, w_ih, w_hh, b_ih, b_hh):
        b, t, _ = x.shape
        hidden = h0.shape[-1]
        x_tm = x.transpose(0, 1).reshape(t * b, -1)
        gi = torch.addmm(b_ih, x_tm, w_ih.t()).view(t, b, 3 * hidden)  # every step's input part at once
        states = x.new_empty(t + 1, b, hidden)  # h_0 .. h_T
        gates = x.new_empty(4, t, b, hidden)  # r, z, n, W_hn h + b_hn of every step
        states[0] = h0
        w_hh_t = w_hh.t().contiguous() if t > 1 else w_hh.t()  # the copy pays off over many steps, not one
        for step in range(t):
            r, z, n, h_n, states[step + 1] = _gates(gi[step], states[step], w_hh_t, b_hh)
            gates[0, step], gates[1, step], gates[2, step], gates[3, step] = r, z, n, h_n
        ctx.save_for_backward(x_tm, w_ih, w_hh, states, gates)
        return states[1:].transpose(0, 1), states[t].clone()

    @staticmethod
    def backward(ctx, d_out, d_last):
        x_tm, w_ih, w_hh, states, gates = ctx.saved_tensors
        t, b, hidden = gates.shape[1:]
        r, z, n, h_n = gates
        h_prev = states[:-1]
        # The factors of each step's chain rule that do not depend on the incoming gradient, for all steps at once:
        # h' = n + z (h - n), n = tanh(a_n), a_n = i_n + r h_n, r = sigmoid(a_r), z = sigmoid(a_z).
        dn_dan = (1 - z) * (1 - n * n)  # dh'/da_n
        dar_dan = h_n * r * (1 - r)  # da_n/da_r
        dz_daz = (h_prev - n) * z * (1 - z)  # dh'/da_z
        d_out = d_out.transpose(0, 1)
        d_an = x_tm.new_empty(t, b, hidden)
        d_gh = x_tm.new_empty(t, b, 3 * hidden)  # gradient at each step's hidden projection [a_r, a_z, h_n] parts
        dh = d_last.clone()  # autograd passes zeros for an output nobody used
        for step in reversed(range(t)):
            dh = dh + d_out[step]
            torch.mul(dh, dn_dan[step], out=d_an[step])
            torch.mul(d_an[step], dar_dan[step], out=d_gh[step, :, :hidden])
            torch.mul(dh, dz_daz[step], out=d_gh[step, :, hidden : 2 * hidden])
            torch.mul(d_an[step], r[step], out=d_gh[step, :, 2 * hidden :])
            dh = torch.addmm(dh * z[step], d_gh[step], w_hh)
        d_gi = torch.cat([d_gh[..., : 2 * hidden], d_an], dim=-1).view(t * b, 3 * hidden)  # i_r, i_z as a_r, a_z
        d_gh = d_gh.view(t * b, 3 * hidden)
        d_x = (d_gi @ w_ih).view(t, b, -1).transpose(0, 1) if ctx.needs_input_grad[0] else None
        d_w_ih = d_gi.t() @ x_tm
        d_w_hh = d_gh.t() @ h_prev.reshape(t * b, hidden)
        return d_x, dh, d_w_ih, d_w_hh, d_gi.sum(0), d_gh.sum(0)


def gru_sequence(module: nn.GRU, x: torch.Tensor, h0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``module(x, h0)`` for a single-layer, batch-first GRU with biases: (B, T, I), (1, B, H) -> (B, T, H),
    (1, B, H); the same numbers to float rounding, a faster backward."""
    if module.num_layers != 1 or not module.batch_first or not module.bias or module.bidirectional:
        raise ValueError("gru_sequence takes a single-layer, unidirectional, batch-first GRU with biases")
    out, h = _GRUSequence.apply(
        x, h0[0], module.weight_ih_l0, module.weight_hh_l0, module.bias_ih_l0, module.bias_hh_l0
    )
    return out, h.unsqueeze(0)
