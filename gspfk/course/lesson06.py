"""Exercises of lesson 06: a ChebGConv layer, eqs. (7)-(8) (the warm-up); SemGConv's masked softmax, eq. (13),
with a temperature and for batches of graphs; multi-head attention, eq. (14), restricted to a graph mask; the
fixed vector of eq. (15)'s operator on a weighted directed graph. The cases are the GSP graph, its k-hop graphs
(eq. (9)) and random weighted and directed graphs of other sizes."""

from __future__ import annotations

import math

import torch

from .. import graph
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson06 as solutions

__all__ = ["check_cheb_gconv", "check_masked_attention", "check_renorm_fixed_vector", "check_semgconv_softmax"]

_F64 = torch.float64


def _graphs() -> list[torch.Tensor]:
    """The physical graph (no self loops) and the self-loop k-hop graphs of eq. (9)."""
    return [graph.adjacency(), graph.k_hop_adjacency(1), graph.k_hop_adjacency(2), graph.k_hop_adjacency(3)]


def _weighted(A: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """A symmetric, positively weighted copy of a 0/1 adjacency (the pattern kept)."""
    W = 0.5 + torch.rand(A.shape, generator=g, dtype=_F64)
    return A * (W + W.T) / 2


def _random_graph(n: int, g: torch.Generator) -> torch.Tensor:
    """A symmetric weighted graph of n vertices, connected (a ring plus random chords), no self loops."""
    P = ((torch.rand(n, n, generator=g) < 0.3) | torch.roll(torch.eye(n, dtype=torch.bool), 1, dims=1)).triu(1)
    return _weighted((P | P.T).to(_F64), g)


# ---------------------------------------------------------------------------- Exercise 1: ChebGConv
def _cheb_cases(g: torch.Generator) -> list[Case]:
    cases = []
    # the first case has C_in == C_out, so that a transposed weight gives a wrong answer, not a crash
    for i, A in enumerate(_graphs() + [_weighted(graph.k_hop_adjacency(2), g), _random_graph(9, g)]):
        c_in, c_out = (4, 4) if i == 0 else (3 + i, 2 + 2 * i)
        K = 2 if i < 2 else 3
        B = 1 + int(torch.randint(3, (), generator=g))
        x = torch.randn(B, A.shape[0], c_in, generator=g, dtype=_F64)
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
    T, K = [eye, operator], w.shape[0]
    while len(T) < K + first_order + 1:
        T.append(2 * operator @ T[-1] - T[-2])
    n = K if terms is None else terms
    return sum(T[k + first_order] @ (x @ w[k]) for k in range(n)) + b


def _scaled(A, lambda_max=None):
    L = _laplacian(A)
    return 2 * L / (lambda_max or torch.linalg.eigvalsh(L).max()) - torch.eye(A.shape[0], dtype=A.dtype)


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
                "check the shapes of eq. (8)'s product X W_k: features (B, N, C_in), weight[k] (C_in, C_out).",
                lambda x, A, w, b: _cheb_with(x, A, w.transpose(1, 2), b, _scaled(A)),
                recipe="x @ weight[k], not x @ weight[k].T.",
            ),
            Mistake(
                "unscaled_laplacian",
                "take the polynomials of the scaled Laplacian L~ = 2 L / lambda_max - I of eq. (7), "
                "not of L itself (L's spectrum is [0, lambda_max], where T_k grows without bound).",
                lambda x, A, w, b: _cheb_with(x, A, w, b, _laplacian(A)),
            ),
            Mistake(
                "lambda_max_assumed_2",
                "lambda_max is 2 only for a bipartite graph (the end of section 2): the self-loop and "
                "weighted graphs have another one.",
                lambda x, A, w, b: _cheb_with(x, A, w, b, _scaled(A, 2.0)),
                recipe="compute it from the graph you are given: torch.linalg.eigvalsh(L).max().",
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
        idea="reread section 2: eq. (7) builds L and rescales it with the lambda_max of the given graph, "
        "eq. (8) sums K terms with one weight matrix each.",
        recipe="L = I - D^-1/2 A D^-1/2, L~ = 2L/lambda_max - I, T_0 = I, T_1 = L~, "
        "T_k = 2 L~ T_{k-1} - T_{k-2}; out = sum_k T_k @ (x @ weight[k]) + bias.",
    )
)


# ---------------------------------------------------------------------------- Exercise 2: masked softmax
def _directed_mask(n: int, g: torch.Generator, p: float = 0.3) -> torch.Tensor:
    """A random directed pattern of n vertices with the diagonal True (every row has an entry)."""
    return (torch.rand(n, n, generator=g) < p) | torch.eye(n, dtype=torch.bool)


