"""Exercises of lesson 03: the prism's 2-hop pairs (warm-up); eq. (9) on an n-leg prism, eq. (6) for
hinge points listed leg by leg, eq. (7)'s lambda_max for n legs, the spectrum of eq. (8)'s T_k."""

from __future__ import annotations

import math

import torch

from .. import graph
from ..geometry import PAPER_BASE_POINTS_MM, PAPER_TOP_POINTS_MM
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson03 as solutions

__all__ = [
    "check_chebyshev_spectrum",
    "check_message_leg_by_leg",
    "check_prism_k_hop_adjacency",
    "check_prism_lambda_max",
    "check_two_hop_pairs",
]

# the six top-ring 2-hop pairs that the authors' hand-typed 2-hop list leaves out
_TOP_RING_PAIRS = {(6, 8), (6, 10), (7, 9), (7, 11), (8, 10), (9, 11)}


def _random_graph(g: torch.Generator) -> torch.Tensor:
    """A connected graph of 7-12 vertices with a triangle and self-loops, as eq. (9)'s graphs have."""
    n = int(torch.randint(7, 13, (), generator=g))
    A = (torch.rand(n, n, generator=g) < 0.25).double().triu(1)
    perm = torch.randperm(n, generator=g)
    for a, b in zip(perm[:-1].tolist(), perm[1:].tolist(), strict=True):  # a spanning path
        A[min(a, b), max(a, b)] = 1.0
    A[0, 1] = A[1, 2] = A[0, 2] = 1.0  # a triangle
    return A + A.T + torch.eye(n, dtype=torch.float64)


