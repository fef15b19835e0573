"""Reference solutions for lesson 03 (the prism graph, eqs. (6)-(9))."""

from __future__ import annotations

import torch


def two_hop_pairs() -> set[tuple[int, int]]:
    """The 24 vertex pairs ``(i, j)``, ``i < j`` (0-based: A_1..A_6 = 0..5, B_1..B_6 = 6..11), at
    graph distance exactly 2 on the 18-edge prism: found by breadth-first search from every vertex."""
    edges = [(i, i + 6) for i in range(6)] + [(i, (i + 1) % 6) for i in range(6)]
    edges += [(6 + i, 6 + (i + 1) % 6) for i in range(6)]
    neighbours = {v: set() for v in range(12)}
    for i, j in edges:
        neighbours[i].add(j)
        neighbours[j].add(i)
    pairs = set()
    for s in range(12):
        dist, frontier = {s: 0}, [s]
        while frontier:
            nxt = []
            for v in frontier:
                for w in neighbours[v]:
                    if w not in dist:
                        dist[w] = dist[v] + 1
                        nxt.append(w)
            frontier = nxt
        pairs |= {(min(s, t), max(s, t)) for t, d in dist.items() if d == 2}
    return pairs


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


def k_hop_adjacency(A: torch.Tensor, k: int) -> torch.Tensor:
    """Eq. (9): ``[A~_k]_ij = 1`` where ``dist(v_i, v_j)`` is ``k`` or 0 (the self-loop), else 0.
    ``A (n, n)`` 0/1 float64 -> ``(n, n)`` float64."""
    dist = hop_distances(A)
    return ((dist == k) | (dist == 0)).to(torch.float64)


def graph_message(points_mm: torch.Tensor, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """Eq. (6): ``(12, 3)`` mm from the home hinge points ``(12, 3)`` (A_1..A_6, B_1..B_6) and the
    current leg lengths ``(6,)``. Row v: (its leg, the ring edge to the previous vertex of its
    hexagon, the ring edge to the next one), cyclic within each hexagon."""
    rows = []
    for v in range(12):
        ring = 6 * (v // 6)  # 0 for the base hexagon, 6 for the top one
        prev, nxt = ring + (v - ring - 1) % 6, ring + (v - ring + 1) % 6
        e_prev = torch.linalg.norm(points_mm[v] - points_mm[prev])
        e_next = torch.linalg.norm(points_mm[v] - points_mm[nxt])
        rows.append(torch.stack([leg_lengths_mm[v % 6], e_prev, e_next]))
    return torch.stack(rows)


def scaled_laplacian(A: torch.Tensor) -> torch.Tensor:
    """Eq. (7): ``L = I - D^{-1/2} A D^{-1/2}``, ``L~ = 2 L / lambda_max(L) - I``; ``(n, n)`` float64."""
    d_inv_sqrt = A.sum(-1).rsqrt()
    L = torch.eye(A.shape[0], dtype=A.dtype) - d_inv_sqrt[:, None] * A * d_inv_sqrt[None, :]
    lambda_max = torch.linalg.eigvalsh(L).max()
    return 2.0 * L / lambda_max - torch.eye(A.shape[0], dtype=A.dtype)


def chebyshev_terms(L_tilde: torch.Tensor, K: int) -> torch.Tensor:
    """Eq. (8)'s ``T_0(L~) .. T_{K-1}(L~)``, ``(K, n, n)``: ``T_0 = I``, ``T_1 = L~``,
    ``T_k = 2 L~ T_{k-1} - T_{k-2}`` (matrix products)."""
    T = [torch.eye(L_tilde.shape[0], dtype=L_tilde.dtype), L_tilde]
    for _ in range(2, K):
        T.append(2 * L_tilde @ T[-1] - T[-2])
    return torch.stack(T[:K])
