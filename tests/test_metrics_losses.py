import math

import pytest
import torch

from gspfk import rotations
from gspfk.learning import metrics
from gspfk.nn import losses


def test_pose_metrics_by_hand():
    gt_p = torch.zeros(4, 3, dtype=torch.float64)
    p = torch.tensor([[0.3, 0, 0], [0, 0.7, 0], [0, 0, 2.0], [0.4, 0.4, 0.4]], dtype=torch.float64)
    gt_R = torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    R = torch.stack([rotations.so3_exp(axis * math.radians(d)) for d in (0.2, 0.6, 2.0, 0.0)])
    m = metrics.pose_metrics(p, R, gt_p, gt_R)
    ax = p.abs().flatten()  # 12 per-axis values
    assert m["trans_mean_mm"] == pytest.approx(float(ax.mean()))
    assert m["trans_median_mm"] == pytest.approx(float(ax.median()))
    assert m["trans_acc_0.5mm"] == pytest.approx(100 * 10 / 12)  # all but 0.7 and 2.0
    assert m["trans_acc_1mm"] == pytest.approx(100 * 11 / 12)
    assert m["e_trans_mm"] == pytest.approx((0.3 + 0.7 + 2.0 + 0.4 * math.sqrt(3)) / 4)
    assert m["rot_mean_deg"] == pytest.approx((0.2 + 0.6 + 2.0) / 4, rel=1e-9)
    assert m["rot_acc_0.5deg"] == 50.0 and m["rot_acc_1deg"] == 75.0
    assert m["e_rot_deg"] == m["rot_mean_deg"] and m["n"] == 4
    assert set(metrics.TABLE3_KEYS) <= set(m)


def test_accuracy_curve_monotone():
    e = torch.rand(1000, generator=torch.Generator().manual_seed(0))
    c = metrics.accuracy_curve(e, [0.1, 0.5, 0.9, 2.0])
    assert c == sorted(c) and c[-1] == 100.0 and abs(c[1] - 50) < 5


def test_pose_loss_eq_17_19():
    p, gt = torch.tensor([[3.0, 4.0, 0.0]]), torch.zeros(1, 3)
    th = 0.1
    R = rotations.so3_exp(torch.tensor([[0.0, 0.0, th]]))
    gt_R = torch.eye(3).expand(1, 3, 3)
    # ||R - I||_F^2 = 4 - 4 cos(theta)
    assert losses.rotation_loss(R, gt_R).item() == pytest.approx(math.sqrt(4 - 4 * math.cos(th)), rel=1e-5)
    assert losses.pose_loss(p, R, gt, gt_R, beta=200).item() == pytest.approx(
        5 + 200 * math.sqrt(4 - 4 * math.cos(th)), rel=1e-5
    )
    raw = torch.tensor([[1.0, 0, 0, 0, 0, 0.5]])
    assert losses.mse_pose_loss(raw, torch.zeros(1, 3), torch.zeros(1, 3)).item() == pytest.approx((1 + 0.25) / 6)
