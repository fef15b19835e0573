"""Self-grading exercises: an :class:`Exercise` runs a learner's answer on fresh inputs and grades it.

Every lesson's exercise is an :class:`Exercise`: a reference solution (in
``gspfk.course.solutions``), a maker of fresh inputs, a comparison, and the typical wrong
answers (:class:`Mistake`) whose outputs it recognises, so that a failing answer gets the hint that
fits it rather than a bare "no".

The learner calls ``check_<name>(answer)`` from the lesson's module (``gspfk.course.lesson02``
and so on) or ``gspfk.course.check("<name>", answer)``. The answer is a function for most
exercises and a plain value for some (a set of vertex pairs, the index of a pose).

How a check runs:

- **Stubs** raise :class:`NotImplementedError` (functions) or are ``...`` (values): the verdict is
  NOT ATTEMPTED and ``passed`` is False. In fast mode (``GSPFK_FAST=1``, set by ``conftest.py`` for
  nbval and the book build) the reference solution is graded too, so every executed notebook runs
  every checker end to end, and the verdict reads "NOT ATTEMPTED (reference graded: PASS)".
- **Staged hints**, counted per exercise in this kernel: the first failure names the idea and what
  to reread (``Mistake.hint`` or ``Exercise(idea=...)``); a later one gives the recipe
  (``Mistake.recipe`` or ``Exercise(recipe=...)``). A miss by a tiny relative amount is reported as
  a precision failure instead. :func:`show_solution` prints code only after a graded attempt.
- **Robustness**: the expected value is computed first; the answer gets deep copies of the inputs
  (an answer that wrote into them is told so); an exception, NaN, a wrong shape or type, or a run
  over the time limit is a FAIL with a one-line message, never an exception out of the checker.
- **Forbidden shortcuts**: ``Exercise(forbidden=(fn, ...))`` names package functions whose
  one-line call must not pass; an answer whose outputs match one of them is told so, and
  :meth:`Exercise.audit_forbidden` lets a test prove that such a call fails.

Fresh inputs: each call draws a new seed unless ``seed=`` is given, and the seed is printed, so a
failure can be replayed with ``check_<name>(answer, seed=S)``.
"""

from __future__ import annotations

import inspect
import secrets
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from ..settings import fast_mode
from .comparing import allclose, has_nonfinite, relative_gap, same_value
from .running import TIME_LIMIT_S, TimeUp, copy_inputs, is_stub, one_line, resolve_time_limit, time_limit

__all__ = [
    "Case",
    "CheckResult",
    "Exercise",
    "Mistake",
    "allclose",
    "check",
    "register",
    "reset_attempts",
    "show_solution",
    "REGISTRY",
    "TIME_LIMIT_S",
]

#: A miss smaller than this, relative to the expected value's size, is a precision failure.
PRECISION_RTOL = 1e-4


@dataclass(frozen=True)
class Case:
    """One set of inputs for an answer: ``answer(*args, **kwargs)``."""

    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Mistake:
    """A typical wrong answer: ``output(*case.args, **case.kwargs)`` is what that mistake returns
    on a case (usually the reference's output, transformed). ``hint`` is the first thing to tell a
    learner whose answer matches it (the idea, what to reread); ``recipe``, where given, is what a
    later failure with the same mistake shows (how to fix it)."""

    name: str
    hint: str
    output: Callable[..., Any]
    recipe: str | None = None


@dataclass
class CheckResult:
    """What a checker found. Truthy when the answer passed (never for a stub)."""

    exercise: str
    passed: bool
    attempted: bool
    message: str
    seed: int | None = None
    mistake: str | None = None  # the name of the recognised mistake ("precision", "forbidden:<fn>", ...)
    used_reference: bool = False  # a stub met in fast mode: the reference solution was graded too
    reference_passed: bool | None = None  # that grading's verdict
    hint: str = ""  # the hint or recipe shown (also inside ``message``)
    stage: int = 0  # 1: the first failure of this exercise in this kernel (idea), 2+: later (recipe)
    modified_inputs: bool = False  # the answer wrote into (its copy of) the inputs

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        return f"CheckResult({self.exercise!r}, passed={self.passed}, mistake={self.mistake!r})"


_AGAIN = " (a second failure shows the recipe)"

#: Per exercise name, in this kernel: graded failures so far (for staged hints) and graded attempts.
_FAILURES: dict[str, int] = {}
_ATTEMPTED: set[str] = set()


