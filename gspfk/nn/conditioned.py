r"""Networks conditioned on the platform: one model for many 6-6 geometries (beyond the paper).

Every model elsewhere in :mod:`gspfk.nn` knows one platform, whose hinge points are constants of
its input scaling. A *conditioned* model takes the platform as an input beside the leg lengths:

.. math::

    (l \in \mathbb R^6,\; P = [A_1..A_6, B_1..B_6] \in \mathbb R^{12 \times 3})
    \;\mapsto\; (x_{\text{mm}}, R),

so ``predict(leg_lengths_mm, geometry)`` needs the geometry (a :class:`~gspfk.geometry.GSPGeometry`
for the whole batch, or a ``(..., 12, 3)`` tensor of hinge points per pose) and
``gspfk.forward_kinematics(geom, legs, init=model)`` passes its ``geom`` on. The features:

* the MLPs (``mlp-any``, ``resmlp-any``) see 48 numbers: the six leg displacements from the
  platform's own home legs :math:`l_i - \lVert B_i - A_i \rVert`, those six home legs, and the 36
  hinge coordinates;
* the graph network (``gct-fkp-any``) sees, at each of the 12 vertices, the graph-geometric message
  of eq. (6) with the platform's *real* ring-edge lengths (:func:`gspfk.graph.hinge_message`) beside
  the vertex's own coordinates: 6 channels a node, where GCT-FKP has 3.

Their default sizes have equal parameter counts (496k, GCT-FKP's), and all three share one head and
one loss, so that a comparison of them compares their trunks: a
standardised position and a 9D rotation orthogonalised by eq. (16) (SVD), trained on the mean
squared standardised position error plus the mean squared Frobenius rotation error. Every input and
output is standardised with statistics fitted on the training split (:meth:`ConditionedRegressor.fit_platform_scaling`),
kept in buffers so that the weights carry them.
"""

from __future__ import annotations

import math
import warnings

import torch
from torch import nn

from ..geometry import GSPGeometry, convert_pivot
from ..graph import hinge_message
from ..ik import Pose, check_leg_lengths
from ..platform import Platform
from ..rotations import representation_to_matrix
from .base import PoseRegressor
from .gctfkp import GCTFKP
from .layers import ChebGAC
from .resmlp import ResidualBlock

__all__ = [
    "FAMILY_DISTANCE_LIMIT",
    "FAMILY_SHAPE_LIMIT",
    "AnyPlatformGCTFKP",
    "AnyPlatformMLP",
    "AnyPlatformResMLP",
    "ConditionedRegressor",
    "OffFamilyWarning",
    "hinge_points_of",
]

#: Inputs of the MLPs: 6 leg displacements, 6 home legs, 36 hinge coordinates.
FLAT_FEATURES = 48
#: A platform is off a model's family when the root mean square of its standardised features at home
#: exceeds this many standard deviations (:meth:`ConditionedRegressor.family_distance`). Measured with
#: the shipped ``any-platform`` on 300 platforms of each regime of :func:`gspfk.platforms.family.sample_platforms`
#: (seed 11): at most 0.93 (calibration) and 2.02 (design); on the platforms where it is tens of mm
#: wrong: 3.4 (0.3x height), 6.7 (non-planar hinges), 19 (3x radius), 71 (Dietmaier's).
FAMILY_DISTANCE_LIMIT = 2.5
#: A platform is also off the family when its *shape* is one the family never takes, however close
#: each coordinate stays: the Mahalanobis distance of its standardised home features from the
#: family's, per feature (:meth:`ConditionedRegressor.family_shape_distance`). Measured with the
#: shipped ``any-platform`` on 300 fresh platforms of each regime (seed 12): at most 0.92 (calibration)
#: and 1.67 (design); a top whose hinges alternate +-50 mm in height, where the network is 12 mm
#: wrong (Euclidean median, 300 poses, seed 63) and ``family_distance`` says 0.35: 7.5 (3.8 at +-25 mm).
FAMILY_SHAPE_LIMIT = 3.0
#: The family's reference sample for the shape distance: platforms per training regime, their seed,
#: and the ridge added to the covariance (in standardised units; directions the family never moves
#: in then count 1/sqrt(ridge) a unit).
SHAPE_SAMPLE, SHAPE_SEED, SHAPE_RIDGE = 300, 11, 1e-3
_SHAPE_REFERENCES: dict = {}


