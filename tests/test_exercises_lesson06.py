"""Lesson 06's checkers accept the reference solutions, reject the typical wrong answers, and the
reference solutions equal gspfk's layers with the same weights."""

import pytest
import torch

from gspfk import graph
from gspfk.course import lesson06
from gspfk.course.solutions import lesson06 as sol
from gspfk.nn import ChebGAC, ChebGConv, LAMGConv, SemGConv


def _node_major(x):
    return x.transpose(0, 1).contiguous()


# ---------------------------------------------------------------------------- Exercise 1: ChebGConv
def _cheb(x, A, w, b, *, scale=True, transpose=False, first=0, drop_last=False):
    """A learner's ChebGConv with one switchable slip."""
    eye = torch.eye(12, dtype=x.dtype)
    d = A.sum(-1) ** -0.5
    L = eye - d[:, None] * A * d[None, :]
    op = 2 * L / torch.linalg.eigvalsh(L).max() - eye if scale else L
    T = [eye, op]
    for _ in range(w.shape[0] + 1):
        T.append(2 * op @ T[-1] - T[-2])
    K = w.shape[0] - (1 if drop_last else 0)
    W = w.transpose(1, 2) if transpose else w
    return sum(T[k + first] @ x @ W[k] for k in range(K)) + b


@pytest.mark.parametrize("seed", [0, 7])
def test_exercise_cheb_gconv_accepts_the_solution(seed):
    assert lesson06.check_cheb_gconv(sol.cheb_gconv, seed=seed, verbose=False)
    assert lesson06.check_cheb_gconv(_cheb, seed=seed, verbose=False)


@pytest.mark.parametrize(
    "slip, mistake",
    [
        (dict(scale=False), "unscaled_laplacian"),
        (dict(transpose=True), "transposed_weight"),
        (dict(first=1), "k_off_by_one_shifted"),
        (dict(drop_last=True), "k_off_by_one_short"),
    ],
)
def test_exercise_cheb_gconv_rejects_a_typical_mistake(slip, mistake):
    r = lesson06.check_cheb_gconv(lambda x, A, w, b: _cheb(x, A, w, b, **slip), seed=0, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_exercise_cheb_gconv_rejects_lambda_max_assumed_two():
    def wrong(x, A, w, b):  # the authors' shortcut: L~ = L - I
        eye = torch.eye(12, dtype=x.dtype)
        d = A.sum(-1) ** -0.5
        Lt = -d[:, None] * A * d[None, :]
        return x @ w[0] + sum((Lt if k == 1 else 2 * Lt @ Lt - eye) @ x @ w[k] for k in range(1, w.shape[0])) + b

    r = lesson06.check_cheb_gconv(wrong, seed=3, verbose=False)
    assert not r and r.mistake == "lambda_max_assumed_2"


def test_exercise_cheb_gconv_solution_equals_gspfk_layer():
    g = torch.Generator().manual_seed(0)
    for A, K in [(graph.adjacency(), 2), (graph.k_hop_adjacency(2), 3)]:
        layer = ChebGConv(5, 6, A, K=K).double()
        x = torch.randn(3, 12, 5, generator=g, dtype=torch.float64)
        want = layer(_node_major(x)).transpose(0, 1)
        got = sol.cheb_gconv(x, A, layer.weight.detach(), layer.bias.detach())
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)  # (the layer stores T_k in float32)


# ---------------------------------------------------------------------------- Exercise 2: ChebGAC fusion
def test_exercise_chebgac_fuse_accepts_the_solution():
    assert lesson06.check_chebgac_fuse(sol.chebgac_fuse, seed=0, verbose=False)
    assert lesson06.check_chebgac_fuse(sol.chebgac_fuse, seed=99, verbose=False)


def _linear(y1, y2, y3, w, b):
    return torch.nn.functional.linear(torch.cat([y1, y2, y3], -1), w, b)


