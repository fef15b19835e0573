"""Lesson 03's checkers accept the reference solutions and learners' other right forms, reject the
typical wrong answers and the package's one-line calls, and tell a stub from an attempt."""

import math

import pytest
import torch

import gspfk
from gspfk.course import lesson03
from gspfk.course.solutions import lesson03 as sol

EXERCISES = ["two_hop_pairs", "prism_k_hop_adjacency", "message_leg_by_leg", "prism_lambda_max", "chebyshev_spectrum"]


def _checker(name):
    return getattr(lesson03, f"check_{name}")


def _answer(ex, fn):
    return fn() if ex.kind == "value" else fn


# ---------------------------------------------------------------- every exercise
@pytest.mark.parametrize("name", EXERCISES)
@pytest.mark.parametrize("seed", [0, 7])
def test_exercise_lesson03_accepts_the_reference(name, seed):
    ex = _checker(name).exercise
    assert _checker(name)(_answer(ex, ex.reference), seed=seed, verbose=False)


@pytest.mark.parametrize("name", EXERCISES)
def test_exercise_lesson03_recognises_each_listed_mistake(name):
    ex = _checker(name).exercise
    for m in ex.mistakes:
        r = _checker(name)(_answer(ex, m.output), seed=0, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


@pytest.mark.parametrize("name", EXERCISES[1:])
def test_exercise_lesson03_the_package_one_liners_do_not_pass(name):
    ex = _checker(name).exercise
    assert ex.forbidden and ex.audit_forbidden(seed=0) == [] and ex.audit_forbidden(seed=3) == []
    for fn in ex.forbidden:
        r = _checker(name)(fn, seed=0, verbose=False)
        assert not r and r.attempted


def test_exercise_lesson03_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson03.check_two_hop_pairs(..., verbose=False).attempted
    for name in EXERCISES[1:]:
        r = _checker(name)(stub, seed=0, verbose=False)
        assert not r and not r.attempted and not r.used_reference
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = lesson03.check_two_hop_pairs(..., verbose=False)
    assert not r and not r.attempted and r.used_reference and r.reference_passed
    for name in EXERCISES[1:]:
        r = _checker(name)(stub, seed=0, verbose=False)
        assert not r and not r.attempted and r.used_reference and r.reference_passed, name


# ---------------------------------------------------------------- 1: 2-hop pairs (warm-up)
def test_exercise_two_hop_pairs_accepts_gspfk_and_rejects_one_hop_and_self_pairs():
    D = gspfk.graph.shortest_path_distances()
    assert lesson03.check_two_hop_pairs({(i, j) for i in range(12) for j in range(i + 1, 12) if D[i, j] == 2})
    within_two = {(i, j) for i in range(12) for j in range(i + 1, 12) if 1 <= D[i, j] <= 2}
    r = lesson03.check_two_hop_pairs(within_two, verbose=False)
    assert not r and r.mistake == "including_one_hop"


# ---------------------------------------------------------------- 2: eq. (9) on the n-leg prism
def _prism(n):
    edges = [(i, i + n) for i in range(n)] + [(i, (i + 1) % n) for i in range(n)]
    edges += [(n + i, n + (i + 1) % n) for i in range(n)]
    A = torch.zeros(2 * n, 2 * n, dtype=torch.float64)
    for i, j in edges:
        A[i, j] = A[j, i] = 1.0
    return A


def _bfs_k_hop(n, k):
    D = gspfk.graph.shortest_path_distances(_prism(n))
    return ((D == k) | (D == 0)).double()


def test_exercise_prism_k_hop_accepts_bfs_and_a_closed_form_and_is_the_package_at_six_legs():
    assert lesson03.check_prism_k_hop_adjacency(_bfs_k_hop, seed=1, verbose=False)

    def closed_form(n, k):
        r, s = torch.arange(2 * n) % n, torch.arange(2 * n) // n
        d = (r[:, None] - r[None, :]).abs()
        d = torch.minimum(d, n - d) + (s[:, None] != s[None, :]).long()
        return ((d == k) | (d == 0)).double()

    assert lesson03.check_prism_k_hop_adjacency(closed_form, seed=2, verbose=False)
    for k in (1, 2, 3, 4):
        assert torch.equal(sol.prism_k_hop_adjacency(6, k), gspfk.graph.k_hop_adjacency(k))


def test_exercise_prism_k_hop_rejects_walks_and_a_hexagon_wired_in():
    def walks(n, k):
        W = torch.linalg.matrix_power(_prism(n), k) + torch.eye(2 * n, dtype=torch.float64)
        return (W > 0).double()

    r = lesson03.check_prism_k_hop_adjacency(walks, seed=0, verbose=False)
    assert not r and r.mistake == "walks_not_distances"
    r = lesson03.check_prism_k_hop_adjacency(lambda n, k: _bfs_k_hop(6, k), seed=0, verbose=False)
    assert not r and r.attempted


# ---------------------------------------------------------------- 3: eq. (6), leg by leg
def test_exercise_message_leg_by_leg_is_eq6_of_gspfk_reordered_at_six_legs():
    geom = gspfk.GSPGeometry.paper()
    legs = geom.home_leg_lengths_mm + torch.linspace(-50, 50, 6, dtype=torch.float64)
    order = [6 * (v % 2) + v // 2 for v in range(12)]  # A1, B1, A2, B2, ...
    got = sol.message_leg_by_leg(geom.points_mm[order], legs)
    torch.testing.assert_close(got, gspfk.graph_geometric_message(geom, legs)[order])


def test_exercise_message_leg_by_leg_accepts_a_vectorised_answer_and_rejects_the_block_convention():
    def vectorised(P, legs):
        ring = P.reshape(-1, 2, 3)  # (n, A or B, 3)
        nxt = (ring - ring.roll(-1, 0)).norm(dim=-1)  # (n, 2): edge to the next vertex of the n-gon
        prev = nxt.roll(1, 0)
        return torch.stack([legs[:, None].expand(-1, 2), prev, nxt], dim=-1).reshape(-1, 3)

    assert lesson03.check_message_leg_by_leg(vectorised, seed=4, verbose=False)
    r = lesson03.check_message_leg_by_leg(gspfk.graph.hinge_message, seed=0, verbose=False)
    assert not r and r.mistake == "block_order_inputs"


def test_exercise_message_leg_by_leg_float32_input_passes():
    ex = lesson03.check_message_leg_by_leg.exercise
    assert ex.grade(lambda P, legs: sol.message_leg_by_leg(P.float(), legs.float()).double(), seed=0)


# ---------------------------------------------------------------- 4: lambda_max of the n-leg prism
@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 12, 15])
def test_exercise_prism_lambda_max_closed_form_is_the_computed_eigenvalue(n):
    for loops in (False, True):
        A = _prism(n) + (torch.eye(2 * n, dtype=torch.float64) if loops else 0.0)
        lam = torch.linalg.eigvalsh(gspfk.graph.normalized_laplacian(A)).max()
        assert abs(float(lam) - sol.prism_lambda_max(n, loops)) < 1e-12
    assert sol.prism_lambda_max(n, True) == pytest.approx(1.5 if n % 2 == 0 else 1 + math.cos(math.pi / n) / 2)


