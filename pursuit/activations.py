"""Activations computed faster than torch's CPU kernels, with the same function.

``Tanh``: tanh(x) = 2 sigmoid(2x) - 1. On this project's x86-64 CPU (AVX2, torch 2.13) torch's
float32 ``tanh`` kernel is 2-3x slower than its ``sigmoid`` (4096 x 128: 2.5-4.4 ms against
1.3 ms, one thread), and the update's tanh layers were a fifth of a PPO minibatch step
(benchmarks/update_limit.py). The identity holds exactly; in float32 the two differ by at most
2 ulp of 1 (1.8e-7, a test checks it over [-20, 20]). The backward reads the output, as torch's
own ``tanh_backward`` does, so autograd keeps one tensor per layer, as with ``nn.Tanh``."""

from __future__ import annotations

import torch
from torch import nn


class _SigmoidTanh(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        y = torch.sigmoid(x * 2).mul_(2).sub_(1)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


class Tanh(nn.Module):
    """``nn.Tanh``'s function (``model.activation=tanh``), as 2 sigmoid(2x) - 1 (module docstring).
    Without a gradient to keep (collection, evaluation, export) it is the plain expression, which
    every tracer and exporter reads as ordinary ops."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return _SigmoidTanh.apply(x)
        return torch.sigmoid(x * 2) * 2 - 1
