import math

import pytest
import torch

import gspfk
from gspfk import graph
from gspfk.nn import GCTFKP, ChebGAC, ChebGConv, LAMGConv, MultiHeadAttention, SemGConv, build_model, count_parameters

# A 3-vertex path 0 - 1 - 2: small enough to compute every layer by hand.
P3 = torch.tensor([[0.0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=torch.float64)
S = 1 / math.sqrt(2)


def _x(B=2, N=3, C=2, seed=0):
    return torch.randn(N, B, C, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def test_chebgconv_by_hand():
    conv = ChebGConv(2, 4, P3, K=2).double()
    # normalized Laplacian of P3 has eigenvalues 0, 1, 2 -> L~ = L - I = -D^-1/2 A D^-1/2
    Lt = torch.tensor([[0, -S, 0], [-S, 0, -S], [0, -S, 0]], dtype=torch.float64)
    assert torch.allclose(conv.cheb[1].double(), Lt, atol=1e-7)
    x = _x()
    W0, W1, b = conv.weight[0], conv.weight[1], conv.bias
    want = torch.stack([x[:, i] @ W0 + Lt @ x[:, i] @ W1 + b for i in range(2)], dim=1)
    assert torch.allclose(conv(x), want, atol=1e-6)
    assert "K=2" in repr(conv)


def test_semgconv_by_hand():
    conv = SemGConv(2, 3, P3 + torch.eye(3, dtype=torch.float64)).double()
    # M = 1 everywhere: row softmax over {self, neighbours} is uniform
    adj = torch.tensor([[1 / 2, 1 / 2, 0], [1 / 3, 1 / 3, 1 / 3], [0, 1 / 2, 1 / 2]], dtype=torch.float64)
    assert torch.allclose(conv.soft_adjacency(), adj)
    x = _x()
    W0, W1, b = conv.W[0], conv.W[1], conv.bias
    off = adj - torch.diag(adj.diagonal())
    want = torch.stack([torch.diag(adj.diagonal()) @ x[:, i] @ W0 + off @ x[:, i] @ W1 + b for i in range(2)], 1)
    assert torch.allclose(conv(x), want, atol=1e-10)


def test_lamgconv_by_hand():
    conv = LAMGConv(2, 3, P3).double()
    A_hat = P3 + torch.eye(3, dtype=torch.float64)
    d = A_hat.sum(1).rsqrt()  # D-hat = D + I
    norm = d[:, None] * A_hat * d[None, :]
    x = _x()
    want = torch.relu(torch.stack([norm @ conv.linear(x[:, i]) for i in range(2)], 1))
    assert torch.allclose(conv(x), want, atol=1e-10)


def test_chebgac_uses_1_2_3_hops_and_fusion():
    gac = ChebGAC(3, 12).double()
    for branch, k in zip(gac.branches, (1, 2, 3), strict=True):
        Lt = graph.scaled_laplacian(graph.k_hop_adjacency(k))
        assert torch.allclose(branch.cheb[1].double(), Lt, atol=1e-6)
        assert branch.cheb.shape[0] == 2  # T0, T1 (paper), not T0..T2 (authors' code)
    x = _x(B=4, N=12, C=3)
    y1, y2, y3 = (b(x) for b in gac.branches)
    want = torch.relu(gac.fuse(torch.cat([y1, y2, y3], -1)) + y1 * y2 + y2 * y3)
    assert torch.allclose(gac(x), want)


def test_attention_by_hand():
    mha = MultiHeadAttention(8, heads=2).double()
    x = _x(B=3, N=5, C=8)
    q, k, v = mha.qkv(x).split(8, dim=-1)
    outs = []
    for b in range(3):
        heads = []
        for h in range(2):
            sl = slice(4 * h, 4 * h + 4)
            a = torch.softmax(q[:, b, sl] @ k[:, b, sl].T / 2.0, dim=-1)  # sqrt(d_k) = 2
            heads.append(a @ v[:, b, sl])
        outs.append(torch.cat(heads, -1))
    want = mha.out(torch.stack(outs, 1))
    assert torch.allclose(mha(x), want, atol=1e-10)


def test_gct_fkp_shapes_and_params():
    torch.manual_seed(0)
    model = build_model("gct-fkp")
    n = count_parameters(model)
    assert 0.45e6 < n < 0.55e6  # paper: 0.52M
    assert 0.24e6 < count_parameters(build_model("gct-fkp-small")) < 0.31e6  # paper: 0.29M
    X = torch.randn(5, 12, 3) * 10 + 1000
    p, r = model(X)
    assert p.shape == (5, 3) and r.shape == (5, 9)
    legs = gspfk.GSPGeometry.paper().home_leg_lengths_mm.expand(2, 4, 6)
    pos, R = model.eval().predict(legs)
    assert pos.shape == (2, 4, 3) and R.shape == (2, 4, 3, 3)
    assert torch.allclose(torch.det(R), torch.ones(2, 4), atol=1e-5)
    with pytest.raises(ValueError, match=r"\(B, 12, 3\)"):
        model(torch.zeros(5, 6))


def test_eval_chunking_matches_one_pass():
    torch.manual_seed(0)
    model = build_model("gct-fkp", hidden=16, blocks=1).eval()
    X = torch.randn(300, 12, 3) * 10 + 1000
    with torch.no_grad():
        p1, r1 = model(X)
        model.inference_chunk = 64
        p2, r2 = model(X)
    assert torch.allclose(p1, p2, atol=1e-4) and torch.allclose(r1, r2, atol=1e-5)


@pytest.mark.parametrize(
    "name",
    [
        "gct-fkp-no-chebgac",
        "gct-fkp-single-decoder",
        "gct-fkp-6d",
        "gct-fkp-10d",
        "gct-fkp-quaternion",
        "gct-fkp-euler",
        "mlp-3",
    ],
)
def test_variants_run(name):
    model = build_model(name, **({"hidden": 16, "blocks": 1} if name.startswith("gct") else {"width": 32}))
    pos, R = model.eval().predict(gspfk.GSPGeometry.paper().home_leg_lengths_mm.expand(3, 6))
    assert pos.shape == (3, 3) and R.shape == (3, 3, 3)
    assert torch.isfinite(pos).all()


def test_ablations_change_the_model():
    full, no_gac, single = (build_model(n) for n in ("gct-fkp", "gct-fkp-no-chebgac", "gct-fkp-single-decoder"))
    assert isinstance(full, GCTFKP) and full.chebgac is not None and no_gac.chebgac is None
    assert hasattr(single, "head") and hasattr(single, "head") is not hasattr(full, "head")
    with pytest.raises(ValueError, match="unknown model"):
        build_model("resnet")


@pytest.mark.parametrize("name", ["gct-fkp", "mlp-2"])
def test_frozen_inference_equals_eager(name):
    from gspfk.nn import freeze_for_inference

    torch.manual_seed(0)
    kw = {"hidden": 16, "blocks": 1} if name.startswith("gct") else {"width": 32}
    model = build_model(name, **kw).eval()
    X = torch.randn(300, 12, 3) * 10 + 1000 if name.startswith("gct") else torch.randn(300, 6) * 50
    frozen = freeze_for_inference(model, X, chunk=128)  # 300 = 2 x 128 + 44: a ragged last chunk
    with torch.no_grad():
        want = model(X)
    got = frozen(X)
    if isinstance(want, tuple):
        assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(want, got, strict=True))
    else:
        assert torch.allclose(want, got, atol=1e-5)
