"""Networks conditioned on the platform: the message across platforms, the grown predict contract,
the solver passing its geometry on, the platform splits and the trainer that learns from them."""

import warnings

import pytest
import torch

import gspfk
import gspfk.learning.weights
from gspfk.graph import graph_geometric_message, hinge_message
from gspfk.ik import inverse_kinematics
from gspfk.learning.config import TrainConfig
from gspfk.learning.train_platforms import PlatformTrainConfig, evaluate_platforms, train_platforms
from gspfk.nn import build_model, count_parameters
from gspfk.nn.conditioned import ConditionedRegressor, hinge_points_of
from gspfk.platforms import sample_platforms
from gspfk.platforms.data import PlatformSplitSpec, load_or_make_platform_splits, make_platform_splits

CONDITIONED = ("gct-fkp-any", "mlp-any", "resmlp-any")
TINY_DATA = dict(
    n_platforms=6, poses_per_platform=20, n_val_platforms=2, n_test_platforms=2, test_poses_per_platform=10
)


def _hinges(geom):
    return torch.cat([geom.base_points_mm, geom.top_points_mm])


def _platform(seed=0, regime="design"):
    return sample_platforms(1, regime, generator=torch.Generator().manual_seed(seed)).platforms[0]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_hinge_message_is_eq6_on_one_platform_and_moves_with_the_platform(dtype):
    g = gspfk.GSPGeometry.paper()
    legs = (g.home_leg_lengths_mm + torch.randn(5, 6, generator=torch.Generator().manual_seed(0))).to(dtype)
    same = hinge_message(_hinges(g).expand(5, 12, 3), legs)
    assert same.dtype == dtype and same.shape == (5, 12, 3)
    torch.testing.assert_close(same, graph_geometric_message(g, legs))
    other = _platform()
    moved = hinge_message(_hinges(other), legs)
    torch.testing.assert_close(moved, graph_geometric_message(other, legs))
    assert (moved[..., 1:] - same[..., 1:]).abs().max() > 1.0  # the edge columns now carry the geometry
    with pytest.raises(ValueError, match=r"\(\.\.\., 12, 3\)"):
        hinge_message(torch.zeros(5, 6, 3), legs)


def test_the_three_models_have_equal_parameters_and_the_registry_marks_them_conditioned():
    counts = {m: count_parameters(build_model(m)) for m in CONDITIONED}
    ref = count_parameters(build_model("gct-fkp"))
    assert all(abs(c - ref) / ref < 0.01 for c in counts.values()), counts
    assert all(gspfk.nn.model_spec(m).conditioned for m in CONDITIONED)
    assert not any(gspfk.nn.model_spec(m).conditioned for m in ("gct-fkp", "resmlp", "mlp-1"))


@pytest.mark.parametrize("name", CONDITIONED)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_predict_needs_the_geometry_and_takes_it_as_a_platform_or_as_hinge_points(name, dtype):
    torch.manual_seed(0)
    model = build_model(name, **gspfk.nn.model_spec(name).tiny)
    geom = _platform(1)
    legs = (geom.home_leg_lengths_mm + torch.randn(2, 3, 6, dtype=torch.float64)).to(dtype)
    with pytest.raises(ValueError, match="conditioned on the platform"):
        model.predict(legs)
    pos, rot = model.predict(legs, geom)
    assert pos.shape == (2, 3, 3) and rot.shape == (2, 3, 3, 3) and pos.dtype == rot.dtype == dtype
    pos2, rot2 = model.predict(legs, _hinges(geom).expand(2, 3, 12, 3))
    torch.testing.assert_close(pos, pos2)
    torch.testing.assert_close(rot, rot2)
    eye = torch.eye(3, dtype=dtype).expand_as(rot)
    # (random heads are polished to ~1e-12 in float64, trained ones to ~1e-14: gspfk.nn.base)
    assert (rot.transpose(-1, -2) @ rot - eye).abs().max() < (1e-11 if dtype == torch.float64 else 1e-5)
    other, _ = model.predict(legs, _platform(2))
    assert not torch.allclose(pos, other)  # the geometry is an input
    with pytest.raises(ValueError, match=r"12, 3"):
        model.predict(legs, torch.zeros(2, 12))
    with pytest.raises(ValueError, match="do not broadcast"):
        model.predict(legs, _hinges(geom).expand(4, 12, 3))


def test_hinge_points_of_any_pivot_are_the_same_points_and_a_platform_gives_its_own():
    # (the pivot only changes the pose's convention: predict converts, tests/test_family_distance.py)
    g, top = gspfk.GSPGeometry.paper(), gspfk.GSPGeometry.paper(pivot="platform")
    assert torch.equal(hinge_points_of(top, (3,)), hinge_points_of(g, (3,)))
    assert torch.equal(hinge_points_of(gspfk.Platform("p", top), (2,)), hinge_points_of(g, (2,)))
    with pytest.raises(ValueError, match="GSPGeometry or hinge points"):
        hinge_points_of("paper", (3,))


