"""Lesson 07's checkers accept the reference solutions, reject the typical wrong answers and the
one-line package call, and report stubs as not attempted."""

import math
from statistics import NormalDist

import pytest

from gspfk.course import lesson07, reset_attempts
from gspfk.course.solutions import lesson07 as sol
from gspfk.learning.train import steps_per_epoch
from gspfk.report.ablations import mean_interval, t_quantile, welch_interval


@pytest.fixture(autouse=True)
def _fresh_attempts():
    reset_attempts()


def _mean_sd(xs, ddof=1):
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - ddof))


# ---------------------------------------------------------------------------- exercise 1 (warm-up)
@pytest.mark.parametrize("seed", [0, 7, 2024])
def test_exercise_log_mean_interval_accepts_the_solution(seed):
    assert lesson07.check_log_mean_interval(sol.log_mean_interval, seed=seed, verbose=False)


def test_exercise_log_mean_interval_solution_is_the_package_interval_of_the_logs():
    values = [2.1, 2.5, 1.9, 2.2]
    iv = mean_interval([math.log(v) for v in values], 0.9)
    lo, hi = sol.log_mean_interval(values, level=0.9)
    assert (lo, hi) == pytest.approx((math.exp(iv["lo"]), math.exp(iv["hi"])))
    geometric = math.exp(sum(math.log(v) for v in values) / len(values))
    assert lo < geometric < hi


def test_exercise_log_mean_interval_rejects_the_package_call_on_the_raw_values():
    ex = lesson07.check_log_mean_interval.exercise
    assert ex.audit_forbidden(seed=0) == []

    def raw(values, level=0.95):
        iv = mean_interval(values, level)
        return iv["lo"], iv["hi"]

    r = lesson07.check_log_mean_interval(raw, seed=0, verbose=False)
    assert not r and r.mistake == "raw_scale"


def test_exercise_log_mean_interval_rejects_std_z_and_a_one_sided_quantile():
    def interval(values, level, q, sem=True, ddof=1):
        m, s = _mean_sd([math.log(v) for v in values], ddof)
        half = q * s / (math.sqrt(len(values)) if sem else 1.0)
        return math.exp(m - half), math.exp(m + half)

    answers = {
        "std_not_standard_error": lambda v, level=0.95: interval(v, level, t_quantile((1 + level) / 2, len(v) - 1),
                                                                 sem=False),
        "z_not_t": lambda v, level=0.95: interval(v, level, NormalDist().inv_cdf((1 + level) / 2)),
        "one_sided_quantile": lambda v, level=0.95: interval(v, level, t_quantile(level, len(v) - 1)),
        "population_std": lambda v, level=0.95: interval(v, level, t_quantile((1 + level) / 2, len(v) - 1), ddof=0),
    }  # fmt: skip
    for name, answer in answers.items():
        r = lesson07.check_log_mean_interval(answer, seed=1, verbose=False)
        assert not r and r.mistake == name, (name, r)


def test_exercise_log_mean_interval_second_failure_gives_the_recipe():
    def fixed_level(values, level=0.95):
        return sol.log_mean_interval(values)  # ignores level

    first = lesson07.check_log_mean_interval(fixed_level, seed=3, verbose=False)
    second = lesson07.check_log_mean_interval(fixed_level, seed=3, verbose=False)
    assert not first and first.stage == 1 and "t_quantile((1 + level) / 2" not in first.hint
    assert not second and second.stage == 2 and "t_quantile((1 + level) / 2" in second.hint


# ---------------------------------------------------------------------------- exercise 2
@pytest.mark.parametrize("seed", [0, 99])
def test_exercise_equal_step_budget_accepts_the_solution(seed):
    assert lesson07.check_equal_step_budget(sol.equal_step_budget, seed=seed, verbose=False)


@pytest.mark.parametrize(("n_total", "batch"), [(40_000, 512), (2_501, 500), (10_000, 1000), (7_777, 333)])
def test_exercise_equal_step_budget_solution_agrees_with_the_trainer(n_total, batch):
    epochs = sol.equal_step_budget(300, n_total, batch)
    per_epoch = steps_per_epoch(int(round(n_total * 0.8)), batch)
    assert epochs * per_epoch >= 300 > (epochs - 1) * per_epoch


