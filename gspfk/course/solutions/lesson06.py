"""Reference solutions for lesson 06 (GCT-FKP, the network: eqs. (7)-(15)).

Every function here is written from the paper's equations with plain tensor operations; the tests
check each one against gspfk's layer (:mod:`gspfk.nn.layers`) with the same weights.
"""

from __future__ import annotations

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


def chebgac_fuse(
    y1: torch.Tensor, y2: torch.Tensor, y3: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor
) -> torch.Tensor:
    """ChebGAC's multiscale fusion, eqs. (10)-(12).

    ``y1, y2, y3 (B, N, C)`` the 1-, 2- and 3-hop branch outputs; ``weight (C, 3 C)`` and
    ``bias (C,)`` as a ``torch.nn.Linear(3 C, C)`` stores them -> ``(B, N, C)``:
    ``ReLU(Y W^T + b + Y_1 * Y_2 + Y_2 * Y_3)`` with ``Y = [Y_1 | Y_2 | Y_3]`` per vertex.
    """
    y = torch.cat([y1, y2, y3], dim=-1)  # eq. (10): concatenation along the channels
    z0 = y @ weight.T + bias  # eq. (11): Z0 = Y W, the same W at every vertex
    z1 = y1 * y2  # eq. (11): neighbouring scales multiplied elementwise
    z2 = y2 * y3
    return torch.relu(z0 + z1 + z2)  # eq. (12): sigma after the sum


def semgconv_softmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The masked softmax rho(M (x) A) of SemGConv, eq. (13).

    ``logits (N, N)`` the learnable M (any values outside the mask), ``mask (N, N)`` bool, True on
    the edges and the diagonal -> ``(N, N)``: row i is a softmax over the j with ``mask[i, j]``,
    zero elsewhere, so every row sums to 1 over the neighbours of i (and i itself).
    """
    masked = logits.masked_fill(~mask, float("-inf"))  # exp(-inf) = 0: non-edges get no weight
    return torch.softmax(masked, dim=-1)  # over j, the neighbours a vertex i listens to


def lam_normalized_adjacency(adjacency: torch.Tensor) -> torch.Tensor:
    """LAM-GConv's renormalised adjacency, eq. (15).

    ``adjacency (N, N)`` the learnable A (non-negative, no self loops, not necessarily symmetric)
    -> ``D^-1/2 (A + I) D^-1/2`` with ``D^ = D + I`` the diagonal of the row sums of ``A + I``.
    """
    A_hat = adjacency + torch.eye(adjacency.shape[-1], dtype=adjacency.dtype, device=adjacency.device)
    d = A_hat.sum(-1).rsqrt()  # row sums of A + I: the degree D plus the self loop
    return d[:, None] * A_hat * d[None, :]
