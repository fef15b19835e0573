"""Reference solutions for lesson 06 (GCT-FKP, the network: eqs. (7)-(15)).

Every function here is written from the paper's equations with plain tensor operations; the tests
check each one against gspfk's layer (:mod:`gspfk.nn.layers`) with the same weights where gspfk
has one, and against the property the exercise asks for where it has none.
"""

from __future__ import annotations

import math

import torch


def cheb_gconv(x: torch.Tensor, adjacency: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """One ChebGConv layer, eqs. (7)-(8), with one weight matrix per Chebyshev term.

    ``x (B, N, C_in)``, ``adjacency (N, N)`` symmetric, non-negative (self loops allowed, every
    vertex with a neighbour), ``weight (K, C_in, C_out)``, ``bias (C_out,)`` -> ``(B, N, C_out)``:
    ``sum_{k=0}^{K-1} T_k(L~) X W_k + b`` with ``L~ = 2 L / lambda_max - I`` and
    ``L = I - D^{-1/2} A D^{-1/2}``, lambda_max computed from L.
    """
    n = adjacency.shape[-1]
    eye = torch.eye(n, dtype=x.dtype, device=x.device)
    A = adjacency.to(x.dtype)
    d = A.sum(-1).rsqrt()
    L = eye - d[:, None] * A * d[None, :]  # eq. (7), left
    L_tilde = 2.0 * L / torch.linalg.eigvalsh(L).max() - eye  # eq. (7), right: spectrum in [-1, 1]
    T_prev, T = eye, L_tilde  # T_0 = I, T_1 = L~
    out = x @ weight[0]  # the k = 0 term: T_0 X W_0 = X W_0
    for k in range(1, weight.shape[0]):
        out = out + T @ (x @ weight[k])  # (N, N) @ (B, N, C_out) broadcasts over the batch
        T_prev, T = T, 2.0 * L_tilde @ T - T_prev  # T_{k+1} = 2 L~ T_k - T_{k-1}
    return out + bias


def semgconv_softmax(logits: torch.Tensor, mask: torch.Tensor, temperature: float) -> torch.Tensor:
    """The masked softmax rho(M (x) A) of SemGConv, eq. (13), with a temperature, for batches.

    ``logits (..., N, N)`` and ``mask (..., N, N)`` bool (True on the edges and the diagonal), their
    batch axes broadcast against each other (one set of logits for many graphs, or many for one),
    ``temperature > 0`` -> the broadcast shape: row i is a softmax of ``m_ij / temperature`` over
    the j with ``mask[..., i, j]``, zero elsewhere.
    """
    scaled = logits / temperature
    masked = torch.where(mask, scaled, torch.full_like(scaled, float("-inf")))  # broadcasts both ways
    return torch.softmax(masked, dim=-1)  # over j, the last axis, whatever the batch axes


def masked_attention(
    x: torch.Tensor,
    qkv_weight: torch.Tensor,
    qkv_bias: torch.Tensor,
    out_weight: torch.Tensor,
    out_bias: torch.Tensor,
    heads: int,
    mask: torch.Tensor,
) -> torch.Tensor:
    """Multi-head self-attention, eq. (14), restricted to a graph: vertex i attends only to the j
    with ``mask[i, j]``.

    ``x (B, N, C)``; ``qkv_weight (3C, C)``, ``qkv_bias (3C,)``, ``out_weight (C, C)``,
    ``out_bias (C,)`` as ``torch.nn.Linear`` stores them (Q, K, V are the consecutive thirds of the
    3C outputs, each split into ``heads`` blocks of ``C // heads`` consecutive channels); ``mask (N, N)``
    bool, the diagonal True -> ``(B, N, C)``.
    """
    B, N, C = x.shape
    d = C // heads
    q, k, v = (x @ qkv_weight.T + qkv_bias).split(C, dim=-1)
    q, k, v = (t.reshape(B, N, heads, d).transpose(1, 2) for t in (q, k, v))  # (B, heads, N, d)
    scores = q @ k.transpose(-1, -2) / math.sqrt(d)  # (B, heads, N, N): row i = query i
    scores = scores.masked_fill(~mask, float("-inf"))  # before the softmax, as in eq. (13)
    H = (torch.softmax(scores, dim=-1) @ v).transpose(1, 2).reshape(B, N, C)  # heads concatenated
    return H @ out_weight.T + out_bias


def renorm_fixed_vector(adjacency: torch.Tensor) -> torch.Tensor:
    """The positive unit vector v with ``D^-1/2 (A + I) D^-1/2 v = v`` (eq. (15)'s operator, ``D^``
    the row sums of ``A + I``) for a weighted directed graph ``adjacency (N, N)`` (non-negative, no
    self loops, strongly connected) -> ``(N,)``.

    Closed form: ``v = sqrt(d) / |sqrt(d)|`` with ``d`` the row sums of ``A + I``, since
    ``D^-1/2 A^ D^-1/2 D^1/2 1 = D^-1/2 A^ 1 = D^-1/2 d = sqrt(d)``; symmetry is never used.
    """
    eye = torch.eye(adjacency.shape[-1], dtype=adjacency.dtype, device=adjacency.device)
    v = (adjacency + eye).sum(-1).sqrt()
    return v / v.norm()
