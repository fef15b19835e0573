"""Lesson 06's checkers accept the reference solutions and other right forms, reject the typical
wrong answers and the package's one-line call, tell a stub from an attempt, and the reference
solutions equal gspfk's layers with the same weights (or have the property the exercise asks for)."""

import pytest
import torch

from gspfk import graph
from gspfk.course import lesson06
from gspfk.course.solutions import lesson06 as sol
from gspfk.nn import ChebGConv, LAMGConv, MultiHeadAttention, SemGConv

F64 = torch.float64


def _node_major(x):
    return x.transpose(0, 1).contiguous()


def _mistakes_are_named(check, seed=0):
    for m in check.exercise.mistakes:
        r = check(m.output, seed=seed, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


# ---------------------------------------------------------------------------- Exercise 1: ChebGConv
def _cheb(x, A, w, b, *, scale=True, transpose=False, first=0, drop_last=False):
    """A learner's ChebGConv with one switchable slip."""
    eye = torch.eye(A.shape[0], dtype=x.dtype)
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
        eye = torch.eye(A.shape[0], dtype=x.dtype)
        d = A.sum(-1) ** -0.5
        Lt = -d[:, None] * A * d[None, :]
        return x @ w[0] + sum((Lt if k == 1 else 2 * Lt @ Lt - eye) @ x @ w[k] for k in range(1, w.shape[0])) + b

    r = lesson06.check_cheb_gconv(wrong, seed=3, verbose=False)
    assert not r and r.mistake == "lambda_max_assumed_2"


def test_exercise_cheb_gconv_solution_equals_gspfk_layer():
    g = torch.Generator().manual_seed(0)
    for A, K in [(graph.adjacency(), 2), (graph.k_hop_adjacency(2), 3)]:
        layer = ChebGConv(5, 6, A, K=K).double()
        x = torch.randn(3, 12, 5, generator=g, dtype=F64)
        want = layer(_node_major(x)).transpose(0, 1)
        got = sol.cheb_gconv(x, A, layer.weight.detach(), layer.bias.detach())
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)  # (the layer stores T_k in float32)


# ---------------------------------------------------------------------------- Exercise 2: masked softmax
@pytest.mark.parametrize("seed", [0, 5])
def test_exercise_semgconv_softmax_accepts_the_solution_and_another_form(seed):
    assert lesson06.check_semgconv_softmax(sol.semgconv_softmax, seed=seed, verbose=False)

    def exp_normalise(M, mask, T):  # a right answer written another way: exp, mask, divide
        M, mask = torch.broadcast_tensors(M, mask)
        e = torch.exp(M / T - (M / T).amax((-2, -1), keepdim=True)) * mask
        return e / e.sum(-1, keepdim=True)

    assert lesson06.check_semgconv_softmax(exp_normalise, seed=seed, verbose=False)


def test_exercise_semgconv_softmax_rejects_the_typical_mistakes():
    _mistakes_are_named(lesson06.check_semgconv_softmax)
    wrong_dim = lambda M, mask, T: torch.softmax(torch.where(mask, M / T, -torch.inf), dim=1)  # noqa: E731
    r = lesson06.check_semgconv_softmax(wrong_dim, seed=1, verbose=False)  # dim=1 is j only for 2-D tensors
    assert not r and r.attempted and r.mistake == "softmax_wrong_dim"


def test_exercise_semgconv_softmax_rows_sum_to_one_and_it_matches_gspfk():
    g = torch.Generator().manual_seed(2)
    masks = torch.rand(5, 9, 9, generator=g) < 0.3
    masks |= torch.eye(9, dtype=torch.bool)
    rho = sol.semgconv_softmax(torch.randn(9, 9, generator=g, dtype=F64), masks, 0.7)
    assert rho.shape == (5, 9, 9) and (rho[~masks] == 0).all()
    torch.testing.assert_close(rho.sum(-1), torch.ones(5, 9, dtype=F64))
    torch.manual_seed(0)
    conv = SemGConv(4, 4)
    with torch.no_grad():
        conv.M.normal_()
    logits = torch.randn(12, 12)  # anything outside the mask
    logits[conv.mask] = conv.M.detach()
    torch.testing.assert_close(sol.semgconv_softmax(logits, conv.mask, 1.0), conv.soft_adjacency().detach())


# ---------------------------------------------------------------------------- Exercise 3: masked attention
@pytest.mark.parametrize("seed", [0, 13])
def test_exercise_masked_attention_accepts_the_solution(seed):
    assert lesson06.check_masked_attention(sol.masked_attention, seed=seed, verbose=False)


