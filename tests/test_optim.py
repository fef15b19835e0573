"""MuonWithAdamW: its AdamW half equals torch.optim.AdamW, its Muon half torch.optim.Muon (up to the
bfloat16 rounding torch's Newton-Schulz uses), and the grouping puts hidden matrices on Muon."""

import math

import pytest
import torch
from torch import nn

from gspfk.learning.optim import NS_COEFFICIENTS, MuonWithAdamW, muon_parameter_groups, newton_schulz_orthogonalize
from gspfk.nn.models import ResMLP


def _run(opt_factory, steps=5, seed=0):
    torch.manual_seed(seed)
    W = nn.Parameter(torch.randn(48, 64))
    b = nn.Parameter(torch.randn(64))
    opt = opt_factory(W, b)
    gen = torch.Generator().manual_seed(1)
    for _ in range(steps):
        x = torch.randn(16, 48, generator=gen)
        loss = ((x @ W + b).tanh() ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return W.detach(), b.detach()


def test_adamw_half_equals_torch():
    kw = dict(lr=3e-3, weight_decay=0.01)
    ours = _run(lambda W, b: MuonWithAdamW([{"params": [W, b], "use_muon": False}], **kw))
    ref = _run(lambda W, b: torch.optim.AdamW([W, b], **kw))
    for a, r in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, r, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("shape", [(40, 96), (96, 40)])
def test_newton_schulz_is_torchs_in_its_dtype(shape):
    """Given bfloat16, our iteration is torch.optim.Muon's bit for bit: the only difference is that
    ours keeps float32 weights in float32."""
    torch_ns = getattr(torch.optim, "_muon", None)
    if torch_ns is None or not hasattr(torch_ns, "_zeropower_via_newtonschulz"):
        pytest.skip("this torch has no torch.optim._muon._zeropower_via_newtonschulz")
    G = torch.randn(shape, generator=torch.Generator().manual_seed(0))
    ref = torch_ns._zeropower_via_newtonschulz(G, NS_COEFFICIENTS, 5, 1e-7)
    ours = newton_schulz_orthogonalize(G.bfloat16())
    assert ours.dtype == ref.dtype == torch.bfloat16
    assert torch.equal(ours, ref)


def test_muon_half_follows_torch():
    kw = dict(lr=2e-3, weight_decay=0.01)
    ours = _run(
        lambda W, b: MuonWithAdamW([{"params": [W], "use_muon": True}, {"params": [b], "use_muon": False}], **kw)
    )
    ref = _run(
        lambda W, b: _Pair(torch.optim.Muon([W], adjust_lr_fn="match_rms_adamw", **kw), torch.optim.AdamW([b], **kw))
    )
    start = _run(lambda W, b: _Pair(), steps=0)
    d_ours, d_ref = (ours[0] - start[0]).flatten(), (ref[0] - start[0]).flatten()
    assert d_ref.norm() > 1e-3  # the comparison is not between two unmoved weights
    # five steps apart only by torch's bfloat16 rounding (0.9987 and 0.9988 measured)
    assert torch.nn.functional.cosine_similarity(d_ours, d_ref, dim=0) > 0.995
    assert abs(float(d_ours.norm() / d_ref.norm()) - 1) < 0.005
    # (the bias sees gradients through slightly different W)
    torch.testing.assert_close(ours[1], ref[1], rtol=0, atol=1e-4)


class _Pair:
    def __init__(self, *opts):
        self.opts = opts

    def zero_grad(self):
        for o in self.opts:
            o.zero_grad()

    def step(self):
        for o in self.opts:
            o.step()


@pytest.mark.parametrize("shape", [(40, 96), (96, 40)])
def test_newton_schulz_orthogonalizes(shape):
    G = torch.randn(shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    U = newton_schulz_orthogonalize(G)
    assert U.shape == G.shape
    s = torch.linalg.svdvals(U)
    assert s.min() > 0.5 and s.max() < 1.5  # the quintic iteration's band, not exactly 1
    U_exact, _, Vh = torch.linalg.svd(G, full_matrices=False)
    cos = (U * (U_exact @ Vh)).sum() / (U.norm() * (U_exact @ Vh).norm())
    assert cos > 0.95  # the same direction as the exact polar factor
    with pytest.raises(ValueError, match="matrices"):
        newton_schulz_orthogonalize(torch.ones(3))


def test_groups_and_errors():
    model = ResMLP(width=64, blocks=2)
    muon, rest = muon_parameter_groups(model)
    assert {id(p) for p in muon["params"]} == {id(blk.fc1.weight) for blk in model.blocks} | {
        id(blk.fc2.weight) for blk in model.blocks
    }
    assert id(model.embed.weight) in {id(p) for p in rest["params"]}  # 64 x 6: the input layer
    assert id(model.head.weight) in {id(p) for p in rest["params"]}  # 12 x 64: the output layer
    with pytest.raises(ValueError, match="use_muon"):
        MuonWithAdamW(model.parameters())
    with pytest.raises(ValueError, match="2-D"):
        MuonWithAdamW([{"params": [model.embed.bias], "use_muon": True}])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(3, 40, 96), (2, 96, 40)])
def test_newton_schulz_of_a_stack_is_matrix_by_matrix(shape, dtype):
    G = torch.randn(shape, generator=torch.Generator().manual_seed(0), dtype=dtype)
    G[1] *= 1e3  # each matrix is normalised on its own, not by the stack's norm
    U = newton_schulz_orthogonalize(G)
    assert U.shape == G.shape and U.dtype == dtype
    tol = dict(rtol=1e-4, atol=1e-5) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-12)
    for k in range(shape[0]):
        torch.testing.assert_close(U[k], newton_schulz_orthogonalize(G[k]), **tol)
    with pytest.raises(ValueError, match="stacks"):
        newton_schulz_orthogonalize(torch.ones(2, 2, 3, 3))


def test_stacked_groups_give_muon_the_graph_weights():
    from gspfk import GSPGeometry
    from gspfk.learning.config import make_optimizer
    from gspfk.nn.models import build_model

    model = build_model("gct-fkp-small", GSPGeometry.paper())
    plain, _ = muon_parameter_groups(model)
    stacked, rest = muon_parameter_groups(model, stacked=True)
    semgconv = {id(m.W) for m in model.modules() if type(m).__name__ == "SemGConv" and min(m.W.shape[-2:]) >= 32}
    assert semgconv and not semgconv & {id(p) for p in plain["params"]}
    assert {id(p) for p in stacked["params"]} == {id(p) for p in plain["params"]} | semgconv
    assert all(p.ndim in (2, 3) for p in stacked["params"]) and all(
        p.ndim != 3 or min(p.shape[1:]) < 32 for p in rest["params"]
    )
    # one step moves every stacked weight, each W_k by the RMS Muon gives a matrix of its size
    opt = make_optimizer("muon-stacked", model, lr=1e-3)
    W = next(m.W for m in model.modules() if type(m).__name__ == "SemGConv" and id(m.W) in semgconv)
    before = W.detach().clone()
    for p in model.parameters():
        p.grad = torch.randn_like(p)
    opt.step()
    step = (W.detach() - before).flatten(1)
    assert step.norm(dim=1).min() > 0
    rms = step.pow(2).mean(1).sqrt()
    torch.testing.assert_close(
        rms,
        torch.full_like(rms, 1e-3 * 0.2 * math.sqrt(max(W.shape[1:])) / math.sqrt(min(W.shape[1:]))),
        rtol=0.5,
        atol=0,
    )
