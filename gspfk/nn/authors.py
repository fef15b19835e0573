"""``gct-fkp-authors``: GCT-FKP as the authors' published code builds it, beside the paper-text model.

Written from facts about the authors' public code (FLAMEZZ5201/GCT-FKP), read for understanding and
never copied. They were checked by weight transfer: in float64 on the same input, gspfk's ChebConv,
ChebGAC, SemGConv, residual SemGConv block, multi-head attention and 9D SVD head reproduce the
authors' layers to ~1e-15 once the authors' graph constants are used. Their graph numbers the
vertices 1-6 (base ring 1-2-...-6-1) and 7-12 (top ring 7-...-12-7), legs i -- i+6 (1-based).
What the code does that the paper does not say:

* **Hop lists.** The 2- and 3-hop graphs of ChebGAC are typed by hand and incomplete: the 2-hop
  list lacks the six top-ring pairs (7-9, 7-11, 8-10, 8-12, 9-11, 10-12, 1-based), so a top vertex
  has 2-hop degree 2 instead of 4; the 3-hop list lacks 7-10, 8-11, 9-12. ChebGAC then feeds the
  2-hop graph to its second *and* third branch, so the 3-hop list is never used.
* **Graph operators.** Every adjacency is row-normalised with self loops, ``G = D^{-1}(A + I)``, and the
  Chebyshev polynomials are taken of ``L = I - G`` without rescaling (``lambda_max`` assumed 2);
  "K = 2" sums three terms ``T_0, T_1, T_2``.
* **ChebGAC fuse.** One dense ``Linear(3 * 12 * 12 -> 12 * 12)`` over all vertices and branches, not a
  per-vertex Linear of eq. (11); the input SemGConv (12 -> 96) has no BatchNorm or ReLU.
* **Attention.** Layers 2 and 4 (1-based) are each run twice, the second time with long skips:
  ``+ res1`` after block 2, ``+ res1 + res2`` after block 4. Dropout 0.1 on attention weights,
  sublayer outputs and SemGConv blocks. LayerNorm divides by the *unbiased* std plus eps (1e-6).
  LAM-GConv: one learnable ``A`` per GraphNet, starting at the identity and shared by its two layers,
  ``L = D^{-1/2} A D^{-1/2}`` with ``D`` the column sums + 1e-5, then ``Linear(L X)``.
* **Decoders.** Per head a ChebConv (96 -> 3 for position, 96 -> 4 for orientation: the paper says 9),
  flattened (36, 48), then ``Linear -> 24 -> LeakyReLU -> BatchNorm -> Linear`` to 3 and 9; the 9
  outputs are orthogonalised by SVD (eq. (16)).
* **Input and output.** No input normalisation: vertex i's three incident edge lengths in neighbour
  index order (for base vertices 2-5: previous, next, leg; for top vertices 2-5: leg, previous, next).
  Positions are in cm; we assume the edge lengths were too (the notes say only "no scaling").
  Loss: ``MSE(position cm) + 200 * MSE(R entries)``.
* **Parameters.** 520,459, of which 960 (an input ChebConv 3 -> 96 that ``forward`` never calls)
  take no part; it is kept, frozen, so the count and the state dict match theirs.

Not modelled: their training loop (float64 throughout, Adam re-created every epoch so its state is
reset, lr 1e-3 at their HEAD and 1e-4 before mid-2023, no shuffling, the "best" checkpoint chosen on
the training loss) and their logs (errors per axis as ``abs(pred - gt)`` with positions in cm: their
0.1 means 1 mm); gspfk trains this network with its own recipes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .. import graph
from ..data import FKDataset
from ..geometry import GSPGeometry
from ..graph import graph_geometric_message
from ..ik import Pose
from ..rotations import representation_to_matrix
from .base import PoseRegressor
from .layers import ChebGConv, MultiHeadAttention, SemGConv
from .losses import DEFAULT_BETA

__all__ = ["AUTHORS_PARAMETER_COUNT", "GCTFKPAuthors", "authors_hop_adjacency", "authors_input_order"]

#: What ``sum(p.numel() for p in net.parameters())`` prints for the authors' network.
AUTHORS_PARAMETER_COUNT = 520_459

# 1-based pairs the authors' hand-typed lists leave out (checked by weight transfer, see the module docstring)
_MISSING = {2: [(7, 9), (7, 11), (8, 10), (8, 12), (9, 11), (10, 12)], 3: [(7, 10), (8, 11), (9, 12)]}


def authors_hop_adjacency(k: int) -> torch.Tensor:
    """``(12, 12)`` 0/1 adjacency of the authors' k-hop edge list (k = 1, 2, 3), no self loops:
    the exact k-hop pairs of the prism minus the ones their lists leave out."""
    if k not in (1, 2, 3):
        raise ValueError(f"the authors' code has 1-, 2- and 3-hop lists, not k={k}")
    A = (graph.shortest_path_distances() == k).double()
    for i, j in _MISSING.get(k, []):
        A[i - 1, j - 1] = A[j - 1, i - 1] = 0.0
    return A


def authors_operator(A: torch.Tensor) -> torch.Tensor:
    """``L = I - D^{-1}(A + I)``: the unscaled Laplacian the authors' ChebConv takes of a row-normalised
    adjacency with self loops (its own ``D^{-1/2}`` is the identity there, every row summing to 1)."""
    A_hat = A + torch.eye(A.shape[0], dtype=A.dtype)
    return torch.eye(A.shape[0], dtype=A.dtype) - A_hat / A_hat.sum(1, keepdim=True)


def authors_input_order() -> torch.Tensor:
    """``(12, 3)`` long: for each vertex, which columns of the eq. (6) message (leg, previous, next)
    the authors' input holds, in their order (incident edges sorted by neighbour index)."""
    order = torch.empty(12, 3, dtype=torch.long)
    for v in range(12):
        ring0 = 0 if v < 6 else 6
        prev, nxt, leg = ring0 + (v - ring0 - 1) % 6, ring0 + (v - ring0 + 1) % 6, (v + 6) % 12
        column = {leg: 0, prev: 1, nxt: 2}
        order[v] = torch.tensor([column[u] for u in sorted(column)])
    return order


