"""Exercises of lesson 07: ablations and representations (a seed mean on the log scale, an equal
step budget, how many seeds a comparison needs)."""

from __future__ import annotations

import math
from statistics import NormalDist

import torch

from ..report.ablations import mean_interval, t_quantile
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson07 as solutions

__all__ = ["check_equal_step_budget", "check_log_mean_interval", "check_seeds_needed"]


def _mean_var(xs, ddof: int = 1):
    m = sum(xs) / len(xs)
    return m, sum((x - m) ** 2 for x in xs) / (len(xs) - ddof)


def _values(g: torch.Generator, n: int) -> list[float]:
    """``n`` per-seed medians of a metric: a positive centre, a spread of a few to 30 percent."""
    centre = 0.3 + 3 * float(torch.rand((), generator=g))
    spread = centre * (0.03 + 0.3 * float(torch.rand((), generator=g)))
    return [abs(centre + spread * float(v)) for v in torch.randn(n, generator=g, dtype=torch.float64)]


def _z(level: float) -> float:
    return NormalDist().inv_cdf((1 + level) / 2)


# ---------------------------------------------------------------------------- exercise 1 (warm-up)
def _log_cases(g: torch.Generator) -> list[Case]:
    cases = [Case((_values(g, n),)) for n in (3, 5, 2, 4)]
    return cases + [Case((_values(g, 3),), {"level": 0.9}), Case((_values(g, 8),), {"level": 0.99})]


def _log_with(values, level=0.95, *, quantile=None, ddof=1, sem=True, log=math.log, exp=math.exp):
    logs = [log(v) for v in values]
    n = len(logs)
    m, v = _mean_var(logs, ddof)
    q = quantile(level, n) if quantile else t_quantile((1 + level) / 2, n - 1)
    half = q * math.sqrt(v) / (math.sqrt(n) if sem else 1.0)
    return exp(m - half), exp(m + half)


def _raw_scale(values, level=0.95):
    """The package's interval of the plain mean (a one-line call of ``mean_interval``)."""
    iv = mean_interval(values, level)
    return iv["lo"], iv["hi"]


check_log_mean_interval = register(
    Exercise(
        "log_mean_interval",
        "the t-interval of a seed mean on the log scale",
        solutions.log_mean_interval,
        _log_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "raw_scale",
                "that is the interval of the plain mean of the values: the exercise asks for the mean of "
                "their logarithms, mapped back with exp at the end.",
                _raw_scale,
            ),
            Mistake(
                "std_not_standard_error",
                "your interval describes one seed, not the mean of n seeds: reread 'A training run is a "
                "random variable' (s against SE).",
                lambda values, level=0.95: _log_with(values, level, sem=False),
                recipe="divide the standard deviation of the logs by sqrt(n) before multiplying by t.",
            ),
            Mistake(
                "z_not_t",
                "the spread is estimated from the same few seeds: "
                "reread section 3, 'The t-interval, and why not 1.96'.",
                lambda values, level=0.95: _log_with(values, level, quantile=lambda lv, n: _z(lv)),
                recipe="take the quantile t_quantile((1 + level) / 2, n - 1), not the normal one.",
            ),
            Mistake(
                "population_std",
                "the deviations are measured from a mean fitted to the same data: reread the n - 1 of section 2.",
                lambda values, level=0.95: _log_with(values, level, ddof=0),
            ),
            Mistake(
                "one_sided_quantile",
                "a two-sided interval leaves (1 - level) / 2 in each tail.",
                lambda values, level=0.95: _log_with(values, level, quantile=lambda lv, n: t_quantile(lv, n - 1)),
            ),
            Mistake(
                "mixed_bases",
                "log and exp must be inverses: log10 on the way in needs 10 ** x on the way out.",
                lambda values, level=0.95: _log_with(values, level, log=math.log10),
            ),
        ],
        idea="the interval of exercise 1 is section 3's t-interval, built on log(values) instead of the "
        "values, and mapped back at the end.",
        recipe="logs = [log v]; m, s = their mean and sample standard deviation (n - 1); "
        "half = t_quantile((1 + level) / 2, n - 1) * s / sqrt(n); return (exp(m - half), exp(m + half)).",
        forbidden=(_raw_scale,),
    )
)


