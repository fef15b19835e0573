"""Reference solutions for lesson 03 (the prism graph, eqs. (6)-(9), for the paper's six legs and
for a prism of any number of legs)."""

from __future__ import annotations

import math

import torch


def two_hop_pairs() -> set[tuple[int, int]]:
    """The 24 vertex pairs ``(i, j)``, ``i < j`` (0-based: A_1..A_6 = 0..5, B_1..B_6 = 6..11), at
    graph distance exactly 2 on the 18-edge prism: found by breadth-first search from every vertex."""
    dist = hop_distances(prism_adjacency(6))
    return {(i, j) for i in range(12) for j in range(i + 1, 12) if dist[i, j] == 2}


def hop_distances(A: torch.Tensor) -> torch.Tensor:
    """``(n, n)`` long hop distances of the graph with 0/1 adjacency ``A`` (-1 if unreachable)."""
    n = A.shape[0]
    adj = (A != 0) & ~torch.eye(n, dtype=torch.bool)
    dist = torch.full((n, n), -1, dtype=torch.long)
    reached = torch.eye(n, dtype=torch.bool)
    dist[reached], frontier, d = 0, reached.clone(), 0
    while frontier.any():
        d += 1
        frontier = ((frontier.double() @ adj.double()) > 0) & ~reached  # one more hop, not seen yet
        dist[frontier] = d
        reached |= frontier
    return dist


def prism_adjacency(n: int) -> torch.Tensor:
    """``(2n, 2n)`` float64 adjacency of the n-leg prism: A_1..A_n = 0..n-1, B_1..B_n = n..2n-1;
    the n legs (i, i + n) and the two n-gons (i, i + 1 mod n), (n + i, n + (i + 1 mod n))."""
    A = torch.zeros(2 * n, 2 * n, dtype=torch.float64)
    for i in range(n):
        for a, b in [(i, i + n), (i, (i + 1) % n), (n + i, n + (i + 1) % n)]:
            A[a, b] = A[b, a] = 1.0
    return A


def prism_k_hop_adjacency(n: int, k: int) -> torch.Tensor:
    """Eq. (9) on the n-leg prism: ``[A~_k]_ij = 1`` where ``dist(v_i, v_j)`` is ``k`` or 0, else 0;
    ``(2n, 2n)`` float64. (In closed form: dist = cyclic ring distance + 1 if one end is on each n-gon.)"""
    dist = hop_distances(prism_adjacency(n))
    return ((dist == k) | (dist == 0)).to(torch.float64)


def message_leg_by_leg(hinge_points_mm: torch.Tensor, legs_mm: torch.Tensor) -> torch.Tensor:
    """Eq. (6) for an n-leg platform whose hinge points are listed leg by leg: row ``2i`` is
    ``A_{i+1}``, row ``2i + 1`` is ``B_{i+1}``, ``(2n, 3)`` mm; ``legs_mm (n,)``. Returns ``(2n, 3)``
    in the same order: (the vertex's leg, the ring edge to the previous vertex of its n-gon, the ring
    edge to the next one), the ring neighbours of row ``2i + s`` being rows ``2(i -+ 1 mod n) + s``."""
    n = legs_mm.shape[0]
    rows = []
    for v in range(2 * n):
        i, side = divmod(v, 2)
        prev, nxt = 2 * ((i - 1) % n) + side, 2 * ((i + 1) % n) + side
        e_prev = torch.linalg.norm(hinge_points_mm[v] - hinge_points_mm[prev])
        e_next = torch.linalg.norm(hinge_points_mm[v] - hinge_points_mm[nxt])
        rows.append(torch.stack([legs_mm[i], e_prev, e_next]))
    return torch.stack(rows)


def prism_mu_min(n: int) -> float:
    """The smallest eigenvalue of the n-leg prism's adjacency, ``min_j 2 cos(2 pi j / n) - 1``."""
    return -3.0 if n % 2 == 0 else -1.0 - 2.0 * math.cos(math.pi / n)


def prism_lambda_max(n: int, self_loops: bool) -> float:
    """lambda_max of eq. (7)'s ``L = I - D^-1/2 A D^-1/2`` for the n-leg prism (``A + I`` where
    ``self_loops``). The prism is an n-cycle times an edge: the eigenvalues of its adjacency are
    ``2 cos(2 pi j / n) +- 1``, smallest ``-3`` for even n and ``-1 - 2 cos(pi / n)`` for odd n; the
    graph is 3-regular (4 with the loop), so ``lambda = 1 - mu / 3`` (``1 - (mu + 1) / 4``)."""
    mu_min = prism_mu_min(n)
    return 1.0 - (mu_min + 1.0) / 4.0 if self_loops else 1.0 - mu_min / 3.0


def chebyshev_spectrum(L_tilde: torch.Tensor, K: int) -> torch.Tensor:
    """``(K, n)``: entry ``[k, j]`` is the eigenvalue of ``T_k(L~)`` on the j-th eigenvector of ``L~``
    (``eigvalsh`` order, ascending ``lambda_j``): ``T_k(lambda_j)``, as ``T_k(L~) = U T_k(Lambda) U^T``.
    By the recurrence on the eigenvalues (no arccos, so a lambda a hair beyond 1 does no harm)."""
    lam = torch.linalg.eigvalsh(L_tilde)
    T = [torch.ones_like(lam), lam]
    for _ in range(2, K):
        T.append(2 * lam * T[-1] - T[-2])
    return torch.stack(T[:K])
