"""Exercises of lesson 07: ablations and representations (seed means, t-intervals, equal budgets)."""

from __future__ import annotations

import math
from statistics import NormalDist

import torch

from ..report.ablations import t_quantile
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson07 as solutions

__all__ = ["check_equal_step_budget", "check_seed_mean_interval", "check_welch_difference_interval"]


def _mean_var(xs, ddof: int = 1):
    m = sum(xs) / len(xs)
    return m, sum((x - m) ** 2 for x in xs) / (len(xs) - ddof)


def _values(g: torch.Generator, n: int) -> list[float]:
    """``n`` per-seed medians of a metric: a positive centre, a spread of a few to 30 percent."""
    centre = 0.3 + 3 * float(torch.rand((), generator=g))
    spread = centre * (0.03 + 0.3 * float(torch.rand((), generator=g)))
    return [centre + spread * float(v) for v in torch.randn(n, generator=g, dtype=torch.float64)]


# ---------------------------------------------------------------------------- exercise 1
def _interval_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((_values(g, n),)) for n in (3, 5, 2, 4)]
    return cases + [Case((_values(g, 3),), {"level": 0.9}), Case((_values(g, 8),), {"level": 0.99})]


def _interval_with(values, level=0.95, *, quantile=None, ddof=1, sem=True):
    n = len(values)
    m, v = _mean_var(values, ddof)
    q = quantile(level, n) if quantile else t_quantile((1 + level) / 2, n - 1)
    half = q * math.sqrt(v) / (math.sqrt(n) if sem else 1.0)
    return m - half, m + half


check_seed_mean_interval = register(
    Exercise(
        "seed_mean_interval",
        "the 95% t-interval of a mean over seeds",
        solutions.seed_mean_interval,
        _interval_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "std_not_standard_error",
                "the interval is for the mean: divide the sample standard deviation by sqrt(n) (the standard "
                "error), or the interval describes one seed, not their mean.",
                lambda values, level=0.95: _interval_with(values, level, sem=False),
            ),
            Mistake(
                "z_not_t",
                "with s estimated from n seeds the quantile is Student's t with n - 1 degrees of freedom "
                "(4.30 at n = 3), not the normal's 1.96.",
                lambda values, level=0.95: _interval_with(
                    values, level, quantile=lambda lv, n: NormalDist().inv_cdf((1 + lv) / 2)
                ),
            ),
            Mistake(
                "population_std",
                "use the sample standard deviation, with n - 1 in the denominator (numpy: ddof=1).",
                lambda values, level=0.95: _interval_with(values, level, ddof=0),
            ),
            Mistake(
                "one_sided_quantile",
                "a two-sided 95% interval leaves 2.5% in each tail: take the t quantile at (1 + level) / 2.",
                lambda values, level=0.95: _interval_with(values, level, quantile=lambda lv, n: t_quantile(lv, n - 1)),
            ),
            Mistake(
                "df_n_not_n_minus_1",
                "the degrees of freedom are n - 1 (one is spent on the mean), not n.",
                lambda values, level=0.95: _interval_with(
                    values, level, quantile=lambda lv, n: t_quantile((1 + lv) / 2, n)
                ),
            ),
        ],
        hint="mean +- t_{(1+level)/2, n-1} * s / sqrt(n), s with n - 1 in the denominator; return (lo, hi).",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _welch_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for na, nb in ((3, 3), (3, 5), (4, 2), (6, 3)):
        a, b = _values(g, na), _values(g, nb)
        b = [x * (1 + float(torch.rand((), generator=g))) for x in b]  # unequal spreads
        cases.append(Case((a, b)))
    a, b = _values(g, 3), _values(g, 4)
    return cases + [Case((a, b), {"level": 0.9})]


def _welch_with(a, b, level=0.95, *, se_rule="welch", df_rule="welch", quantile="t"):
    (ma, va), (mb, vb) = _mean_var(a), _mean_var(b)
    qa, qb = va / len(a), vb / len(b)
    if se_rule == "welch":
        se = math.sqrt(qa + qb)
    elif se_rule == "sum":
        se = math.sqrt(qa) + math.sqrt(qb)
    elif se_rule == "std":
        se = math.sqrt(va + vb)
    else:  # pooled variance, Student's two-sample test
        sp2 = ((len(a) - 1) * va + (len(b) - 1) * vb) / (len(a) + len(b) - 2)
        se = math.sqrt(sp2 * (1 / len(a) + 1 / len(b)))
    df = (qa + qb) ** 2 / (qa**2 / (len(a) - 1) + qb**2 / (len(b) - 1)) if df_rule == "welch" else len(a) + len(b) - 2
    q = t_quantile((1 + level) / 2, df) if quantile == "t" else NormalDist().inv_cdf((1 + level) / 2)
    return ma - mb - q * se, ma - mb + q * se