class OffFamilyWarning(UserWarning):
    """A conditioned model was asked about a platform unlike those it was trained on."""


def hinge_points_of(geometry, batch: tuple[int, ...]) -> torch.Tensor:
    """``(*batch, 12, 3)`` float64 hinge points from a :class:`~gspfk.geometry.GSPGeometry` or
    :class:`~gspfk.platform.Platform` (one platform for the batch) or a tensor broadcastable to
    ``(*batch, 12, 3)`` (a platform per pose).

    Raises:
        ValueError: no geometry, or a tensor of the wrong shape.
    """
    if geometry is None:
        raise ValueError(
            "this model is conditioned on the platform: call predict(leg_lengths_mm, geometry) with a "
            "GSPGeometry or (..., 12, 3) hinge points (forward_kinematics passes its geom)"
        )
    geometry = _geometry_of(geometry)
    if isinstance(geometry, GSPGeometry):  # (its pivot only changes the pose's convention: predict converts)
        pts = torch.cat([geometry.base_points_mm, geometry.top_points_mm]).to(torch.float64)
    elif isinstance(geometry, torch.Tensor) and geometry.dim() >= 2 and tuple(geometry.shape[-2:]) == (12, 3):
        pts = geometry.to(torch.float64)
    else:
        shape = tuple(geometry.shape) if isinstance(geometry, torch.Tensor) else type(geometry).__name__
        raise ValueError(f"geometry must be a GSPGeometry or hinge points of shape (..., 12, 3), got {shape}")
    try:
        return pts.expand(tuple(batch) + (12, 3))
    except RuntimeError:
        legs = tuple(batch) + (6,)
        raise ValueError(f"hinge points of shape {tuple(pts.shape)} do not broadcast to legs {legs}") from None


def _geometry_of(geometry):
    """A :class:`~gspfk.platform.Platform`'s geometry; anything else as given."""
    return geometry.geometry if isinstance(geometry, Platform) else geometry