class _TruthPlusNoise:
    """A conditioned Predictor that records the geometry it is given and answers near the truth."""

    needs_geometry = True

    def __init__(self, position_mm, rotation):
        self.truth, self.seen = (position_mm, rotation), []

    def predict(self, leg_lengths_mm, geometry=None):
        self.seen.append(geometry)
        pos, rot = self.truth
        return pos + 0.5, rot


class _FixedSpy:
    """A one-platform Predictor that fails if it is called with anything but the legs."""

    def __init__(self, position_mm, rotation):
        self.truth = (position_mm, rotation)

    def predict(self, leg_lengths_mm):
        return self.truth[0] + 0.5, self.truth[1]


def _poses(geom, n=8):
    s = gspfk.data.sample_poses(n, generator=torch.Generator().manual_seed(3))
    return s.position_mm, s.rotation, inverse_kinematics(geom, s.position_mm, s.rotation)


def test_forward_kinematics_passes_its_geometry_to_a_conditioned_model_and_none_to_the_others():
    geom = _platform(4)
    pos, rot, legs = _poses(geom)
    spy = _TruthPlusNoise(pos, rot)
    sol = gspfk.forward_kinematics(geom, legs, init=spy, tol_mm=1e-10)
    assert len(spy.seen) >= 1 and spy.seen[0] is geom
    assert (sol.position_mm - pos).abs().max() < 1e-8
    fixed = gspfk.forward_kinematics(geom, legs, init=_FixedSpy(pos, rot), tol_mm=1e-10)  # old contract unchanged
    assert (fixed.position_mm - pos).abs().max() < 1e-8
    assert isinstance(spy, gspfk.nn.Predictor) and isinstance(_FixedSpy(pos, rot), gspfk.nn.Predictor)


def test_the_single_platform_trainer_refuses_conditioned_models_and_the_platform_trainer_the_others():
    with pytest.raises(ValueError, match="train_platforms"):
        TrainConfig(model="resmlp-any")
    with pytest.raises(ValueError, match="one platform"):
        PlatformTrainConfig(model="resmlp")
    for bad in (dict(steps=0), dict(lr=-1.0), dict(optimizer="sgd"), dict(data=dict(n_platforms=0)),
                dict(data=dict(colour="red")), dict(dtype="float16")):  # fmt: skip
        with pytest.raises(ValueError):
            PlatformTrainConfig(**bad)


def test_platform_splits_are_seeded_disjoint_and_cached(tmp_path):
    spec = PlatformSplitSpec(**TINY_DATA)
    a = load_or_make_platform_splits(spec, tmp_path)
    b = load_or_make_platform_splits(spec, tmp_path)  # from the cache
    for f in a.train._fields:
        assert torch.equal(getattr(a.train, f), getattr(b.train, f))
    assert a.train.base_points_mm.shape == (12, 6, 3) and a.train.leg_lengths_mm.shape == (240, 6)
    assert set(a.test) == {"calibration", "design"} and a.test["design"].leg_lengths_mm.shape == (20, 6)
    train_pts = torch.cat([a.train.base_points_mm, a.train.top_points_mm], 1).flatten(1)
    for split in (a.val, a.test):
        for ds in split.values():
            pts = torch.cat([ds.base_points_mm, ds.top_points_mm], 1).flatten(1)
            assert torch.cdist(pts, train_pts).min() > 1.0  # no test platform is a training platform
    other = make_platform_splits(PlatformSplitSpec(**{**TINY_DATA, "seed": 1}))
    assert not torch.equal(other.train.base_points_mm, a.train.base_points_mm)
    path = next(tmp_path.glob("gspfk-platforms-*.pt"))
    path.write_bytes(b"not a cache")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        c = load_or_make_platform_splits(spec, tmp_path)
    assert any("rejected" in str(x.message) for x in w)
    assert torch.equal(c.train.leg_lengths_mm, a.train.leg_lengths_mm)


