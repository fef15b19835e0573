"""The course is a course: every lesson has goals, derivations, exercises with checkers, a summary.

These are the measurable parts of issue 17: at least 10 ordered lessons, each with at least 1,500
words of explanation, learning goals, a summary, references and at least three exercises headed
"Exercise N: ..." whose checker (``check_<name>`` from ``gspfk.course.lessonNN``) the notebook
calls; code lines of at most 100 characters; across the course at least 30 display-math blocks and
every equation (1)-(20) of the paper cited.
"""

import json
import re
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LESSONS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
MIN_WORDS = 1500
MAX_CODE_LINE = 100


def _cells(nb: Path, kind: str) -> list[str]:
    return ["".join(c["source"]) for c in json.loads(nb.read_text())["cells"] if c["cell_type"] == kind]


def words(markdown: str) -> int:
    """Words of prose: math ($...$, $$...$$) does not count."""
    text = re.sub(r"\$\$.*?\$\$", " ", markdown, flags=re.S)
    text = re.sub(r"\$[^$]*\$", " ", text)
    return len(text.split())


def display_math(markdown: str) -> int:
    blocks = re.findall(r"\$\$.+?\$\$", markdown, flags=re.S)
    return len(blocks) + len(re.findall(r"\\begin\{(align|equation)", markdown))


def cited_equations(markdown: str) -> set[int]:
    """Equation numbers cited as 'eq. (N)', 'eqs. (N)-(M)' or '(N), (M) and (K)' after 'eqs.'."""
    found = set()
    for m in re.finditer(r"[Ee]qs?\.?\s*((?:\(\d+\)\s*(?:[-–,]|and|to)?\s*)+)", markdown):
        nums = [int(n) for n in re.findall(r"\((\d+)\)", m.group(1))]
        found.update(nums)
        for a, b in re.findall(r"\((\d+)\)\s*[-–]\s*\((\d+)\)", m.group(1)):
            found.update(range(int(a), int(b) + 1))
    return found


def test_there_are_at_least_ten_ordered_lessons():
    numbers = [int(p.name[:2]) for p in LESSONS]
    assert len(LESSONS) >= 10 and numbers == list(range(1, len(LESSONS) + 1)), numbers


@pytest.mark.parametrize("nb", LESSONS, ids=lambda p: p.stem)
def test_lesson_has_goals_summary_references_and_enough_prose(nb):
    md = "\n".join(_cells(nb, "markdown"))
    assert words(md) >= MIN_WORDS, f"{nb.name}: {words(md)} words of explanation (< {MIN_WORDS})"
    for heading in ("learning goals", "prerequisites", "summary", "references"):
        assert re.search(rf"^#+\s*{heading}", md, re.I | re.M), f"{nb.name}: no '{heading}' heading"
    assert re.search(r"full[- ]mode", md, re.I), f"{nb.name}: the time of a full-mode run is not stated"


@pytest.mark.parametrize("nb", LESSONS, ids=lambda p: p.stem)
def test_lesson_has_three_exercises_each_with_a_checker(nb):
    cells = json.loads(nb.read_text())["cells"]
    titles = []
    for i, c in enumerate(cells):
        src = "".join(c["source"])
        if c["cell_type"] != "markdown":
            continue
        for m in re.finditer(r"^#+\s*Exercise (\d+):\s*(.+)$", src, re.M):
            later = "".join("".join(d["source"]) for d in cells[i + 1 : i + 5] if d["cell_type"] == "code")
            assert re.search(r"check(_\w+)?\(", later), f"{nb.name}: Exercise {m.group(1)} calls no checker"
            titles.append(m.group(1))
    assert len(titles) >= 3, f"{nb.name}: {len(titles)} exercises"
    assert titles == [str(k) for k in range(1, len(titles) + 1)], f"{nb.name}: exercises numbered {titles}"


@pytest.mark.parametrize("nb", LESSONS, ids=lambda p: p.stem)
def test_lesson_code_lines_fit_the_page_and_stay_inside_the_project(nb):
    for src in _cells(nb, "code"):
        for line in src.splitlines():
            assert len(line) <= MAX_CODE_LINE, f"{nb.name}: {len(line)}-character line: {line[:60]}..."
    text = nb.read_text()
    for outside in ("../shared", "shared/reference", "../benchmarks", "benchmarks/results"):
        assert outside not in text, f"{nb.name} reads or cites {outside}, which a user of the package lacks"