class ConditionedRegressor(PoseRegressor):
    """Base class of the conditioned models: the shared head, loss, scaling and ``predict``.

    Subclasses implement ``features(leg_lengths_mm (B, 6), hinge_points_mm (B, 12, 3))`` (float64,
    unscaled) and ``forward``; :meth:`encode` standardises the features with the fitted buffers
    ``feature_shift`` and ``feature_scale`` (shaped like one pose's features).
    """

    #: :func:`gspfk.solver.fk.forward_kinematics` passes its ``geom`` to ``predict`` when this is ``True``.
    needs_geometry: bool = True
    inference_chunk = 4096
    rotation = "9d"

    def _init_scaling(self, feature_shape: tuple[int, ...], rotation_weight: float) -> None:
        self.rotation_weight = float(rotation_weight)
        self.register_buffer("feature_shift", torch.zeros(feature_shape))
        self.register_buffer("feature_scale", torch.ones(feature_shape))
        self.register_buffer("position_shift_mm", torch.zeros(3))
        self.register_buffer("position_scale_mm", torch.full((3,), 50.0 / math.sqrt(3.0)))

    def features(self, leg_lengths_mm: torch.Tensor, hinge_points_mm: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def fit_platform_scaling(self, leg_lengths_mm, hinge_points_mm, position_mm) -> None:
        """Standardise every feature and the position on a training split (floors: 1e-3 of a unit,
        so a feature that never varies, like the base's z in the design regime, stays finite)."""
        f = self.features(leg_lengths_mm.double(), hinge_points_mm.double())
        self.feature_shift.copy_(f.mean(0))
        self.feature_scale.copy_(f.std(0).clamp_min(1e-3))
        self.position_shift_mm.copy_(position_mm.double().mean(0))
        self.position_scale_mm.copy_(position_mm.double().std(0).clamp_min(1e-3))

    def encode(self, leg_lengths_mm: torch.Tensor, hinge_points_mm: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, 6)`` legs and ``(B, 12, 3)`` hinge points (mm) -> standardised features, model dtype."""
        if hinge_points_mm is None:
            hinge_points_of(None, ())
        f = self.features(leg_lengths_mm.double(), hinge_points_mm.double())
        return ((f - self.feature_shift.double()) / self.feature_scale.double()).to(self.feature_scale.dtype)

    def decode(self, raw) -> Pose:
        p, r = raw
        return Pose(p * self.position_scale_mm + self.position_shift_mm, representation_to_matrix("9d", r))

    def loss(self, raw, target, *, beta: float | None = None) -> torch.Tensor:
        """Mean squared standardised position error + ``rotation_weight`` x mean squared Frobenius
        error of the SVD head's rotation (``target`` has ``position_mm`` and ``rotation``)."""
        p, r = raw
        dp = p - (target.position_mm - self.position_shift_mm) / self.position_scale_mm
        R = representation_to_matrix("9d", r)
        return (dp * dp).sum(-1).mean() + self.rotation_weight * ((R - target.rotation) ** 2).sum((-2, -1)).mean()

    def predict(self, leg_lengths_mm: torch.Tensor, geometry=None, batch_size: int | None = None) -> Pose:
        """Poses for leg lengths on the given platform(s), in eval mode and without gradients.

        Args:
            leg_lengths_mm: ``(..., 6)`` leg lengths, mm, any floating dtype and device.
            geometry: the platform, required: a :class:`~gspfk.geometry.GSPGeometry` or a
                :class:`~gspfk.platform.Platform` (any pivot: the pose is returned in its convention,
                :func:`gspfk.geometry.convert_pivot` of the one learned about the base origin), or
                hinge points broadcastable to ``(..., 12, 3)`` (poses about the base origin).
            batch_size: poses per chunk (default :attr:`inference_chunk`).

        Returns:
            :class:`~gspfk.ik.Pose` ``(position_mm (..., 3), rotation (..., 3, 3))`` in the dtype and on
            the device of ``leg_lengths_mm``.
        """
        check_leg_lengths(leg_lengths_mm)
        geometry = _geometry_of(geometry)
        pts = hinge_points_of(geometry, leg_lengths_mm.shape[:-1]).reshape(-1, 12, 3)
        if len(pts):
            self._warn_off_family(pts if not isinstance(geometry, GSPGeometry) else pts[:1])
        pose = self.predict_with(self, leg_lengths_mm, batch_size, context=pts)
        if isinstance(geometry, GSPGeometry) and geometry.pivot_name != "base":  # (learned about the base origin)
            pivot = geometry.pivot_mm.to(pose.rotation)
            pose = Pose(convert_pivot(pose.position_mm, pose.rotation, torch.zeros_like(pivot), pivot), pose.rotation)
        return pose

    def family_distance(self, geometry) -> torch.Tensor:
        """How far platforms lie from the family this model was trained on, in standard deviations:
        the root mean square of the standardised features of each platform's home pose (its own home
        legs), 0 at the mean platform of the training set.

        ``geometry``: a :class:`~gspfk.geometry.GSPGeometry` (returns ``()``) or hinge points
        ``(..., 12, 3)`` (returns ``(...)``). Above :data:`FAMILY_DISTANCE_LIMIT` the predictions
        cannot be trusted: :meth:`predict` warns (:class:`OffFamilyWarning`), and only the hybrid,
        ``gspfk.forward_kinematics(geom, legs, init=model)``, which is exact or flagged, can be."""
        z, lead = self._home_z(geometry)
        return self._rms(z).reshape(lead)

    def family_shape_distance(self, geometry) -> torch.Tensor:
        """How unlike the family's shapes platforms are: the Mahalanobis distance of their
        standardised home features from those of the family's reference sample (``SHAPE_SAMPLE``
        platforms of each regime the model was trained on, ``model.pretrained_info``), per feature.
        It sees what :meth:`family_distance` misses: coordinates each within the family's spread but
        moved together in a way it never moves them (alternate top hinges raised and lowered).

        ``geometry`` as :meth:`family_distance`. NaN where the model does not name its regimes (a
        model that was not trained on :func:`gspfk.platforms.family.sample_platforms` around the
        paper's platform). Above :data:`FAMILY_SHAPE_LIMIT`, :meth:`predict` warns."""
        z, lead = self._home_z(geometry)
        return self._mahalanobis(z).reshape(lead)

    @staticmethod
    def _rms(z: torch.Tensor) -> torch.Tensor:
        return z.pow(2).mean(1).sqrt()

    def _mahalanobis(self, z: torch.Tensor) -> torch.Tensor:
        regimes = ((getattr(self, "pretrained_info", None) or {}).get("platform_splits") or {}).get("regimes")
        if not regimes:
            return torch.full(z.shape[:1], math.nan, dtype=torch.float64)
        mu, precision = self._shape_reference(tuple(regimes))
        d = z - mu
        return ((d @ precision) * d).mean(1).sqrt()

    def _home_z(self, geometry) -> tuple[torch.Tensor, tuple]:
        """``(P, F)`` standardised features of each platform's home pose, and the leading shape."""
        lead = () if isinstance(geometry, GSPGeometry) else tuple(geometry.shape[:-2])
        pts = hinge_points_of(geometry, lead).reshape(-1, 12, 3).double()
        home = torch.linalg.norm(pts[:, 6:] - pts[:, :6], dim=-1)
        z = (self.features(home, pts).double() - self.feature_shift.double()) / self.feature_scale.double()
        return z.flatten(1), lead

    def _shape_reference(self, regimes: tuple) -> tuple[torch.Tensor, torch.Tensor]:
        # (made once per regimes and scaling, for the process: the sample takes about a second)
        from ..platforms.family import sample_platforms

        key = (regimes, self.feature_shift.double().numpy().tobytes(), self.feature_scale.double().numpy().tobytes())
        if key not in _SHAPE_REFERENCES:
            gen = torch.Generator().manual_seed(SHAPE_SEED)
            geoms = [g for r in regimes for g in sample_platforms(SHAPE_SAMPLE, r, generator=gen).platforms]
            pts = torch.stack([torch.cat([g.base_points_mm, g.top_points_mm]) for g in geoms])
            z, _ = self._home_z(pts)
            cov = torch.cov(z.T)
            _SHAPE_REFERENCES[key] = (
                z.mean(0),
                torch.linalg.inv(cov + SHAPE_RIDGE * torch.eye(len(cov), dtype=cov.dtype)),
            )
        return _SHAPE_REFERENCES[key]

    def _warn_off_family(self, pts: torch.Tensor) -> None:
        z, _ = self._home_z(pts)  # (once for both distances: this runs on every predict)
        d, shape = self._rms(z), self._mahalanobis(z)
        far = (d > FAMILY_DISTANCE_LIMIT) | (shape > FAMILY_SHAPE_LIMIT)
        if bool(far.any()):
            name = getattr(self, "registry_name", None) or type(self).__name__
            which = "its platform lies" if len(d) == 1 else f"{int(far.sum())} of {len(d)} poses' platforms lie"
            known = shape[~shape.isnan()]
            shape_txt = f"; shape distance {float(known.max()):.1f}, limit {FAMILY_SHAPE_LIMIT:g}" if len(known) else ""
            warnings.warn(
                f"{name}: {which} off the family it was trained on ({float(d.max()):.1f} standard deviations "
                f"from its mean platform, limit {FAMILY_DISTANCE_LIMIT:g}{shape_txt}): its predictions there "
                "cannot be trusted; "
                "only the hybrid result, gspfk.forward_kinematics(geom, legs, init=model), can",
                OffFamilyWarning,
                stacklevel=3,
            )


def _flat_features(leg_lengths_mm: torch.Tensor, hinge_points_mm: torch.Tensor) -> torch.Tensor:
    """``(B, 48)``: leg displacements from the platform's home legs, the home legs, the hinges."""
    home = torch.linalg.norm(hinge_points_mm[:, 6:] - hinge_points_mm[:, :6], dim=-1)
    return torch.cat([leg_lengths_mm - home, home, hinge_points_mm.flatten(1)], dim=1)


def _check_flat(name: str, x: torch.Tensor) -> None:
    if x.dim() != 2 or x.shape[1] != FLAT_FEATURES:
        raise ValueError(f"{name} takes standardised features of shape (B, {FLAT_FEATURES}), got {tuple(x.shape)}")


class AnyPlatformResMLP(ConditionedRegressor):
    r"""ResMLP conditioned on the platform (``resmlp-any``):
    :math:`\mathrm{Linear}(48, w) \to \mathrm{ResidualBlock}^{\times b} \to \mathrm{LN} \to
    \mathrm{Linear}(w, 3 + 9)`.

    Args:
        geometry: the nominal platform (recorded with the weights; the model takes any).
        width, blocks, expansion: as :class:`~gspfk.nn.resmlp.ResMLP`.
        rotation_weight: weight of the rotation term of the loss.
    """

    def __init__(self, geometry: GSPGeometry | None = None, width: int = 200, blocks: int = 3, expansion: int = 2,
                 rotation_weight: float = 1.0):  # fmt: skip
        super().__init__()
        self.config = dict(width=width, blocks=blocks, expansion=expansion, rotation_weight=rotation_weight)
        self.geometry = (geometry or GSPGeometry.paper()).to(dtype=torch.float64, device="cpu")
        self._init_scaling((FLAT_FEATURES,), rotation_weight)
        self.embed = nn.Linear(FLAT_FEATURES, width)
        self.blocks = nn.ModuleList(ResidualBlock(width, expansion) for _ in range(blocks))
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, 12)

    features = staticmethod(_flat_features)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 48)`` standardised features -> ``(standardised position (B, 3), raw 9D (B, 9))``."""
        _check_flat("ResMLP-any", x)
        h = self.embed(x)
        for block in self.blocks:
            h = block(h)
        out = self.head(self.norm(h))
        return out[:, :3], out[:, 3:]


class AnyPlatformMLP(ConditionedRegressor):
    r"""A plain MLP conditioned on the platform (``mlp-any``): ``layers`` times
    :math:`\mathrm{Linear} \to \mathrm{SiLU}`, then :math:`\mathrm{Linear}(w, 3 + 9)`.

    Args:
        geometry: the nominal platform (recorded with the weights; the model takes any).
        layers, width: hidden layers and their width.
        rotation_weight: weight of the rotation term of the loss.
    """

    def __init__(self, geometry: GSPGeometry | None = None, layers: int = 4, width: int = 396,
                 rotation_weight: float = 1.0):  # fmt: skip
        super().__init__()
        self.config = dict(layers=layers, width=width, rotation_weight=rotation_weight)
        self.geometry = (geometry or GSPGeometry.paper()).to(dtype=torch.float64, device="cpu")
        self._init_scaling((FLAT_FEATURES,), rotation_weight)
        mods, d = [], FLAT_FEATURES
        for _ in range(layers):
            mods += [nn.Linear(d, width), nn.SiLU()]
            d = width
        mods.append(nn.Linear(d, 12))
        self.net = nn.Sequential(*mods)

    features = staticmethod(_flat_features)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 48)`` standardised features -> ``(standardised position (B, 3), raw 9D (B, 9))``."""
        _check_flat("MLP-any", x)
        out = self.net(x)
        return out[:, :3], out[:, 3:]