# ---------------------------------------------------------------------------- exercise 2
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
                "which poses does the trainer cut into batches? Reread the line below the formula for S.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, split=False),
                recipe="only the training split, round(n_total * train_fraction) poses, is cut into batches.",
            ),
            Mistake(
                "dropped_last_batch",
                "what happens to the last, smaller batch of an epoch? Reread the formula for k in section 4.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, rule="floor"),
                recipe="the last batch is kept: an epoch has ceil(n_train / batch_size) steps.",
            ),
            Mistake(
                "no_single_pose_merge",
                "one case of section 4's formula for k has a batch of a single pose: reread its parenthesis.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, merge=False),
                recipe="when n_train % batch_size == 1 the single pose joins the batch before: one step fewer.",
            ),
            Mistake(
                "rounded_epochs_down",
                "the run must take at least `steps` steps, and there is no partial epoch.",
                lambda s, n, b, train_fraction=0.8: _budget_with(s, n, b, train_fraction, up=False),
            ),
        ],
        idea="invert section 4's S = E k: find k, the steps of one epoch of the training split, then the "
        "smallest whole E with E k >= steps.",
        recipe="n_train = round(n_total * train_fraction); k = ceil(n_train / batch_size), minus one when "
        "n_train % batch_size == 1 and k > 1; return ceil(steps / k).",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _seed_cases(g: torch.Generator) -> list[Case]:
    pilot = [1.0, 1.3, 0.8]
    cases = [
        Case((pilot, [1.25, 1.45, 1.15, 1.5])),  # like spreads: the degrees of freedom grow like 2 n - 2
        Case((pilot, [1.3, 1.32, 1.29, 1.31])),  # b barely varies: Welch's nu falls to about n - 1
    ]
    for na, nb, level in ((3, 3, 0.95), (3, 5, 0.95), (4, 2, 0.95), (5, 3, 0.9), (3, 4, 0.99)):
        a, b = _values(g, na), _values(g, nb)
        sa, sb = math.sqrt(_mean_var(a)[1]), math.sqrt(_mean_var(b)[1])
        scale = float(torch.rand((), generator=g)) * 1.5 + 0.3  # b's spread: 0.3 to 1.8 times its own
        mb = _mean_var(b)[0]
        b = [mb + scale * (x - mb) for x in b]
        gap = (0.2 + 1.0 * float(torch.rand((), generator=g))) * (sa + sb * scale)  # 0.2-1.2 spreads
        shift = _mean_var(a)[0] - mb + gap * (1 if float(torch.rand((), generator=g)) < 0.5 else -1)
        b = [x + shift for x in b]
        cases.append(Case((a, b), {"level": level}))
    return cases


def _seeds_with(a, b, level=0.95, *, quantile="t", se_rule="welch", df_rule="welch", max_seeds=3000):
    (ma, va), (mb, vb) = _mean_var(a), _mean_var(b)
    gap = abs(ma - mb)
    for n in range(2, max_seeds + 1):
        if df_rule == "welch":
            nu = (n - 1) * (va + vb) ** 2 / (va**2 + vb**2)
        else:
            nu = {"pooled": 2 * n - 2, "one": n - 1}[df_rule]
        q = t_quantile((1 + level) / 2, nu) if quantile == "t" else _z(level)
        if se_rule == "welch":
            half = q * math.sqrt((va + vb) / n)
        elif se_rule == "overlap":  # the two variants' own intervals side by side
            half = t_quantile((1 + level) / 2, n - 1) * (math.sqrt(va) + math.sqrt(vb)) / math.sqrt(n)
        else:  # one variant's spread only
            half = q * math.sqrt(va / n)
        if half < gap:
            return n
    return None


check_seeds_needed = register(
    Exercise(
        "seeds_needed",
        "how many seeds a comparison needs",
        solutions.seeds_needed,
        _seed_cases,
        compare=allclose(atol=0, rtol=0),
        mistakes=[
            Mistake(
                "z_not_t",
                "with n seeds the spread is still estimated: the quantile depends on n too. Reread section 3.",
                lambda a, b, level=0.95: _seeds_with(a, b, level, quantile="z"),
                recipe="use t_quantile((1 + level) / 2, nu(n)) with Welch's nu at n seeds each.",
            ),
            Mistake(
                "overlap_rule",
                "that is the n at which the two variants' own intervals stop overlapping, a stricter test "
                "than the interval of the difference: reread the end of section 5.",
                lambda a, b, level=0.95: _seeds_with(a, b, level, se_rule="overlap"),
            ),
            Mistake(
                "one_variance",
                "the difference of two means carries the seed noise of both variants.",
                lambda a, b, level=0.95: _seeds_with(a, b, level, se_rule="one"),
            ),
            Mistake(
                "pooled_degrees_of_freedom",
                "section 5's interval does not pool the two variants' spreads: reread where its degrees of "
                "freedom come from.",
                lambda a, b, level=0.95: _seeds_with(a, b, level, df_rule="pooled"),
                recipe="the degrees of freedom are Welch-Satterthwaite's nu of section 5, evaluated with n seeds "
                "of each variant, not n_a + n_b - 2.",
            ),
            Mistake(
                "one_variant_degrees_of_freedom",
                "two variants of n seeds each give more than n - 1 degrees of freedom: reread the range of "
                "nu in section 5.",
                lambda a, b, level=0.95: _seeds_with(a, b, level, df_rule="one"),
                recipe="evaluate Welch-Satterthwaite's nu of section 5 with n seeds of each variant.",
            ),
        ],
        idea="write section 5's Welch interval as a function of n, with the pilots' s_a, s_b held fixed "
        "(both groups of n seeds); the answer is the first n whose half-width is below the gap.",
        recipe="for n = 2, 3, ...: se = sqrt((s_a^2 + s_b^2) / n); nu = (n - 1)(s_a^2 + s_b^2)^2 / "
        "(s_a^4 + s_b^4); return n as soon as t_quantile((1 + level) / 2, nu) * se < |mean(a) - mean(b)|.",
    )
)