check_welch_difference_interval = register(
    Exercise(
        "welch_difference_interval",
        "the Welch 95% interval of a difference of two seed means",
        solutions.welch_difference_interval,
        _welch_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "reversed_difference",
                "the interval is of mean(a) - mean(b), in that order: a negative interval says a is lower.",
                lambda a, b, level=0.95: tuple(-x for x in reversed(solutions.welch_difference_interval(a, b, level))),
            ),
            Mistake(
                "pooled_variance",
                "that is Student's pooled test, which assumes both variants have the same seed spread; Welch "
                "adds the squared standard errors, s_a^2/n_a + s_b^2/n_b, and needs no such assumption.",
                lambda a, b, level=0.95: _welch_with(a, b, level, se_rule="pooled", df_rule="pooled"),
            ),
            Mistake(
                "pooled_degrees_of_freedom",
                "the standard error is right; the degrees of freedom are Welch-Satterthwaite's, not n_a + n_b - 2.",
                lambda a, b, level=0.95: _welch_with(a, b, level, df_rule="pooled"),
            ),
            Mistake(
                "added_standard_errors",
                "variances add, standard errors do not: se = sqrt(s_a^2/n_a + s_b^2/n_b).",
                lambda a, b, level=0.95: _welch_with(a, b, level, se_rule="sum"),
            ),
            Mistake(
                "std_not_standard_error",
                "divide each variance by its number of seeds: se = sqrt(s_a^2/n_a + s_b^2/n_b).",
                lambda a, b, level=0.95: _welch_with(a, b, level, se_rule="std"),
            ),
            Mistake(
                "z_not_t",
                "with a handful of seeds the quantile is Student's t at the Welch degrees of freedom, not 1.96.",
                lambda a, b, level=0.95: _welch_with(a, b, level, quantile="z"),
            ),
        ],
        hint="diff = mean(a) - mean(b); se^2 = s_a^2/n_a + s_b^2/n_b; df = se^4 / sum((s^2/n)^2 / (n - 1)); "
        "diff +- t_{(1+level)/2, df} * se.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _budget_cases(g: torch.Generator) -> list[Case]:
    cases = [
        Case((252, 40_000, 512)),  # the record's budget: 63 steps an epoch, 4 epochs
        Case((189, 3_751, 500)),  # 3001 training poses: a last batch of one joins the one before
        Case((1000, 500_000, 4000)),  # the paper's batch: 100 steps an epoch
        Case((100, 12_500, 256), {"train_fraction": 0.9}),
    ]
    for _ in range(4):
        batch = int(torch.randint(64, 1025, (), generator=g))
        n_total = int(torch.randint(5 * batch, 200 * batch, (), generator=g))
        steps = int(torch.randint(50, 2000, (), generator=g))
        cases.append(Case((steps, n_total, batch)))
    return cases


def _budget_with(steps, n_total, batch_size, train_fraction=0.8, *, split=True, rule="ceil", merge=True, up=True):
    n = int(round(n_total * train_fraction)) if split else n_total
    per_epoch = math.ceil(n / batch_size) if rule == "ceil" else n // batch_size
    if merge and rule == "ceil" and per_epoch > 1 and n % batch_size == 1:
        per_epoch -= 1
    return math.ceil(steps / per_epoch) if up else steps // per_epoch


check_equal_step_budget = register(
    Exercise(
        "equal_step_budget",
        "epochs for an equal optimiser-step budget",
        solutions.equal_step_budget,
        _budget_cases,
        compare=allclose(atol=0, rtol=0),
        mistakes=[
            Mistake(
                "whole_dataset_not_training_split",
                "only the training split (train_fraction of n_total, rounded) is cut into batches.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, split=False),
            ),
            Mistake(
                "dropped_last_batch",
                "the trainer keeps the last, smaller batch: an epoch has ceil(n_train / batch_size) steps.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, rule="floor"),
            ),
            Mistake(
                "no_single_pose_merge",
                "a last batch of exactly one pose joins the batch before it (BatchNorm cannot normalise one "
                "sample), so such an epoch has one step fewer.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, merge=False),
            ),
            Mistake(
                "rounded_epochs_down",
                "round the epochs up: the run must reach the budget, and a partial epoch does not exist.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, up=False),
            ),
        ],
        hint="n_train = round(n_total * train_fraction); steps per epoch = ceil(n_train / batch_size), one "
        "fewer when the last batch would hold a single pose; epochs = ceil(steps / steps per epoch).",
    )
)
