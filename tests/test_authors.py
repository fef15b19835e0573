"""gct-fkp-authors: the structure the authors' code has (notes.md), tested piece by piece."""

import torch

import gspfk
from gspfk import graph
from gspfk.nn import build_model
from gspfk.nn.authors import (
    AUTHORS_PARAMETER_COUNT,
    AuthorsGraphNet,
    AuthorsLayerNorm,
    GCTFKPAuthors,
    authors_hop_adjacency,
    authors_input_order,
    authors_operator,
)


def test_parameter_count_is_the_authors_and_the_unused_layer_is_frozen():
    model = build_model("gct-fkp-authors")
    assert sum(p.numel() for p in model.parameters()) == AUTHORS_PARAMETER_COUNT == 520_459
    frozen = [n for n, p in model.named_parameters() if not p.requires_grad]
    assert frozen and all(n.startswith("unused_input.") for n in frozen)
    assert sum(p.numel() for p in model.unused_input.parameters()) == 960
    # the paper-text model is a different network
    assert sum(p.numel() for p in build_model("gct-fkp").parameters()) != AUTHORS_PARAMETER_COUNT


def test_hop_lists_are_incomplete_where_the_notes_say():
    exact2, exact3 = (graph.shortest_path_distances() == k for k in (2, 3))
    A2, A3 = authors_hop_adjacency(2), authors_hop_adjacency(3)
    torch.testing.assert_close(A2.sum(1), torch.tensor([4.0] * 6 + [2.0] * 6, dtype=torch.float64))
    torch.testing.assert_close(A3.sum(1), torch.tensor([3.0] * 6 + [2.0] * 6, dtype=torch.float64))
    assert bool((A2 <= exact2.double()).all()) and bool((A3 <= exact3.double()).all())
    missing2 = {
        (i + 1, j + 1) for i, j in zip(*torch.nonzero(exact2.double() - A2, as_tuple=True), strict=True) if i < j
    }
    assert {(int(i), int(j)) for i, j in missing2} == {(7, 9), (7, 11), (8, 10), (8, 12), (9, 11), (10, 12)}
    torch.testing.assert_close(authors_hop_adjacency(1), graph.adjacency())


def test_chebgac_feeds_the_2_hop_graph_twice_and_never_the_3_hop():
    m = GCTFKPAuthors()
    ops = [b.cheb[1].double() for b in m.chebgac.branches]
    torch.testing.assert_close(ops[0], authors_operator(authors_hop_adjacency(1)), atol=1e-7, rtol=0)
    torch.testing.assert_close(ops[1], ops[2])
    assert not torch.allclose(ops[2], authors_operator(authors_hop_adjacency(3)).float().double())
    # K = 2 in their code sums T0, T1, T2 of the unscaled operator
    assert all(b.K == 3 for b in m.chebgac.branches)
    L = authors_operator(authors_hop_adjacency(1))
    T2 = 2 * L @ L - torch.eye(12, dtype=L.dtype)
    torch.testing.assert_close(m.pos_gconv.cheb[2].double(), T2, atol=1e-6, rtol=0)
    assert m.chebgac.fuse.in_features == 432 and m.chebgac.fuse.out_features == 144


def test_attention_layers_2_and_4_run_twice():
    m = GCTFKPAuthors().eval()
    calls = []
    for i, layer in enumerate(m.attn_blocks):
        layer.register_forward_hook(lambda mod, inp, out, i=i: calls.append(i))
    x = m.encode(gspfk.GSPGeometry.paper().home_leg_lengths_mm.float().expand(3, 6))
    m(x)
    assert calls == [0, 1, 1, 2, 3, 3]
    assert m.doubled_attention() == [1, 3]


def test_layer_norm_uses_the_unbiased_std_plus_eps():
    ln = AuthorsLayerNorm(4).double()
    x = torch.tensor([[1.0, 2.0, 3.0, 6.0]], dtype=torch.float64)
    std = x.std(unbiased=True)
    torch.testing.assert_close(ln(x), (x - x.mean()) / (std + 1e-6))
    assert not torch.allclose(ln(x), torch.nn.functional.layer_norm(x, (4,)))


def test_graphnet_shares_one_identity_adjacency():
    net = AuthorsGraphNet(8).double()
    torch.testing.assert_close(net.A.detach(), torch.eye(12, dtype=torch.float64))
    x = torch.randn(12, 2, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    h = torch.relu(net.fc1(x / (1 + 1e-5)))  # L = I / (1 + 1e-5) at start, for both layers
    torch.testing.assert_close(net(x), net.fc2(h / (1 + 1e-5)))
    assert sum(1 for n, _ in net.named_parameters() if n == "A") == 1


def test_input_is_incident_edges_in_neighbour_index_order_unscaled_cm():
    geom = gspfk.GSPGeometry.paper()
    legs = geom.home_leg_lengths_mm + torch.arange(6, dtype=torch.float64)
    m = GCTFKPAuthors(geom).double()
    X = m.encode(legs.unsqueeze(0))[0]
    pts = geom.points_mm
    for v in range(12):
        nbrs = sorted(u for a, b in geom.edges() for u, w in ((a, b), (b, a)) if w == v)
        want = []
        for u in nbrs:
            leg = {u, v} == {u % 6, u % 6 + 6}
            want.append(float(legs[u % 6]) if leg else float(torch.linalg.norm(pts[u] - pts[v])))
        torch.testing.assert_close(X[v], torch.tensor(want, dtype=torch.float64) / 10.0)
    assert authors_input_order()[1].tolist() == [1, 2, 0]  # base vertex 2: previous, next, leg
    assert authors_input_order()[7].tolist() == [0, 1, 2]  # top vertex 2: leg, previous, next


def test_decoders_and_loss_follow_the_code():
    m = GCTFKPAuthors()
    assert m.rot_gconv.out_channels == 4 and m.rot_mlp[0].in_features == 48
    assert [type(layer).__name__ for layer in m.pos_mlp] == ["Linear", "LeakyReLU", "BatchNorm1d", "Linear"]
    d = gspfk.make_dataset(gspfk.GSPGeometry.paper(), 8, seed=0)
    raw = (d.position_mm.float() / 10.0, d.rotation.float().reshape(8, 9))
    assert float(m.loss(raw, d.to(dtype=torch.float32))) < 1e-10  # exact outputs, zero loss
    p = raw[0] + 1.0  # 1 cm off on every axis: MSE 1
    assert abs(float(m.loss((p, raw[1]), d.to(dtype=torch.float32))) - 1.0) < 1e-5