# ---------------------------------------------------------------------------- Exercise 1 (warm-up)
check_two_hop_pairs = register(
    Exercise(
        "two_hop_pairs",
        "the 2-hop vertex pairs of the prism graph (eq. (9))",
        solutions.two_hop_pairs,
        kind="value",
        mistakes=[
            Mistake(
                "missing_top_ring_pairs",
                "one hexagon's 2-hop pairs are missing (the authors' hand-typed list has the same gap): "
                "compare the pairs you found inside the base ring with those inside the top ring.",
                lambda: solutions.two_hop_pairs() - _TOP_RING_PAIRS,
                recipe="the top hexagon has 2-hop pairs like the base one: B1-B3, B1-B5, B2-B4, B2-B6, B3-B5, "
                "B4-B6, that is (6, 8), (6, 10), (7, 9), (7, 11), (8, 10), (9, 11).",
            ),
            Mistake(
                "ring_pairs_only",
                "you found the 2-hop pairs inside each hexagon but none with one end on the base and the "
                "other on the top: a path of two hops may use a leg.",
                lambda: {(i, j) for i, j in solutions.two_hop_pairs() if i // 6 == j // 6},
                recipe="A_i and B_{i+1}, and A_i and B_{i-1}, are two hops apart (A_i - A_{i+1} - B_{i+1}, or "
                "A_i - B_i - B_{i+1}): 12 such pairs.",
            ),
            Mistake(
                "including_one_hop",
                "dist = 2 exactly: pairs joined by an edge (dist = 1) are not 2-hop pairs.",
                lambda: solutions.two_hop_pairs() | {(min(e), max(e)) for e in graph.edges()},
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


# ---------------------------------------------------------------------------- Exercise 2: eq. (9), n legs
def _k_hop_cases(g: torch.Generator) -> list[Case]:
    """The paper's prism at k = 3, the triangular prism, then 4-11 legs at k up to the diameter."""
    cases = [Case((6, 3)), Case((3, 2))]
    for _ in range(4):
        n = int(torch.randint(4, 12, (), generator=g))
        cases.append(Case((n, int(torch.randint(1, n // 2 + 2, (), generator=g)))))
    return cases


def _closed_form(n, k, *, cyclic=True, leg_hop=1):
    v = torch.arange(2 * n)
    r, s = v % n, v // n
    d = (r[:, None] - r[None, :]).abs()
    d = torch.minimum(d, n - d) if cyclic else d
    d = d + leg_hop * (s[:, None] != s[None, :]).long()
    return ((d == k) | (d == 0)).double()


def _walks(n, k):
    Ak = torch.linalg.matrix_power(solutions.prism_adjacency(n), k)
    return ((Ak > 0) | torch.eye(2 * n, dtype=torch.bool)).double()


def _interleaved_numbering(n, k):
    perm = [n * (v % 2) + v // 2 for v in range(2 * n)]  # A1, B1, A2, B2, ...
    return solutions.prism_k_hop_adjacency(n, k)[perm][:, perm]


def _package_k_hop(n, k):  # the package's k-hop adjacency knows only the six-leg prism
    return graph.k_hop_adjacency(k)


check_prism_k_hop_adjacency = register(
    Exercise(
        "prism_k_hop_adjacency",
        "the self-loop k-hop adjacency of eq. (9) on a prism of n legs",
        solutions.prism_k_hop_adjacency,
        _k_hop_cases,
        compare=allclose(atol=1e-12),
        mistakes=[
            Mistake(
                "no_self_loops",
                "eq. (9) has two cases with value 1; reread its second line.",
                lambda n, k: _closed_form(n, k) - torch.eye(2 * n, dtype=torch.float64),
                recipe="mark dist == k and also dist == 0: the diagonal of A~_k is 1.",
            ),
            Mistake(
                "cumulative_hops",
                "eq. (9) keeps pairs at distance exactly k (section 4, 'two details matter').",
                lambda n, k: (solutions.hop_distances(solutions.prism_adjacency(n)) <= k).double(),
            ),
            Mistake(
                "walks_not_distances",
                "(A^k)_ij > 0 says a walk of length k exists, and a walk may go back and forth; eq. (9) "
                "is about the shortest path (reread the end of section 4).",
                _walks,
                recipe="compute hop distances by breadth-first search (section 3) on the n-leg prism, "
                "then mark dist == k or dist == 0.",
            ),
            Mistake(
                "ring_not_cyclic",
                "on an n-gon the last vertex is a neighbour of the first: the ring distance of i and j "
                "is the shorter way round.",
                lambda n, k: _closed_form(n, k, cyclic=False),
                recipe="ring distance min(|i - j|, n - |i - j|), plus 1 when one vertex is A and the other B.",
            ),
            Mistake(
                "leg_not_counted",
                "going from an A vertex to a B vertex takes a leg, and a leg is one hop.",
                lambda n, k: _closed_form(n, k, leg_hop=0),
            ),
            Mistake(
                "interleaved_numbering",
                "number the vertices as the lesson does, A_1..A_n = 0..n-1 and B_1..B_n = n..2n-1.",
                _interleaved_numbering,
            ),
        ],
        idea="build the n-leg prism (section 2 with 6 replaced by n), its hop distances (section 3), "
        "then eq. (9); for odd n the rings have odd length, so the prism is no longer bipartite.",
        recipe="edges (i, i + n), (i, (i + 1) % n), (n + i, n + (i + 1) % n) for i < n; breadth-first "
        "search from every vertex; 1 where dist is k or 0.",
        forbidden=(_package_k_hop,),
    )
)


# ---------------------------------------------------------------------------- Exercise 3: eq. (6), leg by leg
def _ring_points(g: torch.Generator, n: int, radius: float, z: float) -> torch.Tensor:
    angles = (torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi).sort().values
    r = radius * (1.0 + 0.3 * (torch.rand(n, generator=g, dtype=torch.float64) - 0.5))
    return torch.stack([r * angles.cos(), r * angles.sin(), torch.full((n,), z, dtype=torch.float64)], dim=-1)


def _message_cases(g: torch.Generator) -> list[Case]:
    """The paper's six legs, every hinge point moved, then platforms of 3 and of 4-9 legs."""
    base6 = torch.tensor(PAPER_BASE_POINTS_MM, dtype=torch.float64)
    top6 = torch.tensor(PAPER_TOP_POINTS_MM, dtype=torch.float64)
    noise = (torch.rand(12, 3, generator=g, dtype=torch.float64) - 0.5) * 200.0
    platforms = [(base6 + noise[:6], top6 + noise[6:]), None, None, None]
    sizes = [6, 3] + [int(torch.randint(4, 10, (), generator=g)) for _ in range(2)]
    cases = []
    for n, platform in zip(sizes, platforms, strict=True):
        if platform is None:
            platform = (_ring_points(g, n, 1000.0, 0.0), _ring_points(g, n, 600.0, 900.0))
        base, top = platform
        home = torch.linalg.norm(top - base, dim=-1)
        legs = home + (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * 300.0
        cases.append(Case((torch.stack([base, top], dim=1).reshape(-1, 3), legs)))  # A1, B1, A2, ...
    return cases


def _block_message(P, legs):
    """Eq. (6) in the lesson's block convention (rows 0..n-1 one ring, n..2n-1 the other), applied to P as given."""
    n = legs.shape[0]
    rows = []
    for v in range(2 * n):
        ring = n * (v // n)
        prev, nxt = ring + (v - ring - 1) % n, ring + (v - ring + 1) % n
        rows.append(torch.stack([legs[v % n], (P[v] - P[prev]).norm(), (P[v] - P[nxt]).norm()]))
    return torch.stack(rows)


def _block_rows(P, legs):
    n = legs.shape[0]
    X = solutions.message_leg_by_leg(P, legs)
    return X[[2 * (v % n) + v // n for v in range(2 * n)]]  # A1..An, B1..Bn


def _list_neighbours(P, legs):
    cols = [legs.repeat_interleave(2), (P - P.roll(1, 0)).norm(dim=-1), (P - P.roll(-1, 0)).norm(dim=-1)]
    return torch.stack(cols, dim=-1)


def _neighbour_legs(P, legs):
    X = solutions.message_leg_by_leg(P, legs).clone()
    X[:, 1], X[:, 2] = legs.roll(1).repeat_interleave(2), legs.roll(-1).repeat_interleave(2)
    return X


check_message_leg_by_leg = register(
    Exercise(
        "message_leg_by_leg",
        "the message X of eq. (6) for n legs, hinge points listed leg by leg",
        solutions.message_leg_by_leg,
        _message_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "block_order_inputs",
                "the rows of hinge_points_mm alternate A, B, A, B, ...: the first n rows are not the base "
                "ring. Find which rows are the ring neighbours of row v in this order.",
                _block_message,
                recipe="row v = 2i + s is A_{i+1} (s = 0) or B_{i+1} (s = 1); its ring neighbours are the rows "
                "2((i - 1) % n) + s and 2((i + 1) % n) + s, and its leg is legs_mm[i].",
            ),
            Mistake(
                "block_order_rows",
                "your numbers are right but in the lesson's block order; this exercise returns the rows in "
                "the order of its input, A_1, B_1, A_2, B_2, ...",
                _block_rows,
            ),
            Mistake(
                "list_neighbours_not_ring_neighbours",
                "the rows next to row v in this list are across a leg (A_i next to B_i), not along a ring: "
                "eq. (6)'s constants are ring edges of the same polygon.",
                _list_neighbours,
            ),
            Mistake(
                "prev_next_swapped",
                "columns 1 and 2 are swapped: column 1 is the ring edge to the previous vertex "
                "(A_i - A_{i-1}), column 2 the edge to the next one (section 5).",
                lambda P, legs: solutions.message_leg_by_leg(P, legs)[:, [0, 2, 1]],
            ),
            Mistake(
                "neighbour_legs_not_ring_edges",
                "columns 1 and 2 are the constant ring edges (hinge-point distances), not the lengths of "
                "the neighbouring legs: reread eq. (6).",
                _neighbour_legs,
            ),
        ],
        idea="reread eq. (6) and section 5: a row per vertex with its leg and its two ring edges. Here the "
        "vertex order is the input's (leg by leg) and n = len(legs_mm) need not be 6.",
        recipe="n = len(legs_mm); for v in range(2n): i, s = divmod(v, 2); prev = 2((i-1) % n) + s, "
        "next = 2((i+1) % n) + s; row (legs_mm[i], |P_v - P_prev|, |P_v - P_next|).",
        forbidden=(graph.hinge_message,),
    )
)


# ---------------------------------------------------------------------------- Exercise 4: lambda_max, n legs
def _lambda_cases(g: torch.Generator) -> list[Case]:  # odd prisms first: lambda_max is not 2 or 1.5
    odd = [2 * int(torch.randint(1, 8, (), generator=g)) + 1 for _ in range(2)]  # 3..15
    even = [2 * int(torch.randint(2, 8, (), generator=g)) for _ in range(2)]  # 4..14
    return [Case((odd[0], True)), Case((odd[1], False)), Case((even[0], True)), Case((even[1], False))]


def _package_lambda_max(n, self_loops):  # the package's prism has six legs whatever n is
    return float(torch.linalg.eigvalsh(graph.normalized_laplacian(graph.adjacency(self_loops))).max())


check_prism_lambda_max = register(
    Exercise(
        "prism_lambda_max",
        "lambda_max of eq. (7)'s normalised Laplacian on a prism of n legs",
        solutions.prism_lambda_max,
        _lambda_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "even_n_values",
                "2 (1.5 with the self-loops) is the value of the six-leg prism, which is bipartite; for odd n "
                "the rings have odd length. Reread in section 6 when lambda = 2 is reached.",
                lambda n, self_loops: 1.5 if self_loops else 2.0,
                recipe="build the (2n, 2n) adjacency (plus I for the self-loops), L = I - D^-1/2 A D^-1/2 with d "
                "counting the loop, and take the largest eigenvalue; or derive it from the adjacency "
                "eigenvalues 2 cos(2 pi j / n) +- 1 of the prism.",
            ),
            Mistake(
                "assumed_two",
                "lambda_max = 2 is what many codes assume (section 6); it holds only for a bipartite graph "
                "without self-loops.",
                lambda n, self_loops: 2.0,
            ),
            Mistake(
                "loop_not_in_degree",
                "with the self-loops each vertex has degree 4: the loop counts in d_i = sum_j A_ij (section 6).",
                lambda n, self_loops: 1.0 - (solutions.prism_mu_min(n) + self_loops) / 3.0,
            ),
            Mistake(
                "unnormalised",
                "eq. (7)'s L is normalised, I - D^-1/2 A D^-1/2, with spectrum in [0, 2]; D - A is not.",
                lambda n, self_loops: 3.0 - solutions.prism_mu_min(n),
            ),
            Mistake(
                "of_the_scaled_laplacian",
                "that is the largest eigenvalue of L~, which is 1 by construction; the exercise asks for "
                "lambda_max of L, the number eq. (7) divides by.",
                lambda n, self_loops: 1.0,
            ),
        ],
        idea="section 6: lambda_max is the largest eigenvalue of L = I - D^-1/2 A D^-1/2, here for the "
        "prism with n legs (its adjacency as in Exercise 2), with or without the self-loops of A~_1 = A + I.",
        recipe="n = 6 must give 2 and 1.5. Build A, add I if self_loops, d = A.sum(1), "
        "L = I - A / sqrt(d_i d_j), return the largest eigenvalue as a float.",
        forbidden=(_package_lambda_max,),
    )
)


# ---------------------------------------------------------------------------- Exercise 5: spectrum of T_k
def _chebyshev_cases(g: torch.Generator) -> list[Case]:  # the paper's A~_1, an odd prism, random graphs
    n = 2 * int(torch.randint(2, 6, (), generator=g)) + 1
    graphs = [graph.adjacency(self_loops=True), solutions.prism_adjacency(n) + torch.eye(2 * n, dtype=torch.float64)]
    graphs += [_random_graph(g) for _ in range(2)]
    return [Case((graph.scaled_laplacian(A), int(torch.randint(3, 8, (), generator=g)))) for A in graphs]


def _sorted_spectra(L, K):
    return torch.linalg.eigvalsh(graph.chebyshev_polynomials(L, K))


def _on_eigenvalues(L, K, fn):
    lam = torch.linalg.eigvalsh(L)
    return torch.stack([fn(lam, k) for k in range(K)])


def _no_two(L, K):
    T = [torch.ones_like(L[0]), torch.linalg.eigvalsh(L)]
    while len(T) < K:
        T.append(T[1] * T[-1] - T[-2])
    return torch.stack(T[:K])


check_chebyshev_spectrum = register(
    Exercise(
        "chebyshev_spectrum",
        "the eigenvalues of the Chebyshev terms T_k(L~) of eq. (8), paired with those of L~",
        solutions.chebyshev_spectrum,
        _chebyshev_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "sorted_eigenvalues_of_T_k",
                "each row of your answer is sorted on its own, so column j no longer belongs to the j-th "
                "eigenvector of L~. What does T_k(L~) do to an eigenvector of L~?",
                _sorted_spectra,
                recipe="T_k(L~) u = T_k(lambda) u for L~ u = lambda u (section 7, the spectral filter): take "
                "lambda_j from eigvalsh(L~) and evaluate T_k at each.",
            ),
            Mistake(
                "monomials",
                "these are the powers lambda^k; Chebyshev polynomials follow the recurrence of section 7.",
                lambda L, K: _on_eigenvalues(L, K, lambda lam, k: lam**k),
            ),
            Mistake(
                "cos_k_lambda",
                "T_k(cos theta) = cos k theta: the angle theta is arccos(lambda), not lambda itself.",
                lambda L, K: _on_eigenvalues(L, K, lambda lam, k: torch.cos(k * lam)),
            ),
            Mistake(
                "no_factor_two",
                "the recurrence is T_{k+1}(x) = 2x T_k(x) - T_{k-1}(x): the factor 2 is missing.",
                _no_two,
            ),
            Mistake(
                "k_plus_one_terms",
                "K counts terms: the sum of eq. (8) runs k = 0 .. K-1, so return K rows, not K + 1.",
                lambda L, K: solutions.chebyshev_spectrum(L, K + 1),
            ),
        ],
        idea="section 7: a spectral filter g(L~) = U g(Lambda) U^T keeps the eigenvectors of L~ and changes "
        "each eigenvalue; T_k is defined by T_k(cos theta) = cos k theta.",
        recipe="lam = eigvalsh(L_tilde) (ascending); row k is T_k(lam): cos(k arccos(lam.clamp(-1, 1))), or the "
        "recurrence 1, lam, 2 lam T_k - T_{k-1} applied to the numbers lam.",
        forbidden=(_sorted_spectra,),
    )
)
