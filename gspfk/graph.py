"""The 12-vertex, 18-edge GSP graph of section 3.1, k-hop adjacencies and Chebyshev Laplacians.

Vertices 0..5 are the base hinge points A_1..A_6 and 6..11 the top hinge points B_1..B_6 (see
:mod:`gspfk.geometry`); the edges are the 6 legs and the two hexagons, so the graph is a hexagonal
prism: from every vertex 3, 4, 3 and 1 vertices lie at graph distance 1, 2, 3 and 4.

A fact the paper does not mention: the 2-hop graph of eq. (9) on its own is *disconnected*: it
splits the prism into {A_1, A_3, A_5, B_2, B_4, B_6} and {A_2, A_4, A_6, B_1, B_3, B_5}, so its
Laplacian has a double zero eigenvalue. ChebGAC still mixes the halves through its 1- and 3-hop
branches.

The graph-geometric message ``X`` of eq. (6) lives here too, beside the graph it is a signal on:
one row per vertex (A_1..A_6, then B_1..B_6) and three columns, in this fixed order:

0. ``l_xy1``: the current length of the leg through that vertex (eq. (3), mm; the variable),
1. ``l_xy2``: the constant length of the ring edge to the *previous* vertex of its hexagon
   (A_i - A_{i-1}, resp. B_i - B_{i-1}, cyclic),
2. ``l_xy3``: the constant length of the ring edge to the *next* vertex (A_i - A_{i+1}, ...).

All functions return fresh float64 tensors by default; modules register them as buffers once.
"""

from __future__ import annotations

import torch

from .geometry import GSPGeometry
from .ik import broadcast_shapes, check_leg_lengths

__all__ = [
    "NUM_VERTICES",
    "adjacency",
    "chebyshev_polynomials",
    "edges",
    "graph_geometric_message",
    "hinge_message",
    "k_hop_adjacency",
    "normalized_laplacian",
    "scaled_laplacian",
    "shortest_path_distances",
]

NUM_VERTICES = 12


def edges() -> list[tuple[int, int]]:
    """The 18 undirected edges (legs, base ring, top ring)."""
    return GSPGeometry.edges()


def adjacency(self_loops: bool = False, dtype=torch.float64, device=None) -> torch.Tensor:
    """``(12, 12)`` symmetric 0/1 adjacency of the physical graph, optionally with self-loops."""
    A = torch.zeros(NUM_VERTICES, NUM_VERTICES, dtype=dtype, device=device)
    for i, j in edges():
        A[i, j] = A[j, i] = 1
    if self_loops:
        A = A + torch.eye(NUM_VERTICES, dtype=dtype, device=device)
    return A


def shortest_path_distances(A: torch.Tensor | None = None) -> torch.Tensor:
    """``(n, n)`` long tensor of hop distances (breadth-first, by repeated frontier expansion);
    -1 for unreachable pairs. Defaults to the physical graph."""
    if A is None:
        A = adjacency()
    n = A.shape[0]
    adj = (A != 0) & ~torch.eye(n, dtype=torch.bool, device=A.device)
    dist = torch.full((n, n), -1, dtype=torch.long, device=A.device)
    reached = torch.eye(n, dtype=torch.bool, device=A.device)
    frontier = reached.clone()
    dist[reached] = 0
    d = 0
    while frontier.any():
        d += 1
        nxt = ((frontier.double() @ adj.double()) > 0) & ~reached
        dist[nxt] = d
        reached |= nxt
        frontier = nxt
    return dist


def k_hop_adjacency(k: int, dtype=torch.float64, device=None) -> torch.Tensor:
    """Self-loop k-hop adjacency of eq. (9): ``[A_k]_ij = 1`` if ``dist(v_i, v_j)`` is ``k`` or 0.

    Args:
        k: hop distance, >= 1 (the paper uses 1, 2, 3).
    """
    if int(k) != k or k < 1:
        raise ValueError(f"k must be a positive integer, got {k!r}")
    dist = shortest_path_distances()
    return ((dist == k) | (dist == 0)).to(dtype=dtype, device=device)


def normalized_laplacian(A: torch.Tensor) -> torch.Tensor:
    """``L = I - D^{-1/2} A D^{-1/2}`` of eq. (7). Isolated vertices get ``L_ii = 1``."""
    deg = A.sum(-1)
    dinv = torch.where(deg > 0, deg.clamp_min(1e-300).rsqrt(), torch.zeros_like(deg))
    return torch.eye(A.shape[0], dtype=A.dtype, device=A.device) - dinv[:, None] * A * dinv[None, :]