def _softmax_cases(g: torch.Generator) -> list[Case]:
    """Logits (12, 12) for 4 masks, (3, 7, 7) for one, (2, 20, 20) for 2; temperatures other than 1;
    the logits are not symmetric, so a softmax over the wrong axis gives a different matrix."""
    prism = [graph.adjacency(self_loops=True) > 0] + [graph.k_hop_adjacency(k) > 0 for k in (2, 3)]
    masks12 = torch.stack(prism + [_directed_mask(12, g)])  # (4, 12, 12)
    cases = [Case((torch.randn(12, 12, generator=g, dtype=_F64) * 2, masks12, 0.5))]
    cases.append(Case((torch.randn(3, 7, 7, generator=g, dtype=_F64) * 2, _directed_mask(7, g, 0.4), 2.5)))
    masks20 = torch.stack([_directed_mask(20, g) for _ in range(2)])
    cases.append(Case((torch.randn(2, 20, 20, generator=g, dtype=_F64) * 3, masks20, 0.3)))
    return cases


def _masked_softmax(M, mask, T, dim=-1):
    return torch.softmax(torch.where(mask, M / T, torch.full_like(M / T, float("-inf"))), dim)


check_semgconv_softmax = register(
    Exercise(
        "semgconv_softmax",
        "SemGConv's masked softmax, eq. (13), with a temperature and for batches of graphs",
        solutions.semgconv_softmax,
        _softmax_cases,
        compare=allclose(atol=1e-10),
        mistakes=[
            Mistake(
                "softmax_before_mask",
                "masking after the softmax leaves rows that do not sum to 1: reread section 4 on why the "
                "mask must act before the softmax.",
                lambda M, mask, T: torch.softmax(M / T, -1) * mask,
                recipe="put -inf outside the mask first (torch.where broadcasts the mask and the logits "
                "against each other), then take the softmax over the last axis.",
            ),
            Mistake(
                "product_mask",
                "M * A sets the non-edges to 0, and exp(0) = 1 still gives them weight: reread the "
                "literal reading of eq. (13) in section 4.",
                lambda M, mask, T: torch.softmax(M / T * mask, -1),
            ),
            Mistake(
                "softmax_wrong_dim",
                "row i is vertex i's weights over its neighbours j: with batch axes in front, which axis is j?",
                lambda M, mask, T: _masked_softmax(M, mask, T, dim=-2),
                recipe="normalise over dim=-1 (the last axis), which is j whatever the batch axes are.",
            ),
            Mistake(
                "temperature_multiplied",
                "a temperature T divides the logits: a large T flattens the weights towards uniform over "
                "the neighbours, a small T sharpens them towards the largest logit.",
                lambda M, mask, T: _masked_softmax(M * T * T, mask, T),
            ),
            Mistake(
                "temperature_ignored",
                "your weights do not depend on the temperature: the softmax is of m_ij / T.",
                lambda M, mask, T: _masked_softmax(M * T, mask, T),
            ),
        ],
        idea="reread section 4 (eq. (13) and the -inf mask), then ask what broadcasting does with a (12, 12) "
        "tensor against a (4, 12, 12) one, and what dividing every logit by T does to a softmax.",
        recipe="z = logits / temperature; put -inf where the mask is False with torch.where(mask, z, -inf) "
        "(it broadcasts both ways); torch.softmax(..., dim=-1).",
    )
)


# ---------------------------------------------------------------------------- Exercise 3: masked attention
def _attention_cases(g: torch.Generator) -> list[Case]:
    """(C, heads, mask): the prism's pattern with 4 heads, directed masks (mask.T differs), a full mask."""
    setups = [
        (96, 4, graph.adjacency(self_loops=True) > 0),
        (24, 3, _directed_mask(12, g)),
        (20, 5, _directed_mask(9, g, 0.4)),
        (16, 1, _directed_mask(7, g)),
        (12, 6, torch.ones(10, 10, dtype=torch.bool)),
    ]
    cases = []
    for C, heads, mask in setups:
        B, N = 1 + int(torch.randint(3, (), generator=g)), mask.shape[0]
        x = torch.randn(B, N, C, generator=g, dtype=_F64)
        w_qkv = torch.randn(3 * C, C, generator=g, dtype=_F64) * (2.0 / C**0.5)  # peaked, not flat, weights
        b_qkv = torch.randn(3 * C, generator=g, dtype=_F64) * 0.1
        w_out = torch.randn(C, C, generator=g, dtype=_F64) / C**0.5
        b_out = torch.randn(C, generator=g, dtype=_F64) * 0.1
        cases.append(Case((x, w_qkv, b_qkv, w_out, b_out, heads, mask)))
    return cases