def test_every_lesson_has_an_exercise_module_with_tests():
    import importlib

    for nb in LESSONS:
        mod = importlib.import_module(f"gspfk.course.lesson{nb.name[:2]}")
        checkers = [n for n in dir(mod) if n.startswith("check_")]
        assert len(checkers) >= 3, f"gspfk.course.lesson{nb.name[:2]} has {checkers}"
        tests = ROOT / "tests" / f"test_exercises_lesson{nb.name[:2]}.py"
        assert tests.exists(), f"{tests.name} is missing"


def test_the_course_derives_and_cites_the_papers_equations():
    md = "\n".join(m for nb in LESSONS for m in _cells(nb, "markdown"))
    blocks = display_math(md)
    assert blocks >= 30, f"{blocks} display-math blocks in the course (< 30)"
    missing = set(range(1, 21)) - cited_equations(md)
    assert not missing, f"equations never cited: {sorted(missing)}"


def test_the_counters_can_fail():
    assert words("one $x = 1$ two $$y$$ three") == 3
    assert display_math("$$a$$ and $$b$$ \\begin{align} c \\end{align}") == 3
    assert cited_equations("eqs. (1)-(4) and eq. (9), see (12)") == {1, 2, 3, 4, 9}
    assert cited_equations("Eqs. (17), (18) and (19)") == {17, 18, 19}


def questions(markdown: str) -> list[tuple[int, bool]]:
    """The numbered open questions of a "## Questions" section, each with whether a discussion follows.

    A question is a line ``N. **...`` at the left margin or a ``### Question N`` heading; its discussion is a
    ``<details><summary>Discussion</summary>`` block before the next question or the section's end.
    """
    m = re.search(r"^## Questions\b(.*?)(?=^## |\Z)", markdown, re.S | re.M)
    if not m:
        return []
    parts = re.split(r"^(?:(\d+)\. \*\*|### Question (\d+)\b)", m.group(1), flags=re.M)
    parts = [p for p in parts if p is not None]
    return [(int(n), "<summary>Discussion</summary>" in body) for n, body in zip(parts[1::2], parts[2::2], strict=True)]


@pytest.mark.parametrize("nb", LESSONS, ids=lambda p: p.stem)
def test_lesson_ends_with_three_open_questions_each_with_a_folded_discussion(nb):
    found = questions("\n".join(_cells(nb, "markdown")))
    assert len(found) >= 3, f"{nb.name}: {len(found)} open questions in its '## Questions' section (< 3)"
    assert [n for n, _ in found] == list(range(1, len(found) + 1)), f"{nb.name}: questions numbered {found}"
    bare = [n for n, has in found if not has]
    assert not bare, f"{nb.name}: question(s) {bare} have no folded <details> discussion"


def test_the_question_counter_can_fail():
    md = "## Questions\n\n1. **A.** a?\n\n<details><summary>Discussion</summary>\nx\n</details>\n\n2. **B.** b?\n"
    assert questions(md) == [(1, True), (2, False)]
    assert questions(md + "\n## Summary\n\n3. **C.** <summary>Discussion</summary>") == [(1, True), (2, False)]
    assert questions("## Exercises\n\n1. **A.**") == []
    assert questions("## Questions\n### Question 1 · a\n<summary>Discussion</summary>\n### Question 2\n") == [
        (1, True),
        (2, False),
    ]


# ---------------------------------------------------------------------------- the checker (issue 28)
NO_SPOILERS = ("course.solutions", "show_solution(")


@pytest.mark.parametrize("nb", LESSONS, ids=lambda p: p.stem)
def test_no_lesson_imports_the_solutions_or_shows_one(nb):
    for i, src in enumerate(_cells(nb, "code")):
        for bad in NO_SPOILERS:
            assert bad not in src, f"{nb.name}: code cell {i} has {bad!r}: a spoiler a learner runs without asking"


def test_the_spoiler_scan_can_fail(tmp_path):
    cell = {"cell_type": "code", "source": ["from gspfk.course.solutions import lesson02\n"], "metadata": {}}
    nb = tmp_path / "99_x.ipynb"
    nb.write_text(json.dumps({"cells": [cell]}))
    assert any(bad in src for src in _cells(nb, "code") for bad in NO_SPOILERS)


def _toy(**kw):
    from gspfk.course.checking import Case, Exercise

    def double(x):
        return 2 * x

    def cases(g):
        return [Case((torch.randn(4, 3, generator=g, dtype=torch.float64),)) for _ in range(3)]

    return Exercise("toy_double", "twice a tensor", kw.pop("reference", double), cases, **kw)


torch = pytest.importorskip("torch")


def _stub(*args, **kwargs):
    raise NotImplementedError


