"""Exercises of lesson 03: the prism graph, k-hop adjacency (eq. (9)), the message X (eq. (6)),
the scaled Laplacian (eq. (7)) and the Chebyshev terms of eq. (8)."""

from __future__ import annotations

import torch

from ..geometry import PAPER_BASE_POINTS_MM, PAPER_TOP_POINTS_MM
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson03 as solutions

__all__ = [
    "check_chebyshev_terms",
    "check_graph_message",
    "check_k_hop_adjacency",
    "check_scaled_laplacian",
    "check_two_hop_pairs",
]

_PRISM_EDGES = [(i, i + 6) for i in range(6)] + [(i, (i + 1) % 6) for i in range(6)]
_PRISM_EDGES += [(6 + i, 6 + (i + 1) % 6) for i in range(6)]
# the six top-ring 2-hop pairs that the authors' hand-typed 2-hop list leaves out
_TOP_RING_PAIRS = {(6, 8), (6, 10), (7, 9), (7, 11), (8, 10), (9, 11)}


def _prism() -> torch.Tensor:
    A = torch.zeros(12, 12, dtype=torch.float64)
    for i, j in _PRISM_EDGES:
        A[i, j] = A[j, i] = 1.0
    return A


def _random_graph(g: torch.Generator, self_loops: bool = False) -> torch.Tensor:
    """A connected graph of 7-12 vertices with a triangle (so it is not bipartite)."""
    n = int(torch.randint(7, 13, (), generator=g))
    A = (torch.rand(n, n, generator=g) < 0.25).double().triu(1)
    perm = torch.randperm(n, generator=g)
    for a, b in zip(perm[:-1].tolist(), perm[1:].tolist(), strict=True):  # a spanning path
        A[min(a, b), max(a, b)] = 1.0
    A[0, 1] = A[1, 2] = A[0, 2] = 1.0  # a triangle
    A = A + A.T
    return A + torch.eye(n, dtype=torch.float64) if self_loops else A


