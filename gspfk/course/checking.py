"""Self-grading exercises: an :class:`Exercise` runs a learner's answer on fresh inputs and grades it.

Every lesson's exercise is an :class:`Exercise`: a reference solution (in
``gspfk.course.solutions``), a maker of fresh inputs, a comparison, and the typical wrong
answers (:class:`Mistake`) whose outputs it recognises, so that a failing answer gets the hint that
fits it ("your Jacobian is the transpose", "those angles are in degrees") rather than a bare "no".

The learner calls ``check_<name>(answer)`` from the lesson's module (``gspfk.course.lesson02``
and so on) or ``gspfk.course.check("<name>", answer)``. The answer is a function for most
exercises and a plain value for some (a set of vertex pairs, the index of a pose).

Stubs raise :class:`NotImplementedError` (functions) or are ``...`` (values). A checker that
meets a stub says "not attempted yet"; in fast mode (``GSPFK_FAST=1``, set by ``conftest.py``
for nbval and the book build) it then grades the reference solution instead, so that every
executed notebook runs every checker end to end.

Fresh inputs: each call draws a new seed unless ``seed=`` is given, and the seed is printed, so a
failure can be replayed with ``check_<name>(answer, seed=S)``.
"""

from __future__ import annotations

import inspect
import math
import secrets
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..settings import fast_mode

__all__ = ["Case", "CheckResult", "Exercise", "Mistake", "allclose", "check", "register", "REGISTRY"]


@dataclass(frozen=True)
class Case:
    """One set of inputs for an answer: ``answer(*args, **kwargs)``."""

    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Mistake:
    """A typical wrong answer: ``output(*case.args, **case.kwargs)`` is what that mistake returns
    on a case (usually the reference's output, transformed), and ``hint`` is what to tell the
    learner whose answer matches it."""

    name: str
    hint: str
    output: Callable[..., Any]


@dataclass
class CheckResult:
    """What a checker found. Truthy when the answer passed."""

    exercise: str
    passed: bool
    attempted: bool
    message: str
    seed: int | None = None
    mistake: str | None = None  # the name of the recognised mistake, where one matched
    used_reference: bool = False  # a stub met in fast mode: the reference solution was graded

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        return f"CheckResult({self.exercise!r}, passed={self.passed}, mistake={self.mistake!r})"


def _to_numpy(x):
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().to(torch.float64).numpy() if x.is_floating_point() else x.cpu().numpy()
    return np.asarray(x)


def allclose(atol: float = 1e-8, rtol: float = 1e-6) -> Callable[[Any, Any], str | None]:
    """A comparison for tensors, arrays, numbers and (nested) tuples or lists of them: ``None``
    when ``got`` equals ``want`` to the tolerances, else a sentence saying how it differs."""

    def compare(got, want) -> str | None:
        if isinstance(want, (tuple, list)) and not isinstance(want, torch.Tensor):
            if not isinstance(got, (tuple, list)) or len(got) != len(want):
                return f"expected a tuple of {len(want)} values, got {type(got).__name__}"
            for i, (g, w) in enumerate(zip(got, want, strict=True)):
                why = compare(g, w)
                if why:
                    return f"item {i}: {why}"
            return None
        if isinstance(want, (set, frozenset)):
            got_set = set(got) if isinstance(got, (set, frozenset, list, tuple)) else got
            if got_set == want:
                return None
            missing, extra = want - set(got_set or ()), set(got_set or ()) - want
            return f"{len(missing)} expected items missing, {len(extra)} unexpected items"
        try:
            g, w = _to_numpy(got), _to_numpy(want)
        except Exception as e:  # noqa: BLE001 - anything not array-like is simply wrong here
            return f"could not read the answer as an array ({type(got).__name__}: {e})"
        if g.shape != w.shape:
            return f"shape {tuple(g.shape)} where {tuple(w.shape)} was expected"
        if not np.all(np.isfinite(g)):
            return "the answer holds NaN or infinite values"
        if not np.allclose(g, w, atol=atol, rtol=rtol):
            err = float(np.max(np.abs(g - w)))
            return f"largest difference {err:.3g} (tolerance {atol:g} + {rtol:g} x |expected|)"
        return None

    return compare


def _is_stub(answer) -> bool:
    return answer is ... or answer is None