def scaled_laplacian(A: torch.Tensor, lambda_max: float | None = None) -> torch.Tensor:
    """``L~ = 2 L / lambda_max - I`` of eq. (7), with ``lambda_max`` the largest eigenvalue of L
    (computed, not assumed to be 2, unless given). Its spectrum lies in [-1, 1]."""
    L = normalized_laplacian(A)
    if lambda_max is None:
        lambda_max = float(torch.linalg.eigvalsh(L.double()).max())
    return 2.0 * L / lambda_max - torch.eye(A.shape[0], dtype=A.dtype, device=A.device)


def chebyshev_polynomials(L_tilde: torch.Tensor, K: int) -> torch.Tensor:
    """``(K, n, n)``: T_0 .. T_{K-1} of eq. (8), ``T_k = 2 L~ T_{k-1} - T_{k-2}``.

    ``K`` counts terms, as in the sum ``k = 0 .. K-1`` of eq. (8): the paper's "2nd order"
    ChebGConv is K = 2, i.e. T_0 and T_1 (the authors' code sums T_0..T_2, which we do not follow).
    """
    if K < 1:
        raise ValueError(f"K must be >= 1, got {K}")
    n = L_tilde.shape[0]
    T = [torch.eye(n, dtype=L_tilde.dtype, device=L_tilde.device)]
    if K > 1:
        T.append(L_tilde)
    for _ in range(2, K):
        T.append(2 * L_tilde @ T[-1] - T[-2])
    return torch.stack(T)


# ---------------------------------------------------------------------------- eq. (6)
def graph_geometric_message(geom: GSPGeometry, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """The graph-geometric message of eq. (6).

    Args:
        geom: the platform (its constant ring edges fill columns 1 and 2).
        leg_lengths_mm: ``(..., 6)`` leg lengths, mm.

    Returns:
        ``(..., 12, 3)`` mm, rows A_1..A_6, B_1..B_6; columns (leg length, edge to the previous ring
        vertex, edge to the next ring vertex), see the module docstring.
    """
    check_leg_lengths(leg_lengths_mm)
    g = geom.to(dtype=leg_lengths_mm.dtype, device=leg_lengths_mm.device)
    base_next, top_next = g.base_edge_lengths_mm, g.top_edge_lengths_mm  # edge i -> i+1
    const = torch.stack(
        [
            torch.cat([base_next.roll(1, 0), top_next.roll(1, 0)]),  # edge to previous vertex
            torch.cat([base_next, top_next]),  # edge to next vertex
        ],
        dim=-1,
    )  # (12, 2)
    legs12 = torch.cat([leg_lengths_mm, leg_lengths_mm], dim=-1).unsqueeze(-1)  # (..., 12, 1)
    return torch.cat([legs12, const.expand(leg_lengths_mm.shape[:-1] + (12, 2))], dim=-1)


def hinge_message(hinge_points_mm: torch.Tensor, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """Eq. (6) for a batch of platforms: the message of each pose on its own platform.

    On one platform the two edge columns are constants; across platforms they carry the geometry.

    Args:
        hinge_points_mm: ``(..., 12, 3)`` each pose's hinge points, A_1..A_6 then B_1..B_6 (top
            points at home), mm.
        leg_lengths_mm: ``(..., 6)`` leg lengths, mm (leading shapes broadcast).

    Returns:
        ``(..., 12, 3)`` mm, rows and columns as :func:`graph_geometric_message`; equal to it when
        every pose has the same platform.
    """
    check_leg_lengths(leg_lengths_mm)
    if hinge_points_mm.dim() < 2 or tuple(hinge_points_mm.shape[-2:]) != (12, 3):
        raise ValueError(f"hinge_points_mm must have shape (..., 12, 3), got {tuple(hinge_points_mm.shape)}")
    pts = hinge_points_mm.to(dtype=leg_lengths_mm.dtype, device=leg_lengths_mm.device)
    base, top = pts[..., :6, :], pts[..., 6:, :]
    nxt = torch.cat(
        [torch.linalg.norm(base - base.roll(-1, -2), dim=-1), torch.linalg.norm(top - top.roll(-1, -2), dim=-1)],
        dim=-1,
    )  # (..., 12): edge i -> i+1 within each hexagon
    prev = torch.cat([nxt[..., :6].roll(1, -1), nxt[..., 6:].roll(1, -1)], dim=-1)
    legs12 = torch.cat([leg_lengths_mm, leg_lengths_mm], dim=-1)
    lead = broadcast_shapes(legs12.shape[:-1], nxt.shape[:-1])
    return torch.stack([legs12.expand(lead + (12,)), prev.expand(lead + (12,)), nxt.expand(lead + (12,))], dim=-1)
