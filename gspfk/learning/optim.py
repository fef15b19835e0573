"""Muon for the hidden weight matrices, AdamW for everything else, in one optimiser.

Muon (Jordan et al., 2024; ``torch.optim.Muon``) replaces a 2-D weight's momentum ``M`` by its
orthogonalisation before the step:

.. math::

    B \\leftarrow \\mu B + (1 - \\mu) G,\\quad U = \\mathrm{NS}_5\\big((1 - \\mu) G + \\mu B\\big)
    \\approx U_M V_M^T,\\quad W \\leftarrow (1 - \\eta\\lambda) W - 0.2 \\sqrt{\\max(A, B)}\\, \\eta\\, U

(Nesterov momentum; ``NS_5`` five quintic Newton-Schulz iterations; the factor ``0.2 sqrt(max(A, B))``
of an ``A x B`` weight is torch's ``adjust_lr_fn="match_rms_adamw"``, which gives the update the
RMS of an AdamW update, so one learning rate and schedule serve both kinds of parameter).

Why not ``torch.optim.Muon`` itself: it runs the Newton-Schulz iterations in bfloat16, which CPUs
without bfloat16 units emulate. On the project's 2-core machine that made a training step of the
strong model much slower than in float32. Given bfloat16, the iteration here is torch's
bit for bit (``tests/test_optim.py``). And an LR schedule needs one optimiser, so the AdamW half lives in the
same class (the standard decoupled AdamW update, also held to ``torch.optim.AdamW`` by the tests).

What goes where (:func:`muon_parameter_groups`): 2-D weights with both sides >= 32 (hidden layers)
take Muon; input and output layers, biases, norms, and the graph networks' 3-D weights take AdamW.
The optimiser ``"muon-stacked"`` of :mod:`gspfk.learning.config` also gives Muon those 3-D stacks
(``(K, A, B)``: one orthogonalisation per matrix ``W_k``).
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["NS_COEFFICIENTS", "MuonWithAdamW", "muon_parameter_groups", "newton_schulz_orthogonalize"]

#: quintic Newton-Schulz coefficients (torch.optim.Muon's defaults)
NS_COEFFICIENTS = (3.4445, -4.7750, 2.0315)


def newton_schulz_orthogonalize(G: torch.Tensor, steps: int = 5, eps: float = 1e-7) -> torch.Tensor:
    """``(A, B) -> (A, B)``, or a stack ``(K, A, B) -> (K, A, B)`` matrix by matrix: ``U V^T`` of
    ``G = U S V^T``, approximately (singular values land in ~[0.5, 1.5], which Muon tolerates), by
    ``steps`` quintic Newton-Schulz iterations in ``G``'s dtype (float32 for float32 weights)."""
    if G.ndim not in (2, 3):
        shape = tuple(G.shape)
        raise ValueError(f"Newton-Schulz orthogonalises matrices (A, B) or stacks (K, A, B), got shape {shape}")
    a, b, c = NS_COEFFICIENTS
    tall = G.shape[-2] > G.shape[-1]
    X = G.mT if tall else G  # iterate on the smaller Gram matrix
    if G.ndim == 2:
        X = X / X.norm().clamp_min(eps)  # spectral norm <= Frobenius norm <= 1
        for _ in range(steps):
            gram = X @ X.T
            X = torch.addmm(X, torch.addmm(gram, gram, gram, beta=b, alpha=c), X, beta=a)
    else:
        X = X / X.norm(dim=(-2, -1), keepdim=True).clamp_min(eps)
        for _ in range(steps):
            gram = X @ X.mT
            X = torch.baddbmm(X, torch.baddbmm(gram, gram, gram, beta=b, alpha=c), X, beta=a)
    return X.mT if tall else X


def muon_parameter_groups(model: nn.Module, min_side: int = 32, stacked: bool = False) -> list[dict]:
    """Two parameter groups: ``use_muon=True`` for 2-D weights with both sides >= ``min_side``,
    ``use_muon=False`` for the rest (either may be empty). ``stacked=True`` also gives Muon the 3-D
    stacks of such matrices, ``(K, A, B)``, each orthogonalised on its own: the per-term weights of
    the graph convolutions (``SemGConv.W``, ``ChebGConv.weight``), which are GCT-FKP's hidden layers."""

    def hidden(p):
        if p.ndim == 2 or (stacked and p.ndim == 3):
            return min(p.shape[-2:]) >= min_side
        return False

    muon, rest = [], []
    for p in model.parameters():
        if p.requires_grad:
            (muon if hidden(p) else rest).append(p)
    return [{"params": muon, "use_muon": True}, {"params": rest, "use_muon": False}]


