"""Discrete actions from logits: Gumbel-softmax samples with a straight-through one-hot (the actor's
gradient), eq. 7's actor loss (each learner's own action replaced, the others' kept from the buffer), and
sampled or greedy actions for acting."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from bnrl.marl.networks import set_requires_grad


def gumbel_noise(like: torch.Tensor) -> torch.Tensor:
    """Gumbel(0, 1) noise shaped as ``like`` (contiguous): the very draws ``F.gumbel_softmax`` takes,
    ``-log(E)`` with ``E = -torch.empty_like(like).exponential_()``, from the same generator in the same order.

    torch's CPU ``exponential_`` draws, element by element, a 53-bit uniform ``U`` (``random64``) and returns
    ``-log1p(-U)`` in float64 cast to the tensor's dtype; a float64 ``uniform_`` consumes the generator the
    same way, so ``-log1p(-U)`` vectorised gives the same numbers at a third of the cost (tested equal).
    """
    u = torch.empty(like.shape, dtype=torch.float64).uniform_()
    return u.neg_().log1p_().neg_().to(like.dtype).log_().neg_()


def _one_hot_argmax(z_t: torch.Tensor, top: torch.Tensor) -> torch.Tensor:
    """One-hot of ``argmax`` over the leading (action) axis of ``z_t``, whose maxima are ``top``, as floats:
    ``z_t == top`` where every column has one maximum; columns with tied maxima (or a NaN) get the first
    maximal index, as ``argmax`` gives it (torch's short-axis argmax is slow, so only then)."""
    hot = z_t == top
    if int(hot.sum()) != top.numel():
        idx = z_t.argmax(0)
        hot = idx == torch.arange(len(z_t)).reshape(-1, *([1] * idx.dim()))
    return hot.to(z_t.dtype)


class _StraightThroughGumbel(torch.autograd.Function):
    """``F.gumbel_softmax(logits, tau, hard=True)``: forward the one-hot of ``argmax(logits + g)``, backward
    the gradient of the relaxed sample ``softmax((logits + g) / tau)``, with the same noise ``g``.

    The reductions over the action axis run action-major (a short last axis makes torch's softmax and
    argmax kernels slow); softmax's backward is written out, ``s * (grad - sum(grad * s))``. The forward
    value is the exact one-hot (torch's ``y_hard - y_soft.detach() + y_soft`` is within a rounding of it).
    """

    @staticmethod
    def forward(ctx, logits: torch.Tensor, tau: float) -> torch.Tensor:
        z = logits + gumbel_noise(logits)
        if tau != 1.0:
            z = z / tau
        z_t = z.movedim(-1, 0).contiguous()  # (A, ...)
        top = z_t.amax(0)
        if ctx.needs_input_grad[0]:
            e_t = (z_t - top).exp_()
            ctx.save_for_backward(e_t.div_(e_t.sum(0)))
            ctx.tau = tau
        return _one_hot_argmax(z_t, top).movedim(0, -1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (s_t,) = ctx.saved_tensors
        g_t = grad.movedim(-1, 0)
        grad_z = s_t * (g_t - (g_t * s_t).sum(0))
        if ctx.tau != 1.0:
            grad_z = grad_z / ctx.tau
        return grad_z.movedim(0, -1), None


def gumbel_softmax_action(logits: torch.Tensor, tau: float = 1.0) -> torch.Tensor:
    """Differentiable discrete action for the policy gradient (eq 7): straight-through Gumbel-softmax.

    The forward value is a one-hot sample from ``softmax(logits)``; the backward pass uses the gradient of
    the relaxed sample ``softmax((logits + g) / tau)``. The same function (and the same noise draws) as
    ``F.gumbel_softmax(logits, tau, hard=True)``, in fewer and faster ops (:class:`_StraightThroughGumbel`).
    """
    return _StraightThroughGumbel.apply(logits, tau)


def actor_loss_eq7(logits: torch.Tensor, buffer_act: torch.Tensor, q_of: Callable[[torch.Tensor], torch.Tensor],
                   critic: nn.Module, actor_reg: float) -> torch.Tensor:
    """Eq 7, the deterministic policy gradient of MADDPG (and ATMA), as one loss per learner: ``(n,)``.

    Learner i's loss is ``-mean_B Q_i(o, a_1..a_i..a_n) + actor_reg * mean(logits_i^2)`` where ``a_i`` is
    :func:`gumbel_softmax_action` of its own ``logits[i]`` ``(n, B, A)`` (so the gradient reaches agent i's
    policy) and every other ``a_j`` is the replay buffer's, ``buffer_act`` ``(n or 1, B, n, A)``. ``q_of``
    maps the joint actions ``(n, B, n, A)`` to ``Q_i`` ``(n, B)``; with ``buffer_act=None`` it gets the own
    actions ``a_i`` ``(n, B, A)`` alone and takes the others from the buffer itself. The ``critic`` it uses is
    frozen meanwhile, so only the actors receive gradients. The ``1e-3 * mean(logits^2)`` term is the
    original MADDPG code's.
    """
    n = logits.shape[0]
    a_new = gumbel_softmax_action(logits)
    if buffer_act is None:  # q_of splices learner i's own action into its input itself
        acts = a_new
    else:
        mine = torch.eye(n, dtype=torch.bool).reshape(n, 1, n, 1)
        acts = torch.where(mine, a_new.unsqueeze(2), buffer_act)
    set_requires_grad(critic, False)
    q_pi = q_of(acts)
    set_requires_grad(critic, True)
    return -q_pi.mean(dim=1) + actor_reg * (logits**2).mean(dim=(1, 2))


@torch.no_grad()
def sample_actions(logits: torch.Tensor) -> torch.Tensor:
    """Integer actions sampled from ``softmax(logits)`` (Gumbel-max, same noise source as eq 7's)."""
    return (logits + gumbel_noise(logits)).argmax(dim=-1)  # F.gumbel_softmax(logits, hard=True)'s sample


@torch.no_grad()
def greedy_actions(logits: torch.Tensor) -> torch.Tensor:
    """Integer actions ``argmax(logits)``."""
    return logits.argmax(dim=-1)
