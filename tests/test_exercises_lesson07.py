"""Lesson 07's checkers accept the reference solutions and reject the typical wrong answers."""

import math
from statistics import NormalDist

import pytest

from gspfk.course import lesson07
from gspfk.course.solutions import lesson07 as sol
from gspfk.learning.train import steps_per_epoch
from gspfk.report.ablations import mean_interval, t_quantile, welch_interval


def _mean_sd(xs, ddof=1):
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - ddof))


# ---------------------------------------------------------------------------- exercise 1
@pytest.mark.parametrize("seed", [0, 7, 2024])
def test_exercise_seed_mean_interval_accepts_the_solution(seed):
    assert lesson07.check_seed_mean_interval(sol.seed_mean_interval, seed=seed, verbose=False)


def test_exercise_seed_mean_interval_solution_agrees_with_gspfk():
    iv = mean_interval([2.1, 2.5, 1.9, 2.2])
    assert sol.seed_mean_interval([2.1, 2.5, 1.9, 2.2]) == pytest.approx((iv["lo"], iv["hi"]))


def test_exercise_seed_mean_interval_rejects_std_instead_of_standard_error():
    def wrong(values, level=0.95):
        m, s = _mean_sd(values)
        q = t_quantile((1 + level) / 2, len(values) - 1)
        return m - q * s, m + q * s

    r = lesson07.check_seed_mean_interval(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "std_not_standard_error"


def test_exercise_seed_mean_interval_rejects_z_instead_of_t():
    def wrong(values, level=0.95):
        m, s = _mean_sd(values)
        q = NormalDist().inv_cdf((1 + level) / 2)
        return m - q * s / math.sqrt(len(values)), m + q * s / math.sqrt(len(values))

    r = lesson07.check_seed_mean_interval(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "z_not_t"


def test_exercise_seed_mean_interval_rejects_the_population_std_and_a_one_sided_quantile():
    def population(values, level=0.95):
        m, s = _mean_sd(values, ddof=0)
        q = t_quantile((1 + level) / 2, len(values) - 1) * s / math.sqrt(len(values))
        return m - q, m + q

    def one_sided(values, level=0.95):
        m, s = _mean_sd(values)
        q = t_quantile(level, len(values) - 1) * s / math.sqrt(len(values))
        return m - q, m + q

    r = lesson07.check_seed_mean_interval(population, seed=1, verbose=False)
    assert not r and r.mistake == "population_std"
    r = lesson07.check_seed_mean_interval(one_sided, seed=1, verbose=False)
    assert not r and r.mistake == "one_sided_quantile"


def test_exercise_seed_mean_interval_ignoring_level_fails():
    def fixed_level(values, level=0.95):
        return sol.seed_mean_interval(values)

    r = lesson07.check_seed_mean_interval(fixed_level, seed=3, verbose=False)
    assert not r and r.attempted


# ---------------------------------------------------------------------------- exercise 2
@pytest.mark.parametrize("seed", [0, 11])
def test_exercise_welch_difference_interval_accepts_the_solution(seed):
    assert lesson07.check_welch_difference_interval(sol.welch_difference_interval, seed=seed, verbose=False)


def test_exercise_welch_difference_interval_solution_agrees_with_gspfk():
    a, b = [1.0, 1.3, 0.9], [2.0, 2.4, 1.7, 2.2]
    w = welch_interval(a, b)
    assert sol.welch_difference_interval(a, b) == pytest.approx((w["lo"], w["hi"]))


def test_exercise_welch_difference_interval_rejects_the_pooled_test():
    def pooled(a, b, level=0.95):
        (ma, sa), (mb, sb) = _mean_sd(a), _mean_sd(b)
        df = len(a) + len(b) - 2
        sp2 = ((len(a) - 1) * sa**2 + (len(b) - 1) * sb**2) / df
        se = math.sqrt(sp2 * (1 / len(a) + 1 / len(b)))
        q = t_quantile((1 + level) / 2, df) * se
        return ma - mb - q, ma - mb + q

    r = lesson07.check_welch_difference_interval(pooled, seed=0, verbose=False)
    assert not r and r.mistake == "pooled_variance"


def test_exercise_welch_difference_interval_rejects_added_standard_errors_and_a_reversed_difference():
    def added(a, b, level=0.95):
        (ma, sa), (mb, sb) = _mean_sd(a), _mean_sd(b)
        qa, qb = sa**2 / len(a), sb**2 / len(b)
        df = (qa + qb) ** 2 / (qa**2 / (len(a) - 1) + qb**2 / (len(b) - 1))
        half = t_quantile((1 + level) / 2, df) * (math.sqrt(qa) + math.sqrt(qb))
        return ma - mb - half, ma - mb + half

    r = lesson07.check_welch_difference_interval(added, seed=0, verbose=False)
    assert not r and r.mistake == "added_standard_errors"
    r = lesson07.check_welch_difference_interval(
        lambda a, b, level=0.95: sol.welch_difference_interval(b, a, level), seed=0, verbose=False
    )
    assert not r and r.mistake == "reversed_difference"


def test_exercise_welch_difference_interval_rejects_z():
    def z(a, b, level=0.95):
        (ma, sa), (mb, sb) = _mean_sd(a), _mean_sd(b)
        half = NormalDist().inv_cdf((1 + level) / 2) * math.sqrt(sa**2 / len(a) + sb**2 / len(b))
        return ma - mb - half, ma - mb + half

    r = lesson07.check_welch_difference_interval(z, seed=5, verbose=False)
    assert not r and r.mistake == "z_not_t"


# ---------------------------------------------------------------------------- exercise 3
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


def test_exercise_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    for checker in (lesson07.check_seed_mean_interval, lesson07.check_welch_difference_interval,
                    lesson07.check_equal_step_budget):  # fmt: skip
        monkeypatch.setenv("GSPFK_FAST", "0")
        r = checker(stub, seed=0, verbose=False)
        assert not r and not r.attempted
        monkeypatch.setenv("GSPFK_FAST", "1")
        r = checker(stub, seed=0, verbose=False)
        assert r and r.used_reference
