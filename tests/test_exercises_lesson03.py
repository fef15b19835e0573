"""Lesson 03's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson03
from gspfk.course.solutions import lesson03 as sol


def _bfs(A):
    return sol.hop_distances(A)


# ---------------------------------------------------------------- 2-hop pairs
def test_exercise_two_hop_pairs_accepts_the_solution_and_gspfk():
    assert lesson03.check_two_hop_pairs(sol.two_hop_pairs(), verbose=False)
    D = gspfk.graph.shortest_path_distances()
    pairs = {(i, j) for i in range(12) for j in range(i + 1, 12) if D[i, j] == 2}
    assert lesson03.check_two_hop_pairs(pairs, verbose=False)


def test_exercise_two_hop_pairs_rejects_the_authors_missing_top_ring_pairs():
    top = {(6, 8), (6, 10), (7, 9), (7, 11), (8, 10), (9, 11)}
    r = lesson03.check_two_hop_pairs(sol.two_hop_pairs() - top, verbose=False)
    assert not r and r.mistake == "missing_top_ring_pairs"


def test_exercise_two_hop_pairs_rejects_one_hop_and_self_pairs():
    A = gspfk.graph.adjacency()
    D = gspfk.graph.shortest_path_distances(A)
    within_two = {(i, j) for i in range(12) for j in range(i + 1, 12) if 1 <= D[i, j] <= 2}
    r = lesson03.check_two_hop_pairs(within_two, verbose=False)
    assert not r and r.mistake == "including_one_hop"
    r = lesson03.check_two_hop_pairs(sol.two_hop_pairs() | {(v, v) for v in range(12)}, verbose=False)
    assert not r and r.mistake == "including_self_pairs"


def test_exercise_two_hop_pairs_rejects_ring_only_and_one_based_pairs():
    ring = {(r + i, r + (i + 2) % 6) for r in (0, 6) for i in range(6)}
    ring = {(min(p), max(p)) for p in ring}
    r = lesson03.check_two_hop_pairs(ring, verbose=False)
    assert not r and r.mistake == "ring_pairs_only"
    r = lesson03.check_two_hop_pairs({(i + 1, j + 1) for i, j in sol.two_hop_pairs()}, verbose=False)
    assert not r and r.mistake == "one_based"


# ---------------------------------------------------------------- eq. (9)
@pytest.mark.parametrize("seed", [0, 7])
def test_exercise_k_hop_adjacency_accepts_the_solution(seed):
    assert lesson03.check_k_hop_adjacency(sol.k_hop_adjacency, seed=seed, verbose=False)


def test_exercise_k_hop_adjacency_rejects_missing_self_loops():
    r = lesson03.check_k_hop_adjacency(lambda A, k: (_bfs(A) == k).double(), seed=0, verbose=False)
    assert not r and r.mistake == "no_self_loops"


def test_exercise_k_hop_adjacency_rejects_one_hop_pairs_and_walks():
    def cumulative(A, k):
        d = _bfs(A)
        return ((d >= 0) & (d <= k)).double()

    r = lesson03.check_k_hop_adjacency(cumulative, seed=0, verbose=False)
    assert not r and r.mistake == "cumulative_hops"

    def walks(A, k):
        W = torch.eye(A.shape[0], dtype=A.dtype)
        for _ in range(k):
            W = W @ A
        return ((W + torch.eye(A.shape[0], dtype=A.dtype)) > 0).double()

    r = lesson03.check_k_hop_adjacency(walks, seed=0, verbose=False)
    assert not r and r.mistake == "walks_not_distances"


# ---------------------------------------------------------------- eq. (6)
def test_exercise_graph_message_accepts_the_solution_and_matches_gspfk():
    assert lesson03.check_graph_message(sol.graph_message, seed=3, verbose=False)
    geom = gspfk.GSPGeometry.paper()
    legs = geom.home_leg_lengths_mm + torch.linspace(-50, 50, 6, dtype=torch.float64)
    assert torch.allclose(sol.graph_message(geom.points_mm, legs), gspfk.graph_geometric_message(geom, legs))


def test_exercise_graph_message_rejects_swapped_columns_and_interleaved_rows():
    r = lesson03.check_graph_message(lambda P, l: sol.graph_message(P, l)[:, [0, 2, 1]], seed=0, verbose=False)
    assert not r and r.mistake == "prev_next_swapped"

    def interleaved(P, legs):
        rows = []
        for i in range(6):
            for v in (i, i + 6):
                rows.append(sol.graph_message(P, legs)[v])
        return torch.stack(rows)

    r = lesson03.check_graph_message(interleaved, seed=0, verbose=False)
    assert not r and r.mistake == "interleaved_vertex_order"


def test_exercise_graph_message_rejects_legs_in_place_of_ring_edges():
    def legs_everywhere(P, legs):
        cols = [legs.repeat(2), torch.roll(legs, 1).repeat(2), torch.roll(legs, -1).repeat(2)]
        return torch.stack(cols, dim=-1)

    r = lesson03.check_graph_message(legs_everywhere, seed=0, verbose=False)
    assert not r and r.mistake == "neighbour_legs_not_ring_edges"

    def displacements(P, legs):
        X = sol.graph_message(P, legs)
        X[:, 0] -= (P[6:] - P[:6]).norm(dim=-1).repeat(2)
        return X

    r = lesson03.check_graph_message(displacements, seed=0, verbose=False)
    assert not r and r.mistake == "displacement_not_length"


# ---------------------------------------------------------------- eq. (7)
def test_exercise_scaled_laplacian_accepts_the_solution_and_matches_gspfk():
    assert lesson03.check_scaled_laplacian(sol.scaled_laplacian, seed=5, verbose=False)
    A = gspfk.graph.k_hop_adjacency(3)
    assert torch.allclose(sol.scaled_laplacian(A), gspfk.graph.scaled_laplacian(A))


def test_exercise_scaled_laplacian_rejects_no_normalisation():
    def combinatorial(A):
        L = torch.diag(A.sum(1)) - A
        return 2 * L / torch.linalg.eigvalsh(L)[-1] - torch.eye(len(A), dtype=A.dtype)

    r = lesson03.check_scaled_laplacian(combinatorial, seed=0, verbose=False)
    assert not r and r.mistake == "unnormalised"


def test_exercise_scaled_laplacian_rejects_lambda_max_assumed_two_and_no_scaling():
    def normalized(A):
        d = A.sum(1) ** -0.5
        return torch.eye(len(A), dtype=A.dtype) - torch.diag(d) @ A @ torch.diag(d)

    r = lesson03.check_scaled_laplacian(lambda A: 2 * normalized(A) / 2.0 - torch.eye(len(A)), seed=0, verbose=False)
    assert not r and r.mistake == "lambda_max_two"
    r = lesson03.check_scaled_laplacian(normalized, seed=0, verbose=False)
    assert not r and r.mistake == "not_scaled"


# ---------------------------------------------------------------- eq. (8)
def test_exercise_chebyshev_terms_accepts_the_solution_and_matches_gspfk():
    assert lesson03.check_chebyshev_terms(sol.chebyshev_terms, seed=2, verbose=False)
    Lt = gspfk.graph.scaled_laplacian(gspfk.graph.k_hop_adjacency(1))
    assert torch.allclose(sol.chebyshev_terms(Lt, 5), gspfk.graph.chebyshev_polynomials(Lt, 5))


def test_exercise_chebyshev_terms_rejects_a_missing_factor_two_and_elementwise_products():
    def no_two(L, K):
        T = [torch.eye(len(L), dtype=L.dtype), L]
        while len(T) < K:
            T.append(L @ T[-1] - T[-2])
        return torch.stack(T)

    r = lesson03.check_chebyshev_terms(no_two, seed=0, verbose=False)
    assert not r and r.mistake == "no_factor_two"

    def hadamard(L, K):
        T = [torch.eye(len(L), dtype=L.dtype), L]
        while len(T) < K:
            T.append(2 * L * T[-1] - T[-2])
        return torch.stack(T)

    r = lesson03.check_chebyshev_terms(hadamard, seed=0, verbose=False)
    assert not r and r.mistake == "elementwise_product"


def test_exercise_chebyshev_terms_rejects_monomials_and_one_term_too_many():
    r = lesson03.check_chebyshev_terms(
        lambda L, K: torch.stack([torch.linalg.matrix_power(L, k) for k in range(K)]), seed=0, verbose=False
    )
    assert not r and r.mistake == "monomials"
    r = lesson03.check_chebyshev_terms(lambda L, K: sol.chebyshev_terms(L, K + 1), seed=0, verbose=False)
    assert not r and r.mistake == "k_plus_one_terms"


def test_exercise_lesson03_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson03.check_two_hop_pairs(..., verbose=False).attempted
    assert not lesson03.check_scaled_laplacian(stub, seed=0, verbose=False).attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    assert lesson03.check_two_hop_pairs(..., verbose=False).used_reference
    assert lesson03.check_chebyshev_terms(stub, seed=0, verbose=False).used_reference