class AuthorsLayerNorm(nn.Module):
    r""":math:`a (x - \mu) / (\sigma_{unbiased} + \epsilon) + b` over the last dimension (eps outside the root)."""

    def __init__(self, channels: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = x.mean(-1, keepdim=True)
        return self.weight * (x - mean) / (x.std(-1, keepdim=True) + self.eps) + self.bias


class AuthorsGraphNet(nn.Module):
    r"""Two LAM-GConv layers sharing one learnable adjacency :math:`A` (identity at start):
    :math:`X' = W_2 L\,\mathrm{ReLU}(W_1 L X + b_1) + b_2`, :math:`L = D^{-1/2} A D^{-1/2}`,
    :math:`D = \mathrm{diag}(\mathbf 1^T A) + 10^{-5}`."""

    def __init__(self, channels: int, n_vertices: int = 12):
        super().__init__()
        self.A = nn.Parameter(torch.eye(n_vertices))
        self.fc1 = nn.Linear(channels, 2 * channels)
        self.fc2 = nn.Linear(2 * channels, channels)

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.A.copy_(torch.eye(self.A.shape[0]))
        self.fc1.reset_parameters()
        self.fc2.reset_parameters()

    def operator(self) -> torch.Tensor:
        d = (self.A.sum(0) + 1e-5).rsqrt()
        return d[:, None] * self.A * d[None, :]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        N, B, _ = x.shape
        L = self.operator().to(x.dtype)
        h = F.relu(self.fc1((L @ x.reshape(N, -1)).view(N, B, -1)))
        return self.fc2((L @ h.reshape(N, -1)).view(N, B, -1))


class AuthorsGraAttention(nn.Module):
    """``x + drop(attn(LN(x)))`` then ``x + drop(GraphNet(LN(x)))``, with the authors' LayerNorm."""

    def __init__(self, channels: int, heads: int, dropout: float):
        super().__init__()
        self.norm1 = AuthorsLayerNorm(channels)
        self.attn = MultiHeadAttention(channels, heads, dropout)
        self.norm2 = AuthorsLayerNorm(channels)
        self.ffn = AuthorsGraphNet(channels)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x)))
        return x + self.drop(self.ffn(self.norm2(x)))


class AuthorsSemGConvBlock(nn.Module):
    """SemGConv -> BatchNorm -> ReLU -> dropout."""

    def __init__(self, channels: int, dropout: float):
        super().__init__()
        self.conv = SemGConv(channels, channels)
        self.bn = nn.BatchNorm1d(channels)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return self.drop(F.relu(self.bn(x.view(-1, x.shape[-1])))).view(x.shape)


