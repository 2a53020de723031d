"""tanh, computed the fast way on a CPU: ``2 * sigmoid(2x) - 1`` (``model.fast_tanh``).

The same function as ``torch.tanh``; only the float rounding differs (at most 2.4e-7 absolute,
tests/test_fast_tanh.py). Why: torch's CPU kernel for float32 tanh (Sleef's 1-ulp vector tanh on
an AVX2 core) is about 3x its sigmoid, so the networks' tanh was a sixth of a PPO minibatch
step at the defaults (benchmarks/README.md, 2026-12-24), where the identity above, its first
multiply out of place and the rest in place, costs less than half of it. The backward is torch's
own ``tanh_backward(grad, y)``, the derivative ``1 - y**2`` from the output, as ``torch.tanh``'s.

Rounding: sigmoid's result is within an ulp of 0.5-1 (6e-8), doubled and shifted by one; so for
``|x| < 6e-8`` the value is 0 where torch's is x, and relative error grows near 0 while the
absolute error stays under 2.4e-7 everywhere. ±inf map to ±1 and NaN stays NaN, as in torch.
"""

from __future__ import annotations

import torch
from torch import nn


def _sigmoid_form(x: torch.Tensor) -> torch.Tensor:
    # The multiply makes a new tensor, so the in-place rest never touches the input.
    return (x * 2.0).sigmoid_().mul_(2.0).sub_(1.0)


class _SigmoidTanh(torch.autograd.Function):
    generate_vmap_rule = True  # torch.func (vmap) rules come from the forward's own ops

    @staticmethod
    def forward(x: torch.Tensor) -> torch.Tensor:
        return _sigmoid_form(x)

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.save_for_backward(output)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


def fast_tanh(x: torch.Tensor) -> torch.Tensor:
    """``torch.tanh(x)`` within 2.4e-7, about 2x faster on a CPU (module docstring)."""
    if torch.jit.is_tracing() or torch.compiler.is_exporting():
        # An exported actor (pursuit-export: TorchScript trace, torch.export, ONNX) keeps the
        # standard op: a runtime has its own tanh kernel, and neither format takes a Python
        # autograd.Function.
        return torch.tanh(x)
    if not torch.is_grad_enabled():  # no graph to record (the collector's forward). Not read off
        # x.requires_grad: under torch.func.vmap a batched tensor reports False while the graph runs.
        return _sigmoid_form(x)
    return _SigmoidTanh.apply(x)


class FastTanh(nn.Module):
    """``nn.Tanh`` computed as ``2 * sigmoid(2x) - 1``: what ``model.fast_tanh`` puts in the
    actor's and critic's MLPs. No parameters, so a checkpoint's weights load into either."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return fast_tanh(x)