def test_no_stub_of_any_exercise_is_reported_as_passed():
    from gspfk.course import REGISTRY, _load_all

    _load_all()
    assert len(REGISTRY) >= 30
    for name, ex in REGISTRY.items():
        r = ex.grade(... if ex.kind == "value" else _stub, seed=0)
        assert not r and not r.attempted, f"{name}: a stub graded {r!r}"


def test_fast_mode_grades_the_reference_but_a_stub_never_passes(monkeypatch, capsys):
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = _toy().check(_stub, seed=0)
    out = capsys.readouterr().out
    assert not r and not r.attempted and r.used_reference and r.reference_passed
    assert out.startswith("NOT ATTEMPTED (reference graded: PASS)"), out
    broken = _toy()
    broken.reference = lambda x: 2 * x + torch.nan  # a reference that fails its own checker says so
    r = broken.check(_stub, seed=0)
    assert not r and r.reference_passed is False and "reference graded: FAIL" in capsys.readouterr().out
    monkeypatch.setenv("GSPFK_FAST", "0")
    r = _toy().check(_stub, seed=0)
    assert not r and not r.used_reference and capsys.readouterr().out.startswith("NOT ATTEMPTED ·")


def test_show_solution_prints_code_only_after_a_graded_attempt(capsys):
    from gspfk.course import REGISTRY, _load_all, check, reset_attempts, show_solution

    _load_all()
    reset_attempts()
    for name in REGISTRY:
        show_solution(name)
        out = capsys.readouterr().out
        assert "def " not in out and "return" not in out and "try it first" in out, f"{name}: {out[:200]}"
    check("leg_lengths", _stub, seed=0, verbose=False)  # a stub is not an attempt
    show_solution("leg_lengths")
    assert "def " not in capsys.readouterr().out
    check("leg_lengths", lambda a, b, x, q: torch.zeros(6, dtype=torch.float64), seed=0, verbose=False)
    show_solution("leg_lengths")
    assert "def leg_lengths" in capsys.readouterr().out
    show_solution("pick_branch", force=True)  # force prints it before any attempt
    assert "def pick_branch" in capsys.readouterr().out
    reset_attempts()


def test_staged_hints_idea_first_then_recipe_and_precision_failures_say_so():
    from gspfk.course.checking import Mistake, reset_attempts

    ex = _toy(
        idea="IDEA: reread eq. (1)",
        recipe="RECIPE: multiply by two",
        mistakes=[Mistake("tripled", "HINT3: reread cell 4", lambda x: 3 * x, recipe="RECIPE3: two, not three")],
    )
    reset_attempts("toy_double")
    first = ex.check(lambda x: x + 1, seed=0, verbose=False)
    second = ex.check(lambda x: x + 1, seed=1, verbose=False)
    assert "IDEA" in first.message and "RECIPE" not in first.hint and first.stage == 1
    assert "RECIPE: multiply" in second.message and second.stage == 2
    reset_attempts("toy_double")
    first, second = (ex.check(lambda x: 3 * x, seed=s, verbose=False) for s in (0, 1))
    assert first.mistake == second.mistake == "tripled"
    assert "HINT3" in first.message and "RECIPE3" not in first.message and "RECIPE3" in second.message
    r = ex.check(lambda x: 2 * x * (1 + 3e-6), seed=0, verbose=False)
    assert not r and r.mistake == "precision" and "precision" in r.message and "RECIPE" not in r.message
    reset_attempts("toy_double")


def test_mutating_answers_right_ones_pass_wrong_ones_are_told():
    ex = _toy()

    def right_in_place(x):
        return x.mul_(2)

    def wrong_in_place(x):
        x.add_(1)
        return 3 * x

    r = ex.grade(right_in_place, seed=0)
    assert r and r.modified_inputs
    r = ex.grade(wrong_in_place, seed=0)
    assert not r and r.modified_inputs and "modified its inputs" in r.message
    assert ex.grade(lambda x: 2 * x, seed=0)  # the cases themselves were left alone


