"""Exercises of lesson 06: GCT-FKP's layers (ChebGConv eqs. (7)-(8), the ChebGAC fusion eqs. (10)-(12),
SemGConv's masked softmax eq. (13), LAM-GConv's renormalisation eq. (15)).

Each checker grades the learner's function on fresh graphs and weights: the GSP graph and its
k-hop graphs (eq. (9)), plus random weighted graphs, with random features and weights.
"""

from __future__ import annotations

import torch

from .. import graph
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson06 as solutions

__all__ = ["check_cheb_gconv", "check_chebgac_fuse", "check_lam_normalized_adjacency", "check_semgconv_softmax"]

_F64 = torch.float64


def _graphs() -> list[torch.Tensor]:
    """The physical graph (no self loops) and the self-loop k-hop graphs of eq. (9)."""
    return [graph.adjacency(), graph.k_hop_adjacency(1), graph.k_hop_adjacency(2), graph.k_hop_adjacency(3)]


def _weighted(A: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """A symmetric, positively weighted copy of a 0/1 adjacency (the pattern kept)."""
    W = 0.5 + torch.rand(A.shape, generator=g, dtype=_F64)
    return A * (W + W.T) / 2


# ---------------------------------------------------------------------------- Exercise 1: ChebGConv
def _cheb_cases(g: torch.Generator) -> list[Case]:
    cases = []
    # the first case has C_in == C_out, so that a transposed weight gives a wrong answer, not a crash
    for i, A in enumerate(_graphs() + [_weighted(graph.k_hop_adjacency(2), g)]):
        c_in, c_out = (4, 4) if i == 0 else (3 + i, 2 + 2 * i)
        K = 2 if i < 2 else 3
        B = 1 + int(torch.randint(3, (), generator=g))
        x = torch.randn(B, 12, c_in, generator=g, dtype=_F64)
        w = torch.randn(K, c_in, c_out, generator=g, dtype=_F64) / c_in**0.5
        b = torch.randn(c_out, generator=g, dtype=_F64)
        cases.append(Case((x, A.clone(), w, b)))
    return cases


def _laplacian(A: torch.Tensor) -> torch.Tensor:
    d = A.sum(-1).rsqrt()
    return torch.eye(A.shape[0], dtype=A.dtype) - d[:, None] * A * d[None, :]


def _cheb_with(x, A, w, b, operator: torch.Tensor, first_order: int = 0, terms: int | None = None):
    """sum_k T_{k + first_order}(operator) X W_k + b over ``terms`` terms (default: all K)."""
    eye = torch.eye(A.shape[0], dtype=x.dtype)
    T = [eye, operator]
    K = w.shape[0]
    while len(T) < K + first_order + 1:
        T.append(2 * operator @ T[-1] - T[-2])
    n = K if terms is None else terms
    return sum(T[k + first_order] @ (x @ w[k]) for k in range(n)) + b


def _unscaled(x, A, w, b):
    return _cheb_with(x, A, w, b, _laplacian(A))


def _lambda_two(x, A, w, b):
    return _cheb_with(x, A, w, b, _laplacian(A) - torch.eye(A.shape[0], dtype=A.dtype))


def _scaled(A):
    L = _laplacian(A)
    return 2 * L / torch.linalg.eigvalsh(L).max() - torch.eye(A.shape[0], dtype=A.dtype)


check_cheb_gconv = register(
    Exercise(
        "cheb_gconv",
        "one ChebGConv layer, eqs. (7)-(8)",
        solutions.cheb_gconv,
        _cheb_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "transposed_weight",
                "X W_k multiplies the features (B, N, C_in) by W_k (C_in, C_out): x @ weight[k], not x @ weight[k].T.",
                lambda x, A, w, b: _cheb_with(x, A, w.transpose(1, 2), b, _scaled(A)),
            ),
            Mistake(
                "unscaled_laplacian",
                "take the polynomials of the scaled Laplacian L~ = 2 L / lambda_max - I of eq. (7), "
                "not of L itself (L's spectrum is [0, lambda_max], where T_k grows without bound).",
                _unscaled,
            ),
            Mistake(
                "lambda_max_assumed_2",
                "lambda_max is 2 only for a bipartite graph (the physical GSP graph is one); with self "
                "loops it is smaller: compute it with torch.linalg.eigvalsh(L).max().",
                _lambda_two,
            ),
            Mistake(
                "k_off_by_one_shifted",
                "the sum of eq. (8) starts at k = 0 with T_0 = I (the vertex's own features): "
                "weight[k] goes with T_k, not T_{k+1}.",
                lambda x, A, w, b: _cheb_with(x, A, w, b, _scaled(A), first_order=1),
            ),
            Mistake(
                "k_off_by_one_short",
                "eq. (8) sums K terms, k = 0 .. K-1, with K = weight.shape[0]: your sum stops one term early.",
                lambda x, A, w, b: _cheb_with(x, A, w, b, _scaled(A), terms=w.shape[0] - 1),
            ),
        ],
        hint="L = I - D^-1/2 A D^-1/2, L~ = 2L/lambda_max - I, T_0 = I, T_1 = L~, "
        "T_k = 2 L~ T_{k-1} - T_{k-2}; out = sum_k T_k @ (x @ weight[k]) + bias.",
    )
)


