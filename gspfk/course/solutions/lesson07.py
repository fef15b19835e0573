"""Reference solutions for lesson 07 (ablations and representations: seeds, intervals, budgets)."""

from __future__ import annotations

import math

from ...report.ablations import t_quantile


def log_mean_interval(values: list[float], level: float = 0.95) -> tuple[float, float]:
    """The two-sided t-interval of a seed mean taken on the log scale and mapped back:
    ``exp(m +- t_{(1+level)/2, n-1} * s / sqrt(n))`` with ``m`` and ``s`` the mean and the sample
    standard deviation (``n - 1`` in the denominator) of ``log(values)``. ``values``: one positive
    metric per seed (``n >= 2``). Returns ``(lo, hi)``, an interval of the geometric mean."""
    logs = [math.log(v) for v in values]
    n = len(logs)
    m = sum(logs) / n
    s = math.sqrt(sum((v - m) ** 2 for v in logs) / (n - 1))
    half = t_quantile((1 + level) / 2, n - 1) * s / math.sqrt(n)
    return math.exp(m - half), math.exp(m + half)


def equal_step_budget(steps: int, n_total: int, batch_size: int, train_fraction: float = 0.8) -> int:
    """The fewest epochs whose optimiser steps reach ``steps`` when ``n_total`` poses are split
    ``train_fraction`` : rest and the training split is cut into batches of ``batch_size`` (a last
    batch of a single pose joins the one before it, as :func:`gspfk.learning.train.steps_per_epoch`)."""
    n_train = int(round(n_total * train_fraction))
    per_epoch = math.ceil(n_train / batch_size)
    if per_epoch > 1 and n_train % batch_size == 1:
        per_epoch -= 1  # BatchNorm cannot normalise a batch of one pose
    return math.ceil(steps / per_epoch)


def seeds_needed(pilot_a: list[float], pilot_b: list[float], level: float = 0.95, max_seeds: int = 10_000) -> int:
    """The fewest seeds ``n >= 2`` per variant at which Welch's interval of ``mean(a) - mean(b)``
    would exclude zero, if the pilots' difference of means were the true gap and their sample
    standard deviations the true seed spreads: the smallest ``n`` with
    ``t_{(1+level)/2, nu(n)} * sqrt((s_a^2 + s_b^2) / n) < |gap|``, where Welch-Satterthwaite with
    ``n`` seeds each gives ``nu(n) = (n - 1) (s_a^2 + s_b^2)^2 / (s_a^4 + s_b^4)``."""

    def mean_var(xs):
        m = sum(xs) / len(xs)
        return m, sum((x - m) ** 2 for x in xs) / (len(xs) - 1)

    (ma, va), (mb, vb) = mean_var(pilot_a), mean_var(pilot_b)
    gap = abs(ma - mb)
    for n in range(2, max_seeds + 1):
        se = math.sqrt((va + vb) / n)  # both standard errors shrink like 1/sqrt(n)
        nu = (n - 1) * (va + vb) ** 2 / (va**2 + vb**2)  # Welch-Satterthwaite, n seeds each
        if t_quantile((1 + level) / 2, nu) * se < gap:
            return n
    raise ValueError(f"more than max_seeds={max_seeds} seeds would be needed")
