"""The trainers' networks and their optimiser: per-agent MLPs stacked into one batched module, per-agent
gradient clipping, Polyak (soft) target updates and a fused Adam over the stacked parameters."""

from __future__ import annotations

import math

import torch
from torch import nn


class StackedMLP(nn.Module):
    """``n_models`` independent MLPs of the same shape evaluated in one batched matmul per layer.

    Input ``(n_models, batch, in_dim)`` -> output ``(n_models, batch, out_dim)``; model ``k`` only ever sees
    slice ``k``, so it is exactly ``n_models`` separate networks (separate parameters, separate gradients).
    ``len(hidden)`` ReLU layers; weights Glorot-uniform and biases zero (TensorFlow's ``fully_connected``
    defaults, which the original MADDPG used).
    """

    def __init__(self, n_models: int, in_dim: int, out_dim: int, hidden: tuple[int, ...] = (64, 64)):
        super().__init__()
        dims = (in_dim, *hidden, out_dim)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            bound = math.sqrt(6.0 / (a + b))
            self.weights.append(nn.Parameter(torch.empty(n_models, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.zeros(n_models, 1, b)))

    def forward(self, x: torch.Tensor, start: int = 0) -> torch.Tensor:
        """``start`` > 0: apply the layers from ``start`` on, ``x`` being layer ``start - 1``'s activated output."""
        # the ParameterLists' own dicts: indexing a ParameterList costs microseconds per item in Python
        weights, biases = tuple(self.weights._parameters.values()), tuple(self.biases._parameters.values())
        last = len(weights) - 1
        for k in range(start, last + 1):
            x = torch.baddbmm(biases[k], x, weights[k])
            if k < last:  # in place: baddbmm's backward does not need its output, relu's keeps it
                x = x.relu_()
        return x


def parameters_of(module: nn.Module) -> list[nn.Parameter]:
    """``list(module.parameters())``, in that order; for a :class:`StackedMLP` read off its ParameterLists'
    dicts (the recursive ``parameters()`` walk costs tens of microseconds a call in the training step)."""
    if type(module) is StackedMLP:
        return [*module.weights._parameters.values(), *module.biases._parameters.values()]
    return list(module.parameters())


def clip_grad_norm_per_model_(module: nn.Module, max_norm: float) -> None:
    """Clip every parameter tensor's gradient to norm ``max_norm``, separately for each stacked model.

    The original MADDPG clips each variable's gradient on its own (``tf.clip_by_norm`` per variable), not
    the global norm; for a :class:`StackedMLP` parameter ``(n_models, ...)`` that is one norm per slice.
    The factors of all slices are computed at once and applied in one multi-tensor call.
    """
    rows = [p.grad.view(p.grad.shape[0], -1) for p in parameters_of(module) if p.grad is not None]
    if not rows:
        return
    norms = torch.cat([torch.linalg.vector_norm(r, dim=1) for r in rows])  # one per (tensor, model)
    scale = (max_norm / torch.clamp(norms, min=max_norm)).unsqueeze(1)
    torch._foreach_mul_(rows, list(scale.split([len(r) for r in rows])))  # rows are views: grads scale in place


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: ``target <- (1 - tau) * target + tau * source`` (one fused call for every tensor)."""
    torch._foreach_lerp_(parameters_of(target), parameters_of(source), tau)


class FusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(fused=True)`` with its per-step Python overhead cut: once every parameter has its
    state, :meth:`step` calls the fused kernel itself (what ``Adam.step`` ends in, so bit-identical; tested),
    and :meth:`zero_grad` sets the gradients to None directly. Anything else (a closure, amsgrad, several
    groups, the first step) goes through ``Adam.step``. The optimizer-step hooks and the profiler label
    that torch wraps around ``step`` are left out (nothing here registers any)."""

    def step(self, closure=None):
        group = self.param_groups[0] if len(self.param_groups) == 1 else None
        if (closure is not None or group is None or not group["fused"] or group["amsgrad"] or group["maximize"]
                or group["capturable"] or group["differentiable"] or group["decoupled_weight_decay"]
                or isinstance(group["lr"], torch.Tensor)):
            return super().step(closure)
        params = group["params"]
        states = [self.state.get(p) for p in params]
        if any(not s or p.grad is None for p, s in zip(params, states, strict=True)):
            return super().step()
        steps = [s["step"] for s in states]
        torch._foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(params, [p.grad for p in params], [s["exp_avg"] for s in states],
                           [s["exp_avg_sq"] for s in states], [], steps, amsgrad=False, lr=group["lr"],
                           beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                           maximize=False, grad_scale=None, found_inf=None)
        return None

    step.hooked = True  # keep torch.optim.Optimizer from wrapping it in its profiling/hook layer

    def zero_grad(self, set_to_none: bool = True) -> None:
        if not set_to_none:
            return super().zero_grad(False)
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None


def make_adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam with torch's default settings, stepping every parameter tensor in one fused kernel
    (:class:`FusedAdam`) rather than a Python loop or a chain of multi-tensor calls: the same update rule
    (equal to the ``foreach`` one up to float rounding), a fraction of the per-step overhead. The state_dict
    is Adam's usual one, so checkpoints written with ``foreach`` load (and then step with ``foreach``)."""
    return FusedAdam(module.parameters(), lr=lr, fused=True)


def set_requires_grad(module: nn.Module, flag: bool) -> None:
    for p in parameters_of(module):
        p.requires_grad_(flag)