# ---------------------------------------------------------------------------- Exercise 2: ChebGAC fusion
def _fuse_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for c in (12, 5, 8):
        B = 1 + int(torch.randint(4, (), generator=g))
        y1, y2, y3 = (torch.randn(B, 12, c, generator=g, dtype=_F64) for _ in range(3))
        w = torch.randn(c, 3 * c, generator=g, dtype=_F64) / (3 * c) ** 0.5
        b = torch.randn(c, generator=g, dtype=_F64) * 0.1
        cases.append(Case((y1, y2, y3, w, b)))
    return cases


def _z0(y1, y2, y3, w, b):
    return torch.cat([y1, y2, y3], -1) @ w.T + b


check_chebgac_fuse = register(
    Exercise(
        "chebgac_fuse",
        "ChebGAC's multiscale fusion, eqs. (10)-(12)",
        solutions.chebgac_fuse,
        _fuse_cases,
        compare=allclose(atol=1e-10),
        mistakes=[
            Mistake(
                "concatenation_only",
                "that is GAC's concatenation fusion, which ChebGAC replaces: add the products "
                "Z1 = Y1 * Y2 and Z2 = Y2 * Y3 of eq. (11) to Z0 before the ReLU.",
                lambda y1, y2, y3, w, b: torch.relu(_z0(y1, y2, y3, w, b)),
            ),
            Mistake(
                "relu_before_sum",
                "eq. (12) applies sigma once, to the sum Z0 + Z1 + Z2, not to Z0 alone.",
                lambda y1, y2, y3, w, b: torch.relu(_z0(y1, y2, y3, w, b)) + y1 * y2 + y2 * y3,
            ),
            Mistake(
                "wrong_scale_pair",
                "eq. (11) multiplies neighbouring scales: Z1 = Y1 * Y2 (1- and 2-hop), Z2 = Y2 * Y3.",
                lambda y1, y2, y3, w, b: torch.relu(_z0(y1, y2, y3, w, b) + y1 * y3 + y2 * y3),
            ),
            Mistake(
                "no_relu",
                "eq. (12) ends with sigma = ReLU.",
                lambda y1, y2, y3, w, b: _z0(y1, y2, y3, w, b) + y1 * y2 + y2 * y3,
            ),
        ],
        hint="Y = cat([y1, y2, y3], -1); Z0 = Y @ weight.T + bias; out = relu(Z0 + y1*y2 + y2*y3).",
    )
)