def reset_attempts(name: str | None = None) -> None:
    """Forget this kernel's attempts (of one exercise, or all): hints start again at the idea and
    :func:`show_solution` asks for an attempt again."""
    names = [name] if name is not None else list(_ATTEMPTED | set(_FAILURES))
    for n in names:
        _ATTEMPTED.discard(n)
        _FAILURES.pop(n, None)


class Exercise:
    """An exercise with a checker.

    Args:
        name: the short name (``"leg_jacobian"``); the checker is ``check_<name>``.
        title: one line for the printed verdict.
        reference: the reference solution, a function (or, for ``kind="value"``, a function of no
            arguments that returns the expected value).
        make_cases: ``(generator) -> list[Case]``, fresh inputs drawn from a seeded generator.
        compare: ``(got, want) -> None | str``; default :func:`gspfk.course.comparing.allclose`.
            With ``compare_case=True`` it is ``(got, want, case) -> None | str``: a property check
            that reads the inputs (for answers that are right in many forms, a basis of a subspace, say).
        mistakes: typical wrong answers with their hints, tried in order on a failing answer.
        hint: the old name of ``idea`` (kept: an exercise that gives only ``hint`` shows it).
        idea: first failure that matches no mistake: the idea and the equation or cell to reread.
        recipe: a later failure: how to compute the answer, step by step (no code).
        forbidden: package functions (``answer``-compatible callables) that must not pass; an
            answer whose outputs match one of them where the expected answer differs is told so.
        kind: ``"function"`` (the answer is called on each case) or ``"value"`` (the answer is
            compared with ``reference()``).
        time_limit_s: wall-clock limit for all the answer's runs in one check (default
            :data:`gspfk.course.running.TIME_LIMIT_S`, or the environment's ``GSPFK_CHECK_TIME_LIMIT_S``).
        compare_case: pass the :class:`~gspfk.course.checking.Case` to ``compare`` as a third argument
            (see ``compare``).
    """

    def __init__(
        self,
        name: str,
        title: str,
        reference: Callable[..., Any],
        make_cases: Callable[[torch.Generator], Sequence[Case]] | None = None,
        *,
        compare: Callable[[Any, Any], str | None] | None = None,
        mistakes: Sequence[Mistake] = (),
        hint: str = "",
        idea: str = "",
        recipe: str = "",
        forbidden: Sequence[Callable[..., Any]] = (),
        kind: str = "function",
        time_limit_s: float | None = None,
        compare_case: bool = False,
    ):
        if kind not in ("function", "value"):
            raise ValueError(f"kind must be 'function' or 'value', got {kind!r}")
        if kind == "function" and make_cases is None:
            raise ValueError(f"exercise {name!r}: a function exercise needs make_cases")
        self.name, self.title, self.reference = name, title, reference
        self.make_cases, self.kind = make_cases, kind
        self.compare = compare or allclose()
        self.mistakes = tuple(mistakes)
        self.idea, self.recipe = idea or hint, recipe
        self.hint = self.idea  # the old attribute
        self.forbidden, self.time_limit_s = tuple(forbidden), resolve_time_limit(time_limit_s)
        self.compare_case = bool(compare_case)
        self.module: str | None = None  # set by register()

    def __repr__(self) -> str:
        return f"Exercise({self.name!r}: {self.title})"

    @property
    def solution_source(self) -> str:
        """The reference solution's source code (what :func:`show_solution` prints)."""
        return inspect.getsource(self.reference)

    # ------------------------------------------------------------------ running one case
    def _cases(self, seed: int) -> list[Case]:
        if self.kind == "value":
            return [Case()]
        return list(self.make_cases(torch.Generator().manual_seed(seed)))

    def _expected(self, case: Case):
        if self.kind == "value":
            return self.reference()
        c = copy_inputs(case)
        return self.reference(*c.args, **c.kwargs)

    def _compare_raw(self, got, want, case: Case) -> str | None:
        return self.compare(got, want, case) if self.compare_case else self.compare(got, want)

    def _compare(self, got, want, case: Case) -> str | None:
        if self.kind == "value" and callable(got) and not callable(want):
            return f"expected a value, got a {type(got).__name__}: call it and pass what it returns"
        if has_nonfinite(got, want):
            return "your answer holds NaN or infinite values"
        try:
            return self._compare_raw(got, want, case)
        except Exception as e:  # noqa: BLE001 - an answer of the wrong type is simply wrong
            return f"could not compare your answer ({type(got).__name__}) with the expected value: {one_line(e)}"

    def _matches(self, fn: Callable[..., Any], got, case: Case) -> bool:
        try:
            c = copy_inputs(case)
            return self._compare_raw(got, fn(*c.args, **c.kwargs), case) is None
        except Exception:  # noqa: BLE001 - a mistake or package call that cannot run does not match
            return False

    def _diagnose(self, got, want, case: Case, stage: int) -> tuple[str | None, str, str]:
        """The recognised mistake (or None), the text to show at this stage, and its label."""
        for m in self.mistakes:
            if self._matches(m.output, got, case):
                if stage > 1 and m.recipe:
                    return m.name, m.recipe, "recipe"
                return m.name, m.hint + (_AGAIN if m.recipe else ""), "hint"
        for fn in self.forbidden:
            if self._matches(fn, got, case):
                what = getattr(fn, "__qualname__", repr(fn))
                text = (
                    f"your answer returns what the package's {what} returns, which is not what this exercise "
                    "asks: reread the exercise's statement (its inputs or convention differ from the lesson's)."
                )
                return f"forbidden:{what}", text, "hint"
        gap = None if self.compare_case else relative_gap(got, want)  # a property: many right answers
        if gap is not None and 0 < gap < PRECISION_RTOL:
            text = (
                f"a precision failure: your answer is off by a relative {gap:.1e}, above the tolerance. The idea "
                "looks right; look for float32 arithmetic, a rounded constant or a cancellation."
            )
            return "precision", text, "hint"
        if stage > 1 and self.recipe:
            return None, self.recipe, "recipe"
        return None, self.idea + (_AGAIN if self.recipe and self.idea else ""), "hint"

    # ------------------------------------------------------------------ grading
    def _grade_case(self, answer, case: Case, where: str, deadline: float, stage: int, seed: int):
        """Run ``answer`` on one case: a failing :class:`CheckResult`, or ``(None, changed)``."""
        want = self._expected(case)
        mine = copy_inputs(case)

        def fail(msg, mistake=None, **kw):
            return CheckResult(self.name, False, True, msg, seed, mistake, stage=stage, **kw), False

        try:
            with time_limit(deadline - time.monotonic()):
                got = answer if self.kind == "value" else answer(*mine.args, **mine.kwargs)
        except NotImplementedError:
            msg = "not attempted yet: the stub raises NotImplementedError"
            return CheckResult(self.name, False, False, msg, seed), False
        except TimeUp:
            return fail(f"{where}: your answer ran past the time limit of {self.time_limit_s:g} s", "time_limit")
        except (Exception, SystemExit) as e:  # noqa: BLE001 - the learner's error is the verdict
            return fail(f"{where}: your answer raised {one_line(e)}")
        try:
            changed = mine is not case and not same_value(mine, case)
        except Exception:  # noqa: BLE001 - inputs turned into something we cannot compare: changed
            changed = True
        why = self._compare(got, want, case)
        if why is None:
            return None, changed
        mistake, hint, label = self._diagnose(got, want, case, stage)
        if changed:
            why += "; and your answer modified its inputs (work on copies: x = x.clone())"
        msg = f"{where}: {why}" + (f"\n  {label}: {hint}" if hint else "")
        return fail(msg, mistake, hint=hint, modified_inputs=changed)

    def grade(self, answer, *, seed: int | None = None, stage: int = 1) -> CheckResult:
        """Grade ``answer`` without printing or counting the attempt (see :meth:`check`); ``stage``
        picks the hint of a failure (1: the idea, 2: the recipe)."""
        seed = secrets.randbelow(2**31) if seed is None else int(seed)
        if is_stub(answer):
            return CheckResult(self.name, False, False, "not attempted yet: the answer is still a stub", seed)
        if self.kind == "function" and not callable(answer):
            msg = f"expected a function, got {type(answer).__name__}"
            return CheckResult(self.name, False, True, msg, seed, stage=stage)
        cases = self._cases(seed)
        deadline = time.monotonic() + self.time_limit_s
        modified = False
        for i, case in enumerate(cases):
            where = f"case {i + 1} of {len(cases)}"
            if time.monotonic() > deadline:
                msg = f"before {where}: your answer ran past the time limit of {self.time_limit_s:g} s"
                return CheckResult(self.name, False, True, msg, seed, "time_limit", stage=stage)
            failed, changed = self._grade_case(answer, case, where, deadline, stage, seed)
            if failed is not None:
                return failed
            modified = modified or changed
        n = len(cases)
        msg = f"{n} fresh case{'s' if n != 1 else ''}"
        if modified:
            msg += " (it wrote into its inputs, which is allowed here)"
        return CheckResult(self.name, True, True, msg, seed, modified_inputs=modified)

    def check(self, answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
        """Grade ``answer`` on fresh inputs, count the attempt in this kernel, and print the verdict.

        A stub (``NotImplementedError`` or ``...``) is NOT ATTEMPTED and does not pass; in fast mode
        the reference solution is graded as well and its verdict printed beside."""
        stage = _FAILURES.get(self.name, 0) + 1
        result = self.grade(answer, seed=seed, stage=stage)
        if result.attempted:
            _ATTEMPTED.add(self.name)
            if not result.passed:
                _FAILURES[self.name] = stage
        verdict = "PASS" if result.passed else ("FAIL" if result.attempted else "NOT ATTEMPTED")
        if not result.attempted and fast_mode():
            ref = self.reference() if self.kind == "value" else self.reference
            graded = self.grade(ref, seed=result.seed)
            result.used_reference, result.reference_passed = True, graded.passed
            verdict += f" (reference graded: {'PASS' if graded.passed else 'FAIL'})"
            if not graded.passed:
                result.message += f"; the reference failed: {graded.message}"
        if verbose:
            print(f"{verdict} · {self.title}: {result.message} [seed {result.seed}]")
        return result

    def audit_forbidden(self, seed: int = 0) -> list[str]:
        """The names of the ``forbidden`` package functions whose one-line call this checker would
        accept (none, for a well-posed exercise): for tests."""
        accepted = []
        for fn in self.forbidden:
            if self.grade(fn, seed=seed).passed:
                accepted.append(getattr(fn, "__qualname__", repr(fn)))
        return accepted


#: Every exercise of the course by name, filled in as the lesson modules are imported.
REGISTRY: dict[str, Exercise] = {}


def register(exercise: Exercise) -> Callable[..., CheckResult]:
    """Add ``exercise`` to ``REGISTRY`` and return its checker (``check_<name> = register(...)``).

    Registering a name again from the module that registered it first replaces it (so that
    ``importlib.reload`` of a lesson module works); from another module it is an error."""
    module = sys._getframe(1).f_globals.get("__name__")
    old = REGISTRY.get(exercise.name)
    if old is not None and old.module != module:
        raise ValueError(f"an exercise named {exercise.name!r} is already registered by {old.module}")
    exercise.module = module
    REGISTRY[exercise.name] = exercise

    def checker(answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
        return exercise.check(answer, seed=seed, verbose=verbose)

    checker.__name__ = f"check_{exercise.name}"
    see = ":meth:`gspfk.course.checking.Exercise.check`"
    checker.__doc__ = f"Check your answer to the exercise '{exercise.title}' on fresh inputs; see {see}."
    checker.exercise = exercise
    return checker


def _lookup(name: str) -> Exercise:
    from . import _load_all

    _load_all()
    if name not in REGISTRY:
        raise KeyError(f"no exercise named {name!r}; known: {sorted(REGISTRY)}")
    return REGISTRY[name]


def check(name: str, answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
    """Check ``answer`` against the exercise called ``name`` (see ``REGISTRY``)."""
    return _lookup(name).check(answer, seed=seed, verbose=verbose)


def show_solution(name: str, force: bool = False) -> None:
    """Print the reference solution of the exercise called ``name``, once you have tried it: after
    a graded attempt (a PASS or a FAIL, not a stub) in this kernel, or with ``force=True``. Before
    that it prints what to do, and no code."""
    ex = _lookup(name)
    if not (force or name in _ATTEMPTED):
        where = ex.module.rsplit(".", 1)[-1] if ex.module else "the lesson"
        print(
            f"No solution yet for '{ex.title}': try it first. Fill in the stub, run "
            f"check_{name}(your_answer) from gspfk.course.{where}, read the hint, and try again. "
            f"After a graded attempt show_solution({name!r}) prints the reference; "
            f"show_solution({name!r}, force=True) prints it now."
        )
        return
    print(ex.solution_source)