# ---------------------------------------------------------------------------- Exercise: 2-hop pairs
def _ring_pairs_only() -> set:
    return {(i, j) for i, j in solutions.two_hop_pairs() if i // 6 == j // 6}


check_two_hop_pairs = register(
    Exercise(
        "two_hop_pairs",
        "the 2-hop vertex pairs of the prism graph (eq. (9))",
        solutions.two_hop_pairs,
        kind="value",
        mistakes=[
            Mistake(
                "missing_top_ring_pairs",
                "the six top-ring pairs B1-B3, B1-B5, B2-B4, B2-B6, B3-B5, B4-B6 are missing (the authors' "
                "hand-typed list has the same gap): the top hexagon has 2-hop pairs like the base one.",
                lambda: solutions.two_hop_pairs() - _TOP_RING_PAIRS,
            ),
            Mistake(
                "ring_pairs_only",
                "you found the 2-hop pairs inside each hexagon but not those through a leg: A_i and "
                "B_{i+1} are two hops apart (A_i - A_{i+1} - B_{i+1}, or A_i - B_i - B_{i+1}).",
                _ring_pairs_only,
            ),
            Mistake(
                "including_one_hop",
                "dist = 2 exactly: pairs joined by an edge (dist = 1) are not 2-hop pairs.",
                lambda: solutions.two_hop_pairs() | {(min(e), max(e)) for e in _PRISM_EDGES},
            ),
            Mistake(
                "including_self_pairs",
                "the self-loops (dist = 0) of eq. (9) belong in the matrix A~_2, not in the list of 2-hop pairs.",
                lambda: solutions.two_hop_pairs() | {(i, i) for i in range(12)},
            ),
            Mistake(
                "one_based",
                "use 0-based vertex indices: A_1..A_6 are 0..5 and B_1..B_6 are 6..11.",
                lambda: {(i + 1, j + 1) for i, j in solutions.two_hop_pairs()},
            ),
        ],
        hint="24 pairs (i, j) with i < j: from each vertex 4 vertices lie at distance 2, and each pair counts once.",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (9)
def _k_hop_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((_prism(), 2)), Case((_prism(), 3))]
    for _ in range(4):
        cases.append(Case((_random_graph(g), int(torch.randint(2, 4, (), generator=g)))))
    return cases


def _walks(A, k):
    Ak = torch.linalg.matrix_power(A, k)
    return ((Ak > 0) | torch.eye(A.shape[0], dtype=torch.bool)).double()


check_k_hop_adjacency = register(
    Exercise(
        "k_hop_adjacency",
        "the self-loop k-hop adjacency of eq. (9)",
        solutions.k_hop_adjacency,
        _k_hop_cases,
        compare=allclose(atol=1e-12),
        mistakes=[
            Mistake(
                "no_self_loops",
                "eq. (9) has two cases with value 1: dist = k *and* dist = 0. Put 1 on the diagonal.",
                lambda A, k: (solutions.hop_distances(A) == k).double(),
            ),
            Mistake(
                "cumulative_hops",
                "only pairs at distance exactly k (and the diagonal): you included the closer ones too.",
                lambda A, k: ((solutions.hop_distances(A) <= k) & (solutions.hop_distances(A) >= 0)).double(),
            ),
            Mistake(
                "walks_not_distances",
                "(A^k)_ij > 0 counts walks of length k, which can go back and forth; eq. (9) needs the "
                "shortest-path distance (on the bipartite prism the two agree for k = 2, elsewhere not).",
                _walks,
            ),
        ],
        hint="compute hop distances by breadth-first search, then mark dist == k or dist == 0.",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (6)
def _message_cases(g: torch.Generator) -> list[Case]:
    base = torch.tensor(PAPER_BASE_POINTS_MM, dtype=torch.float64)
    top = torch.tensor(PAPER_TOP_POINTS_MM, dtype=torch.float64)
    cases = []
    for _ in range(4):
        noise = (torch.rand(12, 3, generator=g, dtype=torch.float64) - 0.5) * 200.0
        noise[:, 2] = 0.0  # keep both hexagons planar
        points = torch.cat([base, top]) + noise
        home = torch.linalg.norm(points[6:] - points[:6], dim=-1)
        legs = home + (torch.rand(6, generator=g, dtype=torch.float64) - 0.5) * 400.0
        cases.append(Case((points, legs)))
    return cases


def _swap_prev_next(points, legs):
    return solutions.graph_message(points, legs)[:, [0, 2, 1]]


def _interleaved(points, legs):
    X = solutions.graph_message(points, legs)
    return X[[6 * (r % 2) + r // 2 for r in range(12)]]  # A1, B1, A2, B2, ...


def _neighbour_legs(points, legs):
    X = solutions.graph_message(points, legs).clone()
    X[:, 1], X[:, 2] = legs.roll(1).repeat(2), legs.roll(-1).repeat(2)
    return X


def _displacements(points, legs):
    X = solutions.graph_message(points, legs).clone()
    X[:, 0] = X[:, 0] - torch.linalg.norm(points[6:] - points[:6], dim=-1).repeat(2)
    return X


check_graph_message = register(
    Exercise(
        "graph_message",
        "the graph-geometric message X of eq. (6)",
        solutions.graph_message,
        _message_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "prev_next_swapped",
                "columns 1 and 2 are swapped: column 1 is the ring edge to the *previous* vertex "
                "(A_i - A_{i-1}), column 2 the edge to the next one (A_i - A_{i+1}).",
                _swap_prev_next,
            ),
            Mistake(
                "interleaved_vertex_order",
                "rows are A_1..A_6 first, then B_1..B_6 (vertex v = 0..11), not A_1, B_1, A_2, B_2, ...",
                _interleaved,
            ),
            Mistake(
                "neighbour_legs_not_ring_edges",
                "columns 1 and 2 are the constant *ring edges* of the hexagon (hinge-point distances), "
                "not the lengths of the neighbouring legs.",
                _neighbour_legs,
            ),
            Mistake(
                "displacement_not_length",
                "column 0 is the leg length l_i of eq. (3), not its displacement from home (eq. (2)).",
                _displacements,
            ),
        ],
        hint="row v: (leg of v mod 6, |P_v - P_prev|, |P_v - P_next|) with prev/next cyclic inside its hexagon.",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (7)
def _laplacian_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((_prism() + torch.eye(12, dtype=torch.float64),))]
    for i in range(4):
        cases.append(Case((_random_graph(g, self_loops=i % 2 == 0),)))
    return cases


def _unnormalised(A):
    L = torch.diag(A.sum(-1)) - A
    return 2.0 * L / torch.linalg.eigvalsh(L).max() - torch.eye(A.shape[0], dtype=A.dtype)


def _normalized(A):
    d = A.sum(-1).rsqrt()
    return torch.eye(A.shape[0], dtype=A.dtype) - d[:, None] * A * d[None, :]


def _random_walk(A):
    L = torch.eye(A.shape[0], dtype=A.dtype) - A / A.sum(-1, keepdim=True)
    return 2.0 * L / torch.linalg.eigvals(L).real.max() - torch.eye(A.shape[0], dtype=A.dtype)


check_scaled_laplacian = register(
    Exercise(
        "scaled_laplacian",
        "the scaled normalised Laplacian of eq. (7)",
        solutions.scaled_laplacian,
        _laplacian_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "unnormalised",
                "eq. (7) normalises: L = I - D^{-1/2} A D^{-1/2}, not D - A.",
                _unnormalised,
            ),
            Mistake(
                "random_walk",
                "D^{-1} A (rows divided by the degree) is not symmetric; eq. (7) divides by sqrt(d_i d_j).",
                _random_walk,
            ),
            Mistake(
                "lambda_max_two",
                "lambda_max is the largest eigenvalue of L, computed: it is 2 only for bipartite graphs "
                "without self-loops, and these graphs are not.",
                lambda A: _normalized(A) - torch.eye(A.shape[0], dtype=A.dtype),
            ),
            Mistake(
                "not_scaled",
                "you returned L; eq. (7) goes on to L~ = 2 L / lambda_max - I, whose spectrum is [-1, 1].",
                _normalized,
            ),
        ],
        hint="d = A.sum(1); L = I - A / sqrt(d_i d_j); L~ = 2 L / max(eigvalsh(L)) - I.",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (8)
def _chebyshev_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((solutions.scaled_laplacian(_prism() + torch.eye(12, dtype=torch.float64)), 4))]
    for _ in range(3):
        A = _random_graph(g, self_loops=True)
        cases.append(Case((solutions.scaled_laplacian(A), int(torch.randint(3, 7, (), generator=g)))))
    return cases


def _recurrence(L, K, step):
    T = [torch.eye(L.shape[0], dtype=L.dtype), L]
    for _ in range(2, K):
        T.append(step(L, T[-1], T[-2]))
    return torch.stack(T[:K])


check_chebyshev_terms = register(
    Exercise(
        "chebyshev_terms",
        "the Chebyshev terms T_0(L~) .. T_{K-1}(L~) of eq. (8)",
        solutions.chebyshev_terms,
        _chebyshev_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "no_factor_two",
                "the recurrence is T_k = 2 L~ T_{k-1} - T_{k-2}: the factor 2 is missing.",
                lambda L, K: _recurrence(L, K, lambda L, a, b: L @ a - b),
            ),
            Mistake(
                "elementwise_product",
                "L~ T_{k-1} is a matrix product (@), not the elementwise product (*).",
                lambda L, K: _recurrence(L, K, lambda L, a, b: 2 * L * a - b),
            ),
            Mistake(
                "monomials",
                "these are the powers L~^k; Chebyshev polynomials follow T_k = 2 L~ T_{k-1} - T_{k-2}.",
                lambda L, K: torch.stack([torch.linalg.matrix_power(L, k) for k in range(K)]),
            ),
            Mistake(
                "k_plus_one_terms",
                "K counts terms: the sum of eq. (8) runs k = 0 .. K-1, so return K matrices, not K + 1.",
                lambda L, K: solutions.chebyshev_terms(L, K + 1),
            ),
        ],
        hint="start from [I, L~] and append 2 * L~ @ T[-1] - T[-2] until there are K terms.",
    )
)