class AuthorsResBlock(nn.Module):
    def __init__(self, channels: int, dropout: float):
        super().__init__()
        self.block1 = AuthorsSemGConvBlock(channels, dropout)
        self.block2 = AuthorsSemGConvBlock(channels, dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.block2(self.block1(x))


class AuthorsChebGAC(nn.Module):
    r"""Three ChebConv branches (1-hop, 2-hop, 2-hop again) and a dense fuse over all vertices:

    .. math:: X' = \mathrm{ReLU}(\mathrm{Linear}_{432 \to 144}(\mathrm{vec}[Y_1; Y_2; Y_3])
              + Y_1 \odot Y_2 + Y_2 \odot Y_3)
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 12, n_vertices: int = 12):
        super().__init__()
        ops = [authors_operator(authors_hop_adjacency(k)) for k in (1, 2, 2)]  # the code's bug: 2-hop twice
        self.branches = nn.ModuleList(ChebGConv(in_channels, out_channels, K=3, laplacian=L) for L in ops)
        self.fuse = nn.Linear(3 * n_vertices * out_channels, n_vertices * out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        N, B, _ = x.shape
        y1, y2, y3 = (b(x) for b in self.branches)
        # their layout: (B, 3 * N, C) flattened per pose, branch-major then vertex then channel
        flat = torch.stack([y1, y2, y3]).permute(2, 0, 1, 3).reshape(B, -1)
        z0 = self.fuse(flat).view(B, N, -1).transpose(0, 1)
        return F.relu(z0 + y1 * y2 + y2 * y3)


class GCTFKPAuthors(PoseRegressor):
    """GCT-FKP as the authors' code builds it (see the module docstring for every difference).

    Args:
        geometry: the platform (its constant ring edges enter the input).
        hidden: feature width (96 in their code); blocks: encoder blocks (4; blocks 2, 4, ... run
            their attention twice with long skips); heads: attention heads (4); dropout: 0.1.
        input_unit_mm: the unit of the raw input lengths (10: cm).
        position_unit_mm: the unit of the position output (10: cm).
    """

    rotation = "9d"

    def __init__(
        self,
        geometry: GSPGeometry | None = None,
        hidden: int = 96,
        blocks: int = 4,
        heads: int = 4,
        dropout: float = 0.1,
        input_unit_mm: float = 10.0,
        position_unit_mm: float = 10.0,
    ):
        super().__init__()
        geometry = geometry or GSPGeometry.paper()
        self.config = dict(
            hidden=hidden,
            blocks=blocks,
            heads=heads,
            dropout=dropout,
            input_unit_mm=input_unit_mm,
            position_unit_mm=position_unit_mm,
        )
        self.geometry = geometry.to(dtype=torch.float64, device="cpu")
        self.register_buffer("input_order", authors_input_order())
        self.register_buffer("input_unit_mm", torch.tensor(float(input_unit_mm)))
        self.register_buffer("position_unit_mm", torch.tensor(float(position_unit_mm)))
        phys = authors_operator(authors_hop_adjacency(1))
        # in their network, never called by forward: frozen, kept for the parameter count and state dict
        self.unused_input = ChebGConv(3, hidden, K=3, laplacian=phys).requires_grad_(False)
        self.chebgac = AuthorsChebGAC(3, 12)
        self.embed = SemGConv(12, hidden)
        self.res_blocks = nn.ModuleList(AuthorsResBlock(hidden, dropout) for _ in range(blocks))
        self.attn_blocks = nn.ModuleList(AuthorsGraAttention(hidden, heads, dropout) for _ in range(blocks))
        self.pos_gconv = ChebGConv(hidden, 3, K=3, laplacian=phys)
        self.rot_gconv = ChebGConv(hidden, 4, K=3, laplacian=phys)
        self.pos_mlp = self._decoder(12 * 3, 3)
        self.rot_mlp = self._decoder(12 * 4, 9)

    @staticmethod
    def _decoder(in_features: int, out_features: int) -> nn.Sequential:
        return nn.Sequential(
            nn.Linear(in_features, 24), nn.LeakyReLU(), nn.BatchNorm1d(24), nn.Linear(24, out_features)
        )

    def doubled_attention(self) -> list[int]:
        """0-based indices of the attention layers that run twice (1 and 3 for 4 blocks)."""
        return [i for i in range(len(self.attn_blocks)) if i % 2 == 1]

    def encode(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` mm -> the authors' input ``(B, 12, 3)``: incident edge lengths per vertex in
        neighbour-index order, in ``input_unit_mm``, unnormalised."""
        X = graph_geometric_message(self.geometry.to(device=leg_lengths_mm.device), leg_lengths_mm.double())
        X = torch.gather(X, -1, self.input_order.expand_as(X))
        return (X / self.input_unit_mm.double()).to(self.input_unit_mm.dtype)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 12, 3)`` input -> ``(position in position_unit_mm (B, 3), raw 9D rotation (B, 9))``."""
        if x.dim() != 3 or x.shape[1:] != (12, 3):
            raise ValueError(f"gct-fkp-authors takes inputs of shape (B, 12, 3), got {tuple(x.shape)}")
        x = self.embed(self.chebgac(x.transpose(0, 1).contiguous()))
        skips = [x]
        for i, (res, att) in enumerate(zip(self.res_blocks, self.attn_blocks, strict=True)):
            x = att(res(x))
            if i % 2 == 1:  # run again, with every long skip so far (res1, then res1 + res2, ...)
                x = att(x) + sum(skips)
                skips.append(x)
        p = self.pos_mlp(self.pos_gconv(x).transpose(0, 1).flatten(1))
        r = self.rot_mlp(self.rot_gconv(x).transpose(0, 1).flatten(1))
        return p, r

    def decode(self, raw) -> Pose:
        p, r = raw
        return Pose(p * self.position_unit_mm, representation_to_matrix("9d", r))

    def loss(self, raw, target: FKDataset, *, beta: float = DEFAULT_BETA) -> torch.Tensor:
        """The code's loss: ``MSE(position in position_unit_mm) + beta * MSE(R entries)``."""
        p, r = raw
        R = representation_to_matrix("9d", r)
        dp = p - target.position_mm / self.position_unit_mm
        return (dp * dp).mean() + beta * ((R - target.rotation) ** 2).mean()

    def extra_repr(self) -> str:
        c = self.config
        return f"hidden={c['hidden']}, blocks={c['blocks']}, heads={c['heads']}, dropout={c['dropout']}"