class AnyPlatformGCTFKP(ConditionedRegressor, GCTFKP):
    """GCT-FKP conditioned on the platform (``gct-fkp-any``): the encoder and dual decoder of
    :class:`~gspfk.nn.gctfkp.GCTFKP` on 6 channels a node (the real eq. (6) message, then the
    vertex's coordinates), with the shared head and loss of this module.

    Args:
        geometry: the nominal platform (recorded with the weights; the model takes any).
        hidden, blocks, heads, decoder_hidden: as :class:`~gspfk.nn.gctfkp.GCTFKP`.
        rotation_weight: weight of the rotation term of the loss.
    """

    node_channels = 6

    def __init__(self, geometry: GSPGeometry | None = None, hidden: int = 96, blocks: int = 4, heads: int = 4,
                 decoder_hidden: int = 256, rotation_weight: float = 1.0):  # fmt: skip
        GCTFKP.__init__(self, geometry, hidden=hidden, blocks=blocks, heads=heads, decoder_hidden=decoder_hidden)
        self.config = dict(hidden=hidden, blocks=blocks, heads=heads, decoder_hidden=decoder_hidden,
                           rotation_weight=rotation_weight)  # fmt: skip
        # GCT-FKP's fixed scaling of a 3-channel message gives way to fitted scaling of 6 channels
        del self.input_shift, self.input_scale, self.position_scale_mm
        self._init_scaling((12, self.node_channels), rotation_weight)
        self.chebgac = ChebGAC(self.node_channels, 12)

    def features(self, leg_lengths_mm: torch.Tensor, hinge_points_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 12, 6)``: eq. (6) on each pose's platform, then each vertex's x, y, z (mm)."""
        return torch.cat([hinge_message(hinge_points_mm, leg_lengths_mm), hinge_points_mm], dim=-1)

    forward = GCTFKP.forward
    decode = ConditionedRegressor.decode
    loss = ConditionedRegressor.loss
