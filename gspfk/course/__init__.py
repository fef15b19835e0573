"""The course's exercises, graded by the package (top layer).

Each lesson ``NN`` has a module ``gspfk.course.lessonNN`` whose ``check_<name>(answer)`` grade the
lesson's exercises on fresh inputs, and a module ``gspfk.course.solutions.lessonNN`` with the
reference solutions. A learner writes the stub in the notebook, then calls the checker::

    from gspfk.course import lesson02
    lesson02.check_leg_jacobian(my_leg_jacobian)

:func:`check` does the same by name, and :func:`show_solution` prints a reference solution once you
have tried (after a graded attempt in this kernel, or with ``force=True``). See
:mod:`gspfk.course.checking` for how grading works (fresh seeds, staged hints, what fast mode does
with an unfilled stub).
"""

from __future__ import annotations

import importlib
import pkgutil

from .checking import REGISTRY, CheckResult, Exercise, Mistake, check, register, reset_attempts, show_solution

__all__ = [
    "REGISTRY",
    "CheckResult",
    "Exercise",
    "Mistake",
    "check",
    "lessons",
    "register",
    "reset_attempts",
    "show_solution",
]


def lessons() -> list[str]:
    """The names of the lesson modules that hold exercises (``lesson01``, ``lesson02``, ...)."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name.startswith("lesson"))


def _load_all() -> None:
    for name in lessons():
        importlib.import_module(f"{__name__}.{name}")