def test_exercise_prism_lambda_max_accepts_a_numerical_answer_returned_as_a_tensor():
    def numerical(n, loops):
        A = _prism(n) + (torch.eye(2 * n, dtype=torch.float64) if loops else 0.0)
        d = A.sum(1)
        L = torch.eye(2 * n, dtype=torch.float64) - A / (d[:, None] * d[None, :]).sqrt()
        return torch.linalg.eigvalsh(L).max()

    assert lesson03.check_prism_lambda_max(numerical, seed=5, verbose=False)


# ---------------------------------------------------------------- 5: the spectrum of T_k(L~)
def test_exercise_chebyshev_spectrum_accepts_arccos_and_the_diagonal_in_the_eigenbasis():
    def by_arccos(L, K):
        theta = torch.arccos(torch.linalg.eigvalsh(L).clamp(-1, 1))
        return torch.stack([torch.cos(k * theta) for k in range(K)])

    def in_eigenbasis(L, K):  # diag(U^T T_k U): any orthonormal eigenbasis will do
        U = torch.linalg.eigh(L).eigenvectors
        return torch.einsum("ji,kjl,li->ki", U, gspfk.graph.chebyshev_polynomials(L, K), U)

    for seed in (0, 1):
        assert lesson03.check_chebyshev_spectrum(by_arccos, seed=seed, verbose=False)
        assert lesson03.check_chebyshev_spectrum(in_eigenbasis, seed=seed, verbose=False)


def test_exercise_chebyshev_spectrum_is_the_spectrum_of_the_matrix_terms():
    Lt = gspfk.graph.scaled_laplacian(gspfk.graph.k_hop_adjacency(2))
    T = gspfk.graph.chebyshev_polynomials(Lt, 6)
    got = sol.chebyshev_spectrum(Lt, 6)
    torch.testing.assert_close(got.sort(dim=1).values, torch.linalg.eigvalsh(T), atol=1e-10, rtol=0)
    assert got.abs().max() <= 1 + 1e-12  # |T_k| <= 1 on [-1, 1]