def test_crashes_nan_shapes_types_and_endless_loops_are_fail_verdicts():
    from gspfk.course.checking import Exercise

    ex = _toy(time_limit_s=0.5)

    def endless(x):
        while True:
            pass

    def swallows(x):
        while True:
            try:
                time.sleep(10)
            except Exception:  # noqa: BLE001 - an answer that would swallow a plain exception
                pass

    verdicts = {
        "raises": (lambda x: 1 / 0, "ZeroDivisionError"),
        "nan": (lambda x: x * torch.nan, "NaN"),
        "shape": (lambda x: (2 * x).T, "shape"),
        "type": (lambda x: {1, 2}, "expected an array"),
        "not a function": (torch.zeros(3), "expected a function"),
        "endless": (endless, "time limit"),
        "swallows": (swallows, "time limit"),
    }
    verdicts["exits"] = (lambda x: sys.exit(3), "SystemExit")  # sys.exit in an answer ends no kernel
    for what, (answer, said) in verdicts.items():
        r = ex.grade(answer, seed=0)
        assert not r and r.attempted and said in r.message and "\n" not in r.message, (what, r.message)
    pairs = Exercise("toy_pairs", "a set", lambda: {(0, 1), (1, 2)}, kind="value")
    for wrong in (torch.zeros(2), 3, lambda: {(0, 1)}, [[0, 1]], "01"):
        r = pairs.grade(wrong, seed=0)
        assert not r and r.attempted, (wrong, r)
    assert pairs.grade([(1, 2), (0, 1)], seed=0)


def test_the_time_limit_puts_an_earlier_timer_back():
    import signal

    from gspfk.course.running import time_limit

    if not hasattr(signal, "setitimer"):
        pytest.skip("no interval timers on this platform")
    old = signal.signal(signal.SIGALRM, lambda *a: None)
    signal.setitimer(signal.ITIMER_REAL, 100.0)
    try:
        with time_limit(5.0):
            pass
        left, _ = signal.getitimer(signal.ITIMER_REAL)
        assert 90.0 < left <= 100.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def test_forbidden_package_calls_are_named_and_audited():
    def package_double(x):  # stands for the package's function: it solves the lesson's case, x + x
        return x + x

    ex = _toy(reference=lambda x: 2 * x.flip(0), forbidden=(package_double,))
    r = ex.grade(package_double, seed=0)
    assert not r and r.mistake.startswith("forbidden:") and "package_double" in r.message
    assert ex.audit_forbidden(seed=0) == []
    assert _toy(forbidden=(package_double,)).audit_forbidden(seed=0) == [
        "test_forbidden_package_calls_are_named_and_audited.<locals>.package_double"
    ]


def test_reloading_a_lesson_replaces_its_exercises_and_other_modules_cannot():
    import importlib

    from gspfk.course import REGISTRY, lesson01, register

    before = REGISTRY["leg_lengths"]
    importlib.reload(lesson01)
    assert REGISTRY["leg_lengths"] is not before and REGISTRY["leg_lengths"].module == "gspfk.course.lesson01"
    with pytest.raises(ValueError, match="already registered"):
        register(_toy(reference=lambda x: x).__class__("leg_lengths", "x", lambda x: x, lambda g: []))


def test_a_property_comparison_reads_the_case_and_accepts_any_right_form():
    from gspfk.course.checking import Case, Exercise

    def null_direction(A):  # any nonzero vector v with A v = 0 is right, in any scale or sign
        return torch.linalg.svd(A).Vh[-1]

    def cases(g):
        out = []
        for _ in range(3):
            A = torch.randn(3, 4, generator=g, dtype=torch.float64)
            out.append(Case((A,)))
        return out

    def in_null_space(got, want, case):
        (A,) = case.args
        v = torch.as_tensor(got, dtype=torch.float64)
        if v.shape != (4,) or float(v.norm()) < 1e-9:
            return "expected a nonzero vector of 4 numbers"
        return None if float((A @ v).norm()) < 1e-9 * float(v.norm()) else "A v is not zero"

    ex = Exercise("toy_null", "a null direction", null_direction, cases, compare=in_null_space, compare_case=True)
    assert ex.grade(lambda A: -3.0 * null_direction(A), seed=0)  # another scale and sign: right
    r = ex.grade(lambda A: torch.ones(4, dtype=torch.float64), seed=0)
    assert not r and "A v is not zero" in r.message and r.mistake is None
    r = ex.grade(lambda A: null_direction(A) * (1 + 1e-6), seed=0)
    assert r  # a property check has no 'precision' verdict for a scaled right answer


def test_the_time_limit_is_configurable(monkeypatch):
    from gspfk.course.checking import TIME_LIMIT_S

    assert _toy().time_limit_s == TIME_LIMIT_S
    assert _toy(time_limit_s=2).time_limit_s == 2.0
    monkeypatch.setenv("GSPFK_CHECK_TIME_LIMIT_S", "7.5")
    assert _toy().time_limit_s == 7.5
    for bad in ("soon", "0", "-1", "nan"):
        monkeypatch.setenv("GSPFK_CHECK_TIME_LIMIT_S", bad)
        with pytest.raises(ValueError, match="GSPFK_CHECK_TIME_LIMIT_S|time_limit_s"):
            _toy()