@pytest.mark.parametrize(
    "wrong, mistake",
    [
        (lambda y1, y2, y3, w, b: torch.relu(_linear(y1, y2, y3, w, b)), "concatenation_only"),
        (lambda y1, y2, y3, w, b: torch.relu(_linear(y1, y2, y3, w, b)) + y1 * y2 + y2 * y3, "relu_before_sum"),
        (lambda y1, y2, y3, w, b: torch.relu(_linear(y1, y2, y3, w, b) + y1 * y3 + y2 * y3), "wrong_scale_pair"),
        (lambda y1, y2, y3, w, b: _linear(y1, y2, y3, w, b) + y1 * y2 + y2 * y3, "no_relu"),
    ],
)
def test_exercise_chebgac_fuse_rejects_a_typical_mistake(wrong, mistake):
    r = lesson06.check_chebgac_fuse(wrong, seed=0, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_chebgac_fuse_rejects_a_sum_without_the_linear_term():
    r = lesson06.check_chebgac_fuse(lambda y1, y2, y3, w, b: torch.relu(y1 * y2 + y2 * y3), seed=0, verbose=False)
    assert not r and r.attempted and r.mistake is None


def test_exercise_chebgac_fuse_solution_equals_gspfk_chebgac():
    torch.manual_seed(0)
    gac = ChebGAC(3, 12).double()
    x = _node_major(torch.randn(4, 12, 3, dtype=torch.float64))
    ys = [b(x).transpose(0, 1) for b in gac.branches]
    got = sol.chebgac_fuse(*ys, gac.fuse.weight, gac.fuse.bias)
    torch.testing.assert_close(got, gac(x).transpose(0, 1))


# ---------------------------------------------------------------------------- Exercise 3: masked softmax
def test_exercise_semgconv_softmax_accepts_the_solution():
    assert lesson06.check_semgconv_softmax(sol.semgconv_softmax, seed=0, verbose=False)
    assert lesson06.check_semgconv_softmax(sol.semgconv_softmax, seed=5, verbose=False)


def _exp_normalise(M, mask):  # a correct answer written another way
    e = torch.exp(M - M.max()) * mask
    return e / e.sum(-1, keepdim=True)


@pytest.mark.parametrize(
    "wrong, mistake",
    [
        (lambda M, mask: torch.softmax(M, dim=1) * mask, "softmax_before_mask"),
        (lambda M, mask: torch.softmax(M * mask.double(), dim=1), "product_mask"),
        (lambda M, mask: torch.softmax(torch.where(mask, M, -torch.inf), dim=0), "softmax_wrong_dim"),
    ],
)
def test_exercise_semgconv_softmax_rejects_a_typical_mistake(wrong, mistake):
    r = lesson06.check_semgconv_softmax(wrong, seed=0, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_semgconv_softmax_accepts_another_correct_form_and_matches_gspfk():
    assert lesson06.check_semgconv_softmax(_exp_normalise, seed=1, verbose=False)
    torch.manual_seed(0)
    conv = SemGConv(4, 4)
    with torch.no_grad():
        conv.M.normal_()
    logits = torch.randn(12, 12)  # anything outside the mask
    logits[conv.mask] = conv.M.detach()
    torch.testing.assert_close(sol.semgconv_softmax(logits, conv.mask), conv.soft_adjacency().detach())


# ---------------------------------------------------------------------------- Exercise 4: LAM-GConv
def test_exercise_lam_normalized_adjacency_accepts_the_solution():
    assert lesson06.check_lam_normalized_adjacency(sol.lam_normalized_adjacency, seed=0, verbose=False)
    assert lesson06.check_lam_normalized_adjacency(sol.lam_normalized_adjacency, seed=11, verbose=False)


def _lam(A, *, loop=True, degree_with_loop=True, symmetric=True, axis=1):
    A_hat = A + torch.eye(12, dtype=A.dtype) if loop else A
    deg = (A_hat if degree_with_loop else A).sum(axis)
    if not symmetric:
        return A_hat / deg[:, None]
    D = torch.diag(deg**-0.5)
    return D @ A_hat @ D


@pytest.mark.parametrize(
    "slip, mistake",
    [
        (dict(degree_with_loop=False), "degree_without_self_loop"),
        (dict(loop=False, degree_with_loop=False), "no_self_loop"),
        (dict(symmetric=False), "row_normalised"),
        (dict(axis=0), "column_sums"),
    ],
)
def test_exercise_lam_normalized_adjacency_rejects_a_typical_mistake(slip, mistake):
    r = lesson06.check_lam_normalized_adjacency(lambda A: _lam(A, **slip), seed=0, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_lam_normalized_adjacency_solution_equals_gspfk_layer():
    torch.manual_seed(0)
    layer = LAMGConv(4, 4)
    with torch.no_grad():
        layer.A.mul_(0.5 + torch.rand(12, 12))
    assert lesson06.check_lam_normalized_adjacency(lambda A: _lam(A), seed=2, verbose=False)
    torch.testing.assert_close(sol.lam_normalized_adjacency(layer.A.detach()), layer.normalized_adjacency().detach())


# ---------------------------------------------------------------------------- stubs
def test_exercise_lesson06_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    checkers = [
        lesson06.check_cheb_gconv,
        lesson06.check_chebgac_fuse,
        lesson06.check_semgconv_softmax,
        lesson06.check_lam_normalized_adjacency,
    ]
    monkeypatch.setenv("GSPFK_FAST", "0")
    for check in checkers:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    for check in checkers:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted and r.used_reference and r.reference_passed