# ---------------------------------------------------------------------------- Exercise 3: masked softmax
def _softmax_cases(g: torch.Generator) -> list[Case]:
    masks = [graph.adjacency(self_loops=True) > 0] + [graph.k_hop_adjacency(k) > 0 for k in (2, 3)]
    R = torch.rand(12, 12, generator=g) < 0.3
    masks.append(R | R.T | torch.eye(12, dtype=torch.bool))  # a random symmetric pattern
    # logits are not symmetric, so a softmax over the wrong axis gives a different matrix
    return [Case((torch.randn(12, 12, generator=g, dtype=_F64) * 2, m)) for m in masks]


check_semgconv_softmax = register(
    Exercise(
        "semgconv_softmax",
        "SemGConv's masked softmax, eq. (13)",
        solutions.semgconv_softmax,
        _softmax_cases,
        compare=allclose(atol=1e-10),
        mistakes=[
            Mistake(
                "softmax_before_mask",
                "masking after the softmax leaves rows that no longer sum to 1 (the non-edges took "
                "their share of exp): put -inf outside the mask first, then take the softmax.",
                lambda M, mask: torch.softmax(M, -1) * mask,
            ),
            Mistake(
                "product_mask",
                "M * A sets the non-edges to 0, and exp(0) = 1 still gives them weight: the mask must "
                "send them to -inf before the softmax.",
                lambda M, mask: torch.softmax(M * mask, -1),
            ),
            Mistake(
                "softmax_wrong_dim",
                "normalise each row (dim=-1: vertex i's weights over its neighbours j), not each column.",
                lambda M, mask: torch.softmax(M.masked_fill(~mask, float("-inf")), 0),
            ),
        ],
        hint="logits.masked_fill(~mask, float('-inf')), then torch.softmax(..., dim=-1).",
    )
)


# ---------------------------------------------------------------------------- Exercise 4: LAM-GConv
def _lam_cases(g: torch.Generator) -> list[Case]:
    A = graph.adjacency()
    cases = [Case((A.clone(),))]
    for _ in range(3):  # learned adjacencies drift off 0/1 and need not stay symmetric
        cases.append(Case((A * (0.3 + torch.rand(12, 12, generator=g, dtype=_F64)),)))
    return cases


def _sym(A_num, deg):
    d = deg.rsqrt()
    return d[:, None] * A_num * d[None, :]


def _eye(A):
    return torch.eye(A.shape[0], dtype=A.dtype)


check_lam_normalized_adjacency = register(
    Exercise(
        "lam_normalized_adjacency",
        "LAM-GConv's renormalised adjacency, eq. (15)",
        solutions.lam_normalized_adjacency,
        _lam_cases,
        compare=allclose(atol=1e-12),
        mistakes=[
            Mistake(
                "degree_without_self_loop",
                "eq. (15) normalises by D^ = D + I, the degrees of A + I: the self loop counts in the degree too.",
                lambda A: _sym(A + _eye(A), A.sum(-1)),
            ),
            Mistake(
                "no_self_loop",
                "the renormalisation trick adds the self loop, A^ = A + I, before normalising "
                "(without it a vertex forgets its own features).",
                lambda A: _sym(A, A.sum(-1)),
            ),
            Mistake(
                "column_sums",
                "a learned A need not be symmetric: D^ holds the row sums of A + I (sum over the last "
                "axis), as in LAM-GConv, not the column sums.",
                lambda A: _sym(A + _eye(A), (A + _eye(A)).sum(0)),
            ),
            Mistake(
                "row_normalised",
                "eq. (15) is symmetric, D^-1/2 A^ D^-1/2, not the random-walk D^-1 A^.",
                lambda A: (A + _eye(A)) / (A + _eye(A)).sum(-1, keepdim=True),
            ),
        ],
        hint="A_hat = A + I; d = A_hat.sum(-1) ** -0.5; return d[:, None] * A_hat * d[None, :].",
    )
)
