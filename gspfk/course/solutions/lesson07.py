"""Reference solutions for lesson 07 (ablations and representations: seeds, intervals, budgets)."""

from __future__ import annotations

import math

from ...report.ablations import t_quantile


def seed_mean_interval(values: list[float], level: float = 0.95) -> tuple[float, float]:
    """The two-sided t-interval ``mean +- t_{(1+level)/2, n-1} * s / sqrt(n)`` of a seed mean:
    ``s`` the sample standard deviation (``n - 1`` in the denominator), ``s / sqrt(n)`` the standard
    error of the mean. ``values``: one metric per seed (``n >= 2``). Returns ``(lo, hi)``."""
    n = len(values)
    mean = sum(values) / n
    s = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = t_quantile((1 + level) / 2, n - 1) * s / math.sqrt(n)
    return mean - half, mean + half


def welch_difference_interval(a: list[float], b: list[float], level: float = 0.95) -> tuple[float, float]:
    """The interval of ``mean(a) - mean(b)``: Welch's standard error ``sqrt(s_a^2/n_a + s_b^2/n_b)``
    and Welch-Satterthwaite degrees of freedom. Returns ``(lo, hi)``."""

    def mean_var(xs):
        m = sum(xs) / len(xs)
        return m, sum((x - m) ** 2 for x in xs) / (len(xs) - 1)

    (ma, va), (mb, vb) = mean_var(a), mean_var(b)
    qa, qb = va / len(a), vb / len(b)  # squared standard errors of the two means
    se = math.sqrt(qa + qb)
    df = (qa + qb) ** 2 / (qa**2 / (len(a) - 1) + qb**2 / (len(b) - 1))
    half = t_quantile((1 + level) / 2, df) * se
    return ma - mb - half, ma - mb + half


def equal_step_budget(steps: int, n_total: int, batch_size: int, train_fraction: float = 0.8) -> int:
    """The fewest epochs whose optimiser steps reach ``steps`` when ``n_total`` poses are split
    ``train_fraction`` : rest and the training split is cut into batches of ``batch_size`` (a last
    batch of a single pose joins the one before it, as :func:`gspfk.learning.train.steps_per_epoch`)."""
    n_train = int(round(n_total * train_fraction))
    per_epoch = math.ceil(n_train / batch_size)
    if per_epoch > 1 and n_train % batch_size == 1:
        per_epoch -= 1  # BatchNorm cannot normalise a batch of one pose
    return math.ceil(steps / per_epoch)