class MuonWithAdamW(torch.optim.Optimizer):
    """Muon on the groups with ``use_muon=True``, AdamW on the others (module docstring).

    Args:
        params: parameter groups, each with ``use_muon`` (e.g. :func:`muon_parameter_groups`).
        lr: learning rate of both (Muon's is scaled per weight to AdamW's RMS).
        weight_decay: decoupled weight decay of both.
        momentum: Muon's momentum (Nesterov).
        betas, eps: AdamW's.
        ns_steps: Newton-Schulz iterations.
    """

    def __init__(self, params, lr=1e-3, weight_decay=0.0, momentum=0.95, betas=(0.9, 0.999), eps=1e-8, ns_steps=5):
        if not lr > 0:
            raise ValueError(f"lr must be positive, got {lr}")
        if not 0 <= momentum < 1:
            raise ValueError(f"momentum must be in [0, 1), got {momentum}")
        defaults = dict(lr=lr, weight_decay=weight_decay, momentum=momentum, betas=betas, eps=eps, ns_steps=ns_steps)
        super().__init__(params, defaults)
        for group in self.param_groups:
            if "use_muon" not in group:
                raise ValueError("every parameter group needs use_muon=True or False (see muon_parameter_groups)")
            if group["use_muon"] and any(p.ndim not in (2, 3) for p in group["params"]):
                raise ValueError("Muon groups take 2-D weights (or 3-D stacks of them) only")

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            lr, wd = group["lr"], group["weight_decay"]
            adamw = []  # (one multi-tensor update for the whole group: ~100 small tensors in GCT-FKP)
            for p in group["params"]:
                if p.grad is None:
                    continue
                g, state = p.grad, self.state[p]
                if group["use_muon"]:
                    mu = group["momentum"]
                    if not state:
                        state["momentum_buffer"] = torch.zeros_like(p)
                    buf = state["momentum_buffer"]
                    buf.lerp_(g, 1 - mu)
                    update = newton_schulz_orthogonalize(g.lerp(buf, mu), group["ns_steps"])
                    p.mul_(1 - lr * wd).add_(update, alpha=-lr * 0.2 * math.sqrt(max(p.shape[-2:])))
                else:
                    adamw.append(p)
            if adamw:
                self._adamw_step(group, adamw)
        return loss

    def _adamw_step(self, group: dict, params: list[torch.Tensor]) -> None:
        """The decoupled AdamW update of ``params`` (all with gradients), with torch's multi-tensor
        (``_foreach``) kernels: one call per operation for the whole group. Per-tensor Python calls
        made the AdamW half of a GCT-FKP step cost 16 ms at batch 128 on 2 cores (a sixth of the
        network's forward and backward)."""
        lr, wd, eps = group["lr"], group["weight_decay"], group["eps"]
        b1, b2 = group["betas"]
        states = [self.state[p] for p in params]
        for p, state in zip(params, states, strict=True):
            if not state:
                state["step"] = 0
                state["exp_avg"] = torch.zeros_like(p)
                state["exp_avg_sq"] = torch.zeros_like(p)
            state["step"] += 1
        grads = [p.grad for p in params]
        m = [s["exp_avg"] for s in states]
        v = [s["exp_avg_sq"] for s in states]
        steps = [s["step"] for s in states]
        torch._foreach_lerp_(m, grads, 1 - b1)
        torch._foreach_mul_(v, b2)
        torch._foreach_addcmul_(v, grads, grads, value=1 - b2)
        denom = torch._foreach_div(v, [1 - b2**t for t in steps])
        torch._foreach_sqrt_(denom)
        torch._foreach_add_(denom, eps)
        if wd:
            torch._foreach_mul_(params, 1 - lr * wd)
        torch._foreach_addcdiv_(params, m, denom, [-lr / (1 - b1**t) for t in steps])