def _attention(x, w_qkv, b_qkv, w_out, b_out, heads, mask, *, how="mask", scale=None, interleaved=False):
    """Masked attention with one switchable slip: how in {"mask", "after", "product", "transposed"}."""
    B, N, C = x.shape
    d = C // heads
    if interleaved:  # channel c to head c % heads, and back the same way
        split = lambda t: t.reshape(B, N, d, heads).permute(0, 3, 1, 2)  # noqa: E731
        merge = lambda t: t.permute(0, 2, 3, 1).reshape(B, N, C)  # noqa: E731
    else:
        split = lambda t: t.reshape(B, N, heads, d).transpose(1, 2)  # noqa: E731
        merge = lambda t: t.transpose(1, 2).reshape(B, N, C)  # noqa: E731
    q, k, v = (split(t) for t in (x @ w_qkv.T + b_qkv).split(C, dim=-1))
    s = q @ k.transpose(-1, -2) / math.sqrt({None: d, "full": C}.get(scale, scale))
    m = mask.T if how == "transposed" else mask
    if how == "after":
        w = torch.softmax(s, -1) * m
    elif how == "product":
        w = torch.softmax(s * m, -1)
    else:
        w = torch.softmax(s.masked_fill(~m, float("-inf")), -1)
    return merge(w @ v) @ w_out.T + b_out


def _slip(**kw):
    return lambda *a: _attention(*a, **kw)


def _package_attention(x, w_qkv, b_qkv, w_out, b_out, heads, mask):
    """gspfk's MultiHeadAttention with these weights, called in one line (it attends to all vertices)."""
    from ..nn import MultiHeadAttention

    layer = MultiHeadAttention(x.shape[-1], heads).to(x.dtype)
    with torch.no_grad():
        layer.qkv.weight.copy_(w_qkv), layer.qkv.bias.copy_(b_qkv)
        layer.out.weight.copy_(w_out), layer.out.bias.copy_(b_out)
        return layer(x.transpose(0, 1)).transpose(0, 1)


# the name the forbidden-call hint shows: the learner knows the public layer, not this helper
_package_attention.__qualname__ = "nn.MultiHeadAttention (dense: every vertex attends to all)"

check_masked_attention = register(
    Exercise(
        "masked_attention",
        "multi-head self-attention, eq. (14), restricted to a graph mask",
        solutions.masked_attention,
        _attention_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "mask_after_softmax",
                "masking the attention weights after the softmax leaves rows that do not sum to 1: the same "
                "question as SemGConv's mask in section 4.",
                _slip(how="after"),
            ),
            Mistake(
                "product_mask",
                "multiplying the scores by the 0/1 mask gives the non-edges a score of 0, and exp(0) = 1: "
                "they still get weight (section 4).",
                _slip(how="product"),
            ),
            Mistake(
                "mask_transposed",
                "mask[i, j] says that vertex i may attend to j, and row i of the score matrix is query i: "
                "with a directed mask the orientation matters.",
                _slip(how="transposed"),
            ),
            Mistake(
                "scale_full_width",
                "reread why eq. (14) scales the scores (section 5): whose dot products are they, and how "
                "many channels does each of those vectors have?",
                _slip(scale="full"),
                recipe="d_k is the width of one head, C // heads: divide by sqrt(C // heads).",
            ),
            Mistake(
                "no_scale",
                "the scores are Q K^T / sqrt(d_k), eq. (14): the scaling is missing.",
                _slip(scale=1.0),
            ),
            Mistake(
                "heads_interleaved",
                "each head owns C // heads consecutive channels of Q, K and V (section 5, the mhsa cell); "
                "your split hands channel c to head c % heads.",
                _slip(interleaved=True),
            ),
        ],
        idea="reread section 5's from-scratch attention and section 4's mask: the mask acts on each head's "
        "(N, N) score matrix, before the softmax.",
        recipe="qkv = x @ qkv_weight.T + qkv_bias; split into Q, K, V (C each), each reshaped (B, N, heads, d) "
        "and transposed to (B, heads, N, d); scores = Q K^T / sqrt(d); masked_fill(~mask, -inf); softmax over "
        "the last axis; @ V; back to (B, N, C); @ out_weight.T + out_bias.",
        forbidden=(_package_attention,),
    )
)