def test_exercise_masked_attention_accepts_a_three_projection_form():
    def three(x, w_qkv, b_qkv, w_out, b_out, heads, mask):  # Q, K, V one at a time, per head in a loop
        C, d = x.shape[-1], x.shape[-1] // heads
        out = []
        for h in range(heads):
            q, k, v = (
                x @ w_qkv[i * C + h * d : i * C + (h + 1) * d].T + b_qkv[i * C + h * d : i * C + (h + 1) * d]
                for i in range(3)
            )
            s = (q @ k.transpose(-1, -2)) / d**0.5
            out.append(torch.softmax(torch.where(mask, s, -torch.inf), -1) @ v)
        return torch.cat(out, -1) @ w_out.T + b_out

    assert lesson06.check_masked_attention(three, seed=4, verbose=False)


def test_exercise_masked_attention_rejects_the_mistakes_and_the_unmasked_package_layer():
    _mistakes_are_named(lesson06.check_masked_attention)
    ex = lesson06.check_masked_attention.exercise
    assert ex.audit_forbidden(seed=0) == []
    r = lesson06.check_masked_attention(lesson06._package_attention, seed=0, verbose=False)
    assert not r and r.attempted and r.mistake.startswith("forbidden:")


def test_exercise_masked_attention_with_a_full_mask_is_gspfks_attention():
    torch.manual_seed(0)
    layer = MultiHeadAttention(24, heads=3).double()
    x = torch.randn(2, 12, 24, dtype=F64)
    full = torch.ones(12, 12, dtype=torch.bool)
    w = [t.detach() for t in (layer.qkv.weight, layer.qkv.bias, layer.out.weight, layer.out.bias)]
    torch.testing.assert_close(sol.masked_attention(x, *w, 3, full), _node_major(layer(_node_major(x))))
    mask = graph.adjacency(self_loops=True) > 0  # a masked vertex ignores a change far away
    x2 = x.clone()
    x2[:, 11] += 5.0
    far = (graph.shortest_path_distances()[0] > 1).nonzero().flatten()
    assert 11 in far.tolist()
    y, y2 = sol.masked_attention(x, *w, 3, mask), sol.masked_attention(x2, *w, 3, mask)
    torch.testing.assert_close(y[:, 0], y2[:, 0])


# ---------------------------------------------------------------------------- Exercise 4: the fixed vector
def test_exercise_renorm_fixed_vector_accepts_the_closed_form_and_a_numerical_eigenvector():
    assert lesson06.check_renorm_fixed_vector(sol.renorm_fixed_vector, seed=0, verbose=False)

    def numerical(A):  # the eigenvector of eigenvalue 1, from an eigensolver
        vals, vecs = torch.linalg.eig(lesson06._renorm_operator(A))
        v = vecs[:, int((vals - 1).abs().argmin())].real
        return v / v.norm() * torch.sign(v.sum())

    assert lesson06.check_renorm_fixed_vector(numerical, seed=9, verbose=False)


def test_exercise_renorm_fixed_vector_rejects_the_mistakes_and_names_the_property():
    _mistakes_are_named(lesson06.check_renorm_fixed_vector)
    check = lesson06.check_renorm_fixed_vector
    r = check(lambda A: -sol.renorm_fixed_vector(A), seed=0, verbose=False)
    assert not r and "positive" in r.message
    r = check(lambda A: 2 * sol.renorm_fixed_vector(A), seed=0, verbose=False)
    assert not r and "length" in r.message
    r = check(lambda A: sol.renorm_fixed_vector(A)[:-1], seed=0, verbose=False)
    assert not r and "shape" in r.message


def test_exercise_renorm_fixed_vector_is_the_eigenvector_of_gspfks_operator_with_spectrum_in_the_unit_disc():
    torch.manual_seed(0)
    layer = LAMGConv(4, 4).double()
    with torch.no_grad():
        layer.A.mul_(0.5 + torch.rand(12, 12, dtype=F64))  # learned: weighted, not symmetric
    N = layer.normalized_adjacency().detach()
    v = sol.renorm_fixed_vector(layer.A.detach())
    torch.testing.assert_close(N @ v, v)
    assert float(torch.linalg.eigvals(N).abs().max()) < 1 + 1e-9  # similar to the row-stochastic D^-1 A^


# ---------------------------------------------------------------------------- stubs
def test_exercise_lesson06_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    checkers = [
        lesson06.check_cheb_gconv,
        lesson06.check_semgconv_softmax,
        lesson06.check_masked_attention,
        lesson06.check_renorm_fixed_vector,
    ]
    monkeypatch.setenv("GSPFK_FAST", "0")
    for check in checkers:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    for check in checkers:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted and r.used_reference and r.reference_passed
