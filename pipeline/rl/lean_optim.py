"""The optimiser's side of a lean PPO minibatch step: Adam and gradient clipping, fewer calls.

:func:`pipeline.rl.train.ppo_update` makes 470 Adam steps per ``configs/paper.yaml``
batch on networks of a few hundred parameters, where ``torch.optim.Adam.step`` and
``nn.utils.clip_grad_norm_`` spend most of their time in Python around a handful of
foreach kernels. Here the same kernels run on the same tensors in the same order
(torch 2.13's ``_multi_tensor_adam``, non-capturable branch, and ``clip_grad_norm_``'s
foreach path), so parameters, gradients and the optimiser state come out bit for bit
as with the stock calls; anything outside the plain configuration
:func:`pipeline.rl.train.make_optimizer` builds takes the stock calls.
``tests/pipeline/rl/test_ppo_update_reference.py`` holds the update to stock Adam and
``clip_grad_norm_``.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.optim import optimizer as _optimizer_module

_PLAIN = {"amsgrad": False, "maximize": False, "capturable": False, "differentiable": False,
          "foreach": True}


class AdamSteps:
    """Steps of a plain foreach ``torch.optim.Adam`` on its own state (see the module doc).

    Built at the start of an update (the learning rates are read then); ``step()`` is
    ``optimizer.step()``: the stock call whenever the lean one does not apply (a state
    not created yet, a parameter without gradient, hooks, another configuration).
    """

    def __init__(self, optimizer: torch.optim.Optimizer):
        self.optimizer = optimizer
        self.plain = _plain_adam(optimizer)
        self.ready = False
        self.params: list[torch.Tensor] = [p for g in optimizer.param_groups for p in g["params"]]

    def _prepare(self) -> bool:
        """Read the state once it exists: lists of tensors, step counts, learning rates."""
        state = self.optimizer.state
        if not all(p in state and "step" in state[p] for p in self.params):
            return False
        group = self.optimizer.param_groups[0]
        self.beta1, self.beta2 = group["betas"]
        self.eps = group["eps"]
        self.lrs = [g["lr"] for g in self.optimizer.param_groups for _ in g["params"]]
        self.steps = [state[p]["step"] for p in self.params]
        self.exp_avgs = [state[p]["exp_avg"] for p in self.params]
        self.exp_avg_sqs = [state[p]["exp_avg_sq"] for p in self.params]
        if not all(s.is_cpu and s.dtype == torch.float32 and s.ndim == 0 for s in self.steps):
            return False
        self.counts = [s.item() for s in self.steps]
        self.one = torch.tensor(1.0, device="cpu")
        self.ready = True
        return True

    def step(self) -> None:
        """One Adam step (the stock ``optimizer.step()`` where the lean one does not apply)."""
        if (not self.plain or any(p.grad is None for p in self.params) or _has_hooks(
                self.optimizer) or (not self.ready and not self._prepare())):
            self.optimizer.step()
            self.ready = False  # re-read the state (it may just have been created)
            return
        with torch.no_grad():
            self._lean_step()

    def _lean_step(self) -> None:
        # torch.optim.adam._multi_tensor_adam (torch 2.13), non-capturable, no weight decay,
        # no amsgrad, not maximize: the same foreach calls over every group's tensors at once
        # (each foreach op is elementwise per tensor, so grouping does not change a bit).
        grads = [p.grad for p in self.params if p.grad is not None]  # all of them (step())
        beta1, beta2 = self.beta1, self.beta2
        torch._foreach_add_(self.steps, self.one, alpha=1.0)
        self.counts = [c + 1.0 for c in self.counts]
        torch._foreach_lerp_(self.exp_avgs, grads, 1 - beta1)
        torch._foreach_mul_(self.exp_avg_sqs, beta2)
        torch._foreach_addcmul_(self.exp_avg_sqs, grads, grads, 1 - beta2)
        bias_correction1 = [1 - beta1 ** c for c in self.counts]
        bias_correction2 = [1 - beta2 ** c for c in self.counts]
        step_size = [(lr / bc) * -1 for lr, bc in zip(self.lrs, bias_correction1, strict=True)]
        bias_correction2_sqrt = [bc**0.5 for bc in bias_correction2]
        exp_avg_sq_sqrt = torch._foreach_sqrt(self.exp_avg_sqs)
        torch._foreach_div_(exp_avg_sq_sqrt, bias_correction2_sqrt)
        torch._foreach_add_(exp_avg_sq_sqrt, self.eps)
        torch._foreach_addcdiv_(self.params, self.exp_avgs, exp_avg_sq_sqrt, step_size)


def _plain_adam(optimizer: torch.optim.Optimizer) -> bool:
    """Exactly ``torch.optim.Adam``, foreach, on dense CPU float32 parameters, groups alike."""
    if type(optimizer) is not torch.optim.Adam or not optimizer.param_groups:
        return False
    first = optimizer.param_groups[0]
    for group in optimizer.param_groups:
        if any(group.get(k) != v for k, v in _PLAIN.items()) or group.get("fused") \
                or group["weight_decay"] != 0 or not isinstance(group["lr"], float) \
                or group["betas"] != first["betas"] or group["eps"] != first["eps"] \
                or not all(isinstance(b, float) for b in group["betas"]):
            return False
        if not all(p.is_cpu and p.dtype == torch.float32 and p.layout == torch.strided
                   for p in group["params"]):
            return False
    return True


def _has_hooks(optimizer: torch.optim.Optimizer) -> bool:
    return bool(optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks
                or _optimizer_module._global_optimizer_pre_hooks
                or _optimizer_module._global_optimizer_post_hooks)


def clip_grad_norm(params: list[torch.Tensor], max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_(params, max_norm)`` (2-norm), its foreach path's own calls.

    Falls back to the stock call unless every gradient is a dense CPU float32 tensor.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads or not all(g.is_cpu and g.dtype == torch.float32 and g.layout == torch.strided
                            for g in grads):
        nn.utils.clip_grad_norm_(params, max_norm)
        return
    with torch.no_grad():
        norms = torch._foreach_norm(grads, 2.0)
        total_norm = torch.linalg.vector_norm(torch.stack(list(norms)), 2.0)
        clip_coef = float(max_norm) / (total_norm + 1e-6)
        clip_coef_clamped = torch.clamp(clip_coef, max=1.0)
        torch._foreach_mul_(grads, clip_coef_clamped)