def test_exercise_equal_step_budget_rejects_the_whole_dataset_and_a_dropped_last_batch():
    r = lesson07.check_equal_step_budget(lambda s, n, b, train_fraction=0.8: math.ceil(s / math.ceil(n / b)), seed=0,
                                         verbose=False)  # fmt: skip
    assert not r and r.mistake == "whole_dataset_not_training_split"

    def floor(s, n, b, train_fraction=0.8):
        return math.ceil(s / (int(round(n * train_fraction)) // b))

    r = lesson07.check_equal_step_budget(floor, seed=0, verbose=False)
    assert not r and r.mistake == "dropped_last_batch"


def test_exercise_equal_step_budget_rejects_a_missing_merge_and_epochs_rounded_down():
    def no_merge(s, n, b, train_fraction=0.8):
        return math.ceil(s / math.ceil(int(round(n * train_fraction)) / b))

    def down(s, n, b, train_fraction=0.8):
        return s // steps_per_epoch(int(round(n * train_fraction)), b)

    r = lesson07.check_equal_step_budget(no_merge, seed=0, verbose=False)
    assert not r and r.mistake == "no_single_pose_merge"
    r = lesson07.check_equal_step_budget(down, seed=0, verbose=False)
    assert not r and r.mistake == "rounded_epochs_down"


# ---------------------------------------------------------------------------- exercise 3
@pytest.mark.parametrize("seed", [0, 11, 123])
def test_exercise_seeds_needed_accepts_the_solution(seed):
    assert lesson07.check_seeds_needed(sol.seeds_needed, seed=seed, verbose=False)


def test_exercise_seeds_needed_solution_is_the_first_n_whose_welch_interval_excludes_zero():
    # a property: build the study the exercise imagines (n seeds each, the pilots' means and spreads)
    a, b = [1.0, 1.3, 0.8], [1.25, 1.45, 1.15, 1.5]
    n = sol.seeds_needed(a, b)
    (ma, sa), (mb, sb) = _mean_sd(a), _mean_sd(b)

    def study(k):  # k values with exactly mean m and sample standard deviation s
        z = [i - (k - 1) / 2 for i in range(k)]
        zs = _mean_sd(z)[1]
        return [ma + sa * v / zs for v in z], [mb + sb * v / zs for v in z]

    for k, excludes in ((n - 1, False), (n, True)):
        w = welch_interval(*study(k))
        assert (w["hi"] < 0 or w["lo"] > 0) is excludes, (k, w)


def test_exercise_seeds_needed_rejects_z_the_overlap_rule_and_one_variance():
    def planner(a, b, level=0.95, q=None, half=None):
        (ma, sa), (mb, sb) = _mean_sd(a), _mean_sd(b)
        for n in range(2, 5000):
            if half(n, sa, sb, level) < abs(ma - mb):
                return n

    z = NormalDist().inv_cdf
    answers = {
        "z_not_t": lambda n, sa, sb, lv: z((1 + lv) / 2) * math.sqrt((sa**2 + sb**2) / n),
        "overlap_rule": lambda n, sa, sb, lv: t_quantile((1 + lv) / 2, n - 1) * (sa + sb) / math.sqrt(n),
        "pooled_degrees_of_freedom": lambda n, sa, sb, lv: (
            t_quantile((1 + lv) / 2, 2 * n - 2) * math.sqrt((sa**2 + sb**2) / n)
        ),
    }
    for name, half in answers.items():
        r = lesson07.check_seeds_needed(lambda a, b, level=0.95, h=half: planner(a, b, level, half=h), seed=0,
                                        verbose=False)  # fmt: skip
        assert not r and r.mistake == name, (name, r)


# ---------------------------------------------------------------------------- all
def test_exercise_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    for checker in (lesson07.check_log_mean_interval, lesson07.check_equal_step_budget, lesson07.check_seeds_needed):
        monkeypatch.setenv("GSPFK_FAST", "0")
        r = checker(stub, seed=0, verbose=False)
        assert not r and not r.attempted and not r.used_reference
        monkeypatch.setenv("GSPFK_FAST", "1")
        r = checker(stub, seed=0, verbose=False)
        assert not r and not r.attempted and r.used_reference and r.reference_passed