class Exercise:
    """An exercise with a checker.

    Args:
        name: the short name (``"leg_jacobian"``); the checker is ``check_<name>``.
        title: one line for the printed verdict.
        reference: the reference solution, a function (or, for ``kind="value"``, a function of no
            arguments that returns the expected value).
        make_cases: ``(generator) -> list[Case]``, fresh inputs drawn from a seeded generator.
        compare: ``(got, want) -> None | str``; default :func:`gspfk.course.checking.allclose`.
        mistakes: typical wrong answers with their hints, tried in order on a failing answer.
        hint: the hint for a failing answer that matches no known mistake.
        kind: ``"function"`` (the answer is called on each case) or ``"value"`` (the answer is
            compared with ``reference()``).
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
        kind: str = "function",
    ):
        if kind not in ("function", "value"):
            raise ValueError(f"kind must be 'function' or 'value', got {kind!r}")
        if kind == "function" and make_cases is None:
            raise ValueError(f"exercise {name!r}: a function exercise needs make_cases")
        self.name, self.title, self.reference = name, title, reference
        self.make_cases, self.kind = make_cases, kind
        self.compare = compare or allclose()
        self.mistakes, self.hint = tuple(mistakes), hint

    def __repr__(self) -> str:
        return f"Exercise({self.name!r}: {self.title})"

    @property
    def solution_source(self) -> str:
        """The reference solution's source code (what :func:`gspfk.course.show_solution` prints)."""
        return inspect.getsource(self.reference)

    def _cases(self, seed: int) -> list[Case]:
        if self.kind == "value":
            return [Case()]
        return list(self.make_cases(torch.Generator().manual_seed(seed)))

    def _run(self, answer, case: Case):
        if self.kind == "value":
            return answer
        return answer(*case.args, **case.kwargs)

    def _expected(self, case: Case):
        return self.reference() if self.kind == "value" else self.reference(*case.args, **case.kwargs)

    def _diagnose(self, got, case: Case) -> tuple[str | None, str]:
        for m in self.mistakes:
            try:
                if self.compare(got, m.output(*case.args, **case.kwargs)) is None:
                    return m.name, m.hint
            except Exception:  # noqa: BLE001 - a mistake that cannot be evaluated does not match
                continue
        return None, self.hint

    def grade(self, answer, *, seed: int | None = None) -> CheckResult:
        """Grade ``answer`` without printing (see :meth:`check`)."""
        seed = secrets.randbelow(2**31) if seed is None else int(seed)
        if _is_stub(answer):
            return CheckResult(self.name, False, False, "not attempted yet: the answer is still a stub", seed)
        if self.kind == "function" and not callable(answer):
            return CheckResult(self.name, False, True, f"expected a function, got {type(answer).__name__}", seed)
        cases = self._cases(seed)
        for i, case in enumerate(cases):
            try:
                got = self._run(answer, case)
            except NotImplementedError:
                msg = "not attempted yet: the stub raises NotImplementedError"
                return CheckResult(self.name, False, False, msg, seed)
            except Exception as e:  # noqa: BLE001 - the learner's error is the verdict
                msg = f"case {i + 1}: your answer raised {type(e).__name__}: {e}"
                return CheckResult(self.name, False, True, msg, seed)
            why = self.compare(got, self._expected(case))
            if why is not None:
                mistake, hint = self._diagnose(got, case)
                msg = f"case {i + 1} of {len(cases)}: {why}"
                return CheckResult(self.name, False, True, msg + (f"\n  hint: {hint}" if hint else ""), seed, mistake)
        n = len(cases)
        return CheckResult(self.name, True, True, f"{n} fresh case{'s' if n != 1 else ''}", seed)

    def check(self, answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
        """Grade ``answer`` on fresh inputs and print the verdict with a hint.

        A stub (``NotImplementedError`` or ``...``) is "not attempted"; in fast mode the reference
        solution is then graded in its place, and the result says so (``used_reference``).
        """
        result = self.grade(answer, seed=seed)
        if not result.attempted and fast_mode():
            ref = self.reference() if self.kind == "value" else self.reference
            result = self.grade(ref, seed=seed)
            result.used_reference = True
            result.message += " (fast mode: your stub is not filled in, so the reference solution was graded)"
        if verbose:
            verdict = "PASS" if result.passed else ("NOT ATTEMPTED" if not result.attempted else "FAIL")
            print(f"{verdict} · {self.title}: {result.message} [seed {result.seed}]")
        return result


#: Every exercise of the course by name, filled in as the lesson modules are imported.
REGISTRY: dict[str, Exercise] = {}


def register(exercise: Exercise) -> Callable[..., CheckResult]:
    """Add ``exercise`` to :data:`gspfk.course.checking.REGISTRY` and return its checker
    (``check_<name> = register(...)``)."""
    if exercise.name in REGISTRY:
        raise ValueError(f"an exercise named {exercise.name!r} is already registered")
    REGISTRY[exercise.name] = exercise

    def checker(answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
        return exercise.check(answer, seed=seed, verbose=verbose)

    checker.__name__ = f"check_{exercise.name}"
    see = ":meth:`gspfk.course.checking.Exercise.check`"
    checker.__doc__ = f"Check your answer to the exercise '{exercise.title}' on fresh inputs; see {see}."
    checker.exercise = exercise
    return checker


def check(name: str, answer, *, seed: int | None = None, verbose: bool = True) -> CheckResult:
    """Check ``answer`` against the exercise called ``name`` (see :data:`gspfk.course.checking.REGISTRY`)."""
    from . import _load_all

    _load_all()
    if name not in REGISTRY:
        raise KeyError(f"no exercise named {name!r}; known: {sorted(REGISTRY)}")
    return REGISTRY[name].check(answer, seed=seed, verbose=verbose)


def isclose_deg(a: float, b: float, tol_deg: float) -> bool:
    """True where two angles in degrees agree to ``tol_deg`` (helper for value exercises)."""
    return math.isfinite(a) and abs(a - b) <= tol_deg
