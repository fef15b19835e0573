"""The course is a course: every lesson has goals, derivations, exercises with checkers, a summary.

These are the measurable parts of issue 17: at least 10 ordered lessons, each with at least 1,500
words of explanation, learning goals, a summary, references and at least three exercises headed
"Exercise N: ..." whose checker (``check_<name>`` from ``gspfk.course.lessonNN``) the notebook
calls; code lines of at most 100 characters; across the course at least 30 display-math blocks and
every equation (1)-(20) of the paper cited.
"""

import json
import re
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