# ---------------------------------------------------------------------------- Exercise 4: the fixed vector
def _directed_graph(n: int, g: torch.Generator) -> torch.Tensor:
    """Strongly connected (a directed ring plus random arcs), weights in [0.2, 3), no self loops."""
    ring = torch.roll(torch.eye(n, dtype=torch.bool), 1, dims=1)
    P = ((torch.rand(n, n, generator=g) < 0.3) | ring) & ~torch.eye(n, dtype=torch.bool)
    return P * (0.2 + 2.8 * torch.rand(n, n, generator=g, dtype=_F64))


def _renorm_cases(g: torch.Generator) -> list[Case]:
    prism = graph.adjacency() * (0.3 + torch.rand(12, 12, generator=g, dtype=_F64))  # learned: not symmetric
    return [Case((prism,))] + [Case((_directed_graph(n, g),)) for n in (8, 15, 30)]


def _renorm_operator(A: torch.Tensor) -> torch.Tensor:
    A_hat = A + torch.eye(A.shape[0], dtype=A.dtype)
    d = A_hat.sum(-1).rsqrt()
    return d[:, None] * A_hat * d[None, :]


def _left_vector(A):
    """The positive unit vector u with u^T N = u^T: the left eigenvector, not the one asked for."""
    vals, vecs = torch.linalg.eig(_renorm_operator(A).T)
    return torch.nn.functional.normalize(vecs[:, int((vals - 1).abs().argmin())].real.abs(), dim=0)


def _fixed_vector_compare(got, want, case: Case) -> str | None:
    """Right when ``got`` is the positive unit vector with N v = v; else the property that fails."""
    try:
        v = torch.as_tensor(got, dtype=_F64)
    except (TypeError, ValueError, RuntimeError):
        return f"expected a tensor of shape (N,), got {type(got).__name__}"
    (A,) = case.args
    if v.shape != (A.shape[0],):
        return f"expected shape ({A.shape[0]},), one entry a vertex, got {tuple(v.shape)}"
    if torch.allclose(v, torch.as_tensor(want, dtype=_F64), atol=1e-10, rtol=1e-8):
        return None
    if abs(float(v.norm()) - 1) > 1e-8:
        return f"your vector has length {float(v.norm()):.4g}, not 1"
    if float(v.min()) <= 0:
        return "your vector has entries <= 0: the vector asked for is positive"
    gap = float((_renorm_operator(A) @ v - v).norm())
    return None if gap < 1e-9 else f"N v - v has length {gap:.2e}: your vector is not fixed by the operator"


def _from_degrees(A, *, loop=True, axis=-1, power=0.5):
    A_hat = A + torch.eye(A.shape[0], dtype=A.dtype) if loop else A
    return torch.nn.functional.normalize(A_hat.sum(axis) ** power, dim=0)


check_renorm_fixed_vector = register(
    Exercise(
        "renorm_fixed_vector",
        "the fixed vector of eq. (15)'s operator on a weighted directed graph",
        solutions.renorm_fixed_vector,
        _renorm_cases,
        compare=_fixed_vector_compare,
        compare_case=True,
        mistakes=[
            Mistake(
                "constant_vector",
                "the constant vector is fixed on the bare prism, where every degree is 4: these graphs are "
                "weighted and directed, and their degrees differ.",
                lambda A: torch.full((A.shape[0],), A.shape[0] ** -0.5, dtype=A.dtype),
            ),
            Mistake(
                "left_eigenvector",
                "that vector satisfies u^T N = u^T: for a directed graph N is not symmetric, and its left "
                "and right eigenvectors differ. The exercise asks for N v = v.",
                _left_vector,
            ),
            Mistake(
                "column_sums",
                "D^ holds the row sums of A + I (section 5, as LAM-GConv computes it): a vector built from "
                "the column sums is not fixed when A is not symmetric.",
                lambda A: _from_degrees(A, axis=0),
            ),
            Mistake(
                "degree_without_self_loop",
                "the degrees in eq. (15) are those of A + I, D + I: the self loop counts.",
                lambda A: _from_degrees(A, loop=False),
            ),
            Mistake(
                "degrees_not_square_root",
                "apply N to your vector by hand: D^-1/2 A^ D^-1/2 v. Which v makes D^-1/2 v a vector that "
                "A^ turns into the row sums d?",
                lambda A: _from_degrees(A, power=1.0),
            ),
        ],
        idea="apply N = D^-1/2 A^ D^-1/2 to a vector of the form D^a 1 and ask which power a makes "
        "A^ act on the constant vector, whose image is the row sums (section 5, eq. (15)).",
        recipe="d = row sums of A + I; A^ 1 = d, so N D^1/2 1 = D^-1/2 d = D^1/2 1: v = sqrt(d) / |sqrt(d)|. "
        "Check it numerically: N v - v should be ~1e-16.",
    )
)
