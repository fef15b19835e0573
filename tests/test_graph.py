import pytest
import torch

from gspfk import graph


def test_prism_hop_structure():
    d = graph.shortest_path_distances()
    assert d.shape == (12, 12) and torch.equal(d, d.T)
    for v in range(12):
        counts = [int((d[v] == k).sum()) for k in range(6)]
        assert counts == [1, 3, 4, 3, 1, 0]


def test_adjacency_edges_degree():
    A = graph.adjacency()
    assert int(A.sum()) == 36 and torch.equal(A, A.T)
    assert torch.all(A.sum(1) == 3)
    for i in range(6):
        assert A[i, i + 6] == 1  # leg
    assert A[0, 5] == 1 and A[6, 11] == 1  # rings close


@pytest.mark.parametrize("k, degree", [(1, 4), (2, 5), (3, 4)])
def test_k_hop_adjacency(k, degree):
    Ak = graph.k_hop_adjacency(k)
    d = graph.shortest_path_distances()
    assert torch.equal(Ak.bool(), (d == k) | (d == 0))
    assert torch.all(Ak.diagonal() == 1) and torch.all(Ak.sum(1) == degree)
    assert torch.equal(graph.k_hop_adjacency(1), graph.adjacency(self_loops=True))


def test_k_hop_bad_k():
    with pytest.raises(ValueError):
        graph.k_hop_adjacency(0)


@pytest.mark.parametrize("k, components", [(1, 1), (2, 2), (3, 1)])
def test_laplacian_spectra(k, components):
    A = graph.k_hop_adjacency(k)
    # The 2-hop graph alone splits the prism in two: {A_even, B_odd} and {A_odd, B_even}.
    assert int((graph.shortest_path_distances(A) == -1).any(1).sum() > 0) == (components > 1)
    L = graph.normalized_laplacian(A)
    ev = torch.linalg.eigvalsh(L)
    # normalized Laplacian: PSD, one zero eigenvalue per connected component, at most 2
    assert int((ev.abs() < 1e-9).sum()) == components
    assert ev[0] > -1e-12 and ev[-1] <= 2 + 1e-12
    Lt = graph.scaled_laplacian(A)
    evt = torch.linalg.eigvalsh(Lt)
    assert abs(evt[0] + 1) < 1e-12 and abs(evt[-1] - 1) < 1e-12


def test_prism_laplacian_closed_form():
    # Physical graph C6 x K2 (degree 3): eigenvalues of L are 1 - (2 cos(2 pi j / 6) +- 1) / 3.
    import math

    L = graph.normalized_laplacian(graph.adjacency())
    want = sorted(1 - (2 * math.cos(2 * math.pi * j / 6) + s) / 3 for j in range(6) for s in (1, -1))
    torch.testing.assert_close(
        torch.linalg.eigvalsh(L), torch.tensor(want, dtype=torch.float64), atol=1e-12, rtol=1e-05
    )


def test_chebyshev_recurrence():
    Lt = graph.scaled_laplacian(graph.k_hop_adjacency(2))
    T = graph.chebyshev_polynomials(Lt, 4)
    assert T.shape == (4, 12, 12)
    assert torch.equal(T[0], torch.eye(12, dtype=torch.float64)) and torch.equal(T[1], Lt)
    # T_k(cos t) = cos(k t) on the spectrum
    ev, V = torch.linalg.eigh(Lt)
    theta = torch.arccos(ev.clamp(-1, 1))
    for k in range(4):
        torch.testing.assert_close(V.T @ T[k] @ V, torch.diag(torch.cos(k * theta)), atol=1e-10, rtol=1e-05)
    assert graph.chebyshev_polynomials(Lt, 2).shape[0] == 2  # the paper's K = 2: T0, T1 only