def test_train_platforms_learns_and_an_interrupted_run_resumes_to_the_same_weights(tmp_path):
    config = PlatformTrainConfig(model="resmlp-any", model_kwargs=dict(width=32, blocks=1), data=TINY_DATA,
                                 steps=24, eval_every=8, batch_size=32, lr=3e-3)  # fmt: skip
    whole = train_platforms(config, tmp_path / "a", progress=False, cache_dir=tmp_path, threads=1)
    part = train_platforms(config, tmp_path / "b", progress=False, cache_dir=tmp_path, threads=1, until_step=12)
    assert [r["step"] for r in part.history] == [8, 12]
    rest = train_platforms(config, tmp_path / "b", progress=False, cache_dir=tmp_path, threads=1)
    assert [r["step"] for r in rest.history] == [8, 12, 16, 24]
    for (k, v), w in zip(whole.model.state_dict().items(), rest.model.state_dict().values(), strict=True):
        assert torch.equal(v, w), k
    assert whole.history[-1]["train_loss"] < whole.history[0]["train_loss"]
    splits = load_or_make_platform_splits(PlatformSplitSpec(**TINY_DATA), tmp_path)
    m = evaluate_platforms(whole.model, splits.test)
    assert set(m) == {"calibration", "design"} and m["design"]["n"] == 20
    with pytest.raises(gspfk.learning.checkpoint.CheckpointMismatchError, match="other settings"):
        train_platforms(PlatformTrainConfig(**{**config.as_dict(), "lr": 1e-3}), tmp_path / "a", progress=False,
                        cache_dir=tmp_path)  # fmt: skip
    assert isinstance(whole.model, ConditionedRegressor)


def test_a_saved_conditioned_model_reloads_and_best_stays_a_one_platform_model(tmp_path):
    torch.manual_seed(0)
    model = build_model("gct-fkp-any", **gspfk.nn.model_spec("gct-fkp-any").tiny)
    path = gspfk.learning.weights.save_pretrained(
        model, tmp_path / "any", name="gct-fkp-any", meta={"conditioned": True}
    )
    back = gspfk.load_model(path)
    geom = _platform(5)
    legs = geom.home_leg_lengths_mm.expand(3, 6)
    torch.testing.assert_close(back.predict(legs, geom), model.predict(legs, geom))
    assert not getattr(gspfk.load_pretrained("best"), "needs_geometry", False)


CONDITIONED_SHIPPED = sorted(k for k, v in gspfk.learning.weights.PRETRAINED.items() if v.get("conditioned"))


@pytest.mark.skipif(not CONDITIONED_SHIPPED, reason="no conditioned weights shipped")
@pytest.mark.parametrize("name", CONDITIONED_SHIPPED)
def test_the_shipped_any_platform_models_reload_and_keep_their_recorded_accuracy_on_fresh_platforms(name):
    info = gspfk.learning.weights.PRETRAINED[name]
    model = gspfk.load_pretrained(name)
    assert info["conditioned"] is True and model.needs_geometry and model.registry_name == info["model"]
    assert info["history"][-1]["step"] == info["steps"] and info["train_wall_s"] > 0
    regimes = info["platform_splits"]["regimes"]
    assert set(info["platform_metrics"]) == set(regimes)
    for regime, seed in (("calibration", 91), ("design", 92)):
        if regime not in regimes:  # (a specialist: its own regime only)
            continue
        # fresh platforms and poses (seeds the splits never use), 8 platforms x 100 poses
        plats = sample_platforms(8, regime, generator=torch.Generator().manual_seed(seed)).platforms
        ds = gspfk.platforms.make_platform_dataset(plats, 100, seed=seed)
        pos, rot = model.predict(ds.leg_lengths_mm, ds.hinge_points_mm())
        m = gspfk.learning.metrics.pose_metrics(pos, rot, ds.position_mm, ds.rotation)
        rec = info["platform_metrics"][regime]
        for key in ("trans_median_mm", "rot_median_deg"):
            assert m[key] <= 1.3 * rec[key] + 1e-3, (regime, key, m[key], rec[key])
        # the hybrid on one of them: exact, with the model's start on the platform's own geometry
        sel = ds.platform_index == 0
        sol = gspfk.forward_kinematics(plats[0], ds.leg_lengths_mm[sel], init=model, tol_mm=1e-9)
        err = gspfk.learning.metrics.pose_errors(sol.position_mm, sol.rotation, ds.position_mm[sel], ds.rotation[sel])
        assert bool(((err.euclid_mm < 1e-6) | sol.ambiguous).all())


def test_a_one_platform_model_ignores_a_geometry_and_evaluate_platforms_gives_its_blind_bias():
    torch.manual_seed(0)
    fixed = build_model("resmlp", **gspfk.nn.model_spec("resmlp").tiny)
    geom = _platform(6)
    legs = geom.home_leg_lengths_mm.expand(4, 6)
    torch.testing.assert_close(fixed.predict(legs, geometry=geom), fixed.predict(legs))
    frozen = gspfk.nn.freeze_for_inference(fixed)
    torch.testing.assert_close(frozen.predict(legs, geometry=geom), fixed.predict(legs), rtol=0, atol=1e-4)
    splits = make_platform_splits(PlatformSplitSpec(**TINY_DATA))
    m = evaluate_platforms(fixed, splits.test)
    assert m["design"]["n"] == 20
