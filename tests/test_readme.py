"""The README's commands and example do what it says."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the book's results pages, where the measurements the README points to stand in full
RESULT_PAGES = sorted((ROOT / "book" / "results").glob("*.md"))


def _bash_blocks():
    return re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)


@pytest.mark.slow
def test_readme_example_runs_as_written(tmp_path, monkeypatch):
    """The API snippet, exactly as the README prints it, on a fresh machine: nothing but the
    installed package (a fresh working directory, no runs/, no dataset cache)."""
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GSPFK_CACHE", str(tmp_path / "cache"))
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["sol"].converged.shape == (4000,) and bool(ns["sol"].converged.all())
    assert ns["one"].converged and ns["position_mm"].shape == (4000, 3)
    assert not list(tmp_path.iterdir()) or [p.name for p in tmp_path.iterdir()] == ["cache"]


@pytest.mark.slow
def test_readme_test_command_collects_tests_and_notebooks_and_is_what_ci_runs():
    (cmd,) = [b.strip() for b in _bash_blocks() if "pytest" in b]
    ci_lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert cmd in ci_lines, ".ci/run must run the README's test command as one of its lines"
    argv = shlex.split(cmd)
    assert argv[:3] == ["python3", "-m", "pytest"]
    out = subprocess.run(
        [sys.executable, *argv[1:], "--collect-only", "-q"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    collected = [ln for ln in out.splitlines() if "::" in ln]
    notebooks = {ln.split("::")[0] for ln in collected if ln.startswith("notebooks/")}
    assert notebooks == {f"notebooks/{p.name}" for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")}
    assert any(ln.startswith("tests/test_fk.py::") for ln in collected)


def test_pretrained_table_is_generated_from_the_shipped_metadata():
    from tools.pretrained_table import PAGE, readme_block, table

    assert readme_block((ROOT / PAGE).read_text()) == table().strip(), (
        "run: python -m tools.pretrained_table --write-page"
    )


def _paper_numbers() -> set[float]:
    from gspfk import paper

    found: set[float] = set()

    def walk(v):
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, (list, tuple)):
            for x in v:
                walk(x)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            found.add(round(float(v), 4))

    for name in ("TABLE1", "TABLE3", "TABLE4", "TABLE5", "TABLE6", "TABLE7", "FIG8", "SECTION_4_3"):
        walk(getattr(paper, name))
    return found


def test_paper_columns_quote_gspfk_paper():
    """Every number in a 'paper' column of a table in the README or a results page of the book is
    one of gspfk.paper's (the source of truth)."""
    numbers = _paper_numbers()
    text = "\n\n".join(p.read_text() for p in [README, *RESULT_PAGES])
    checked = 0
    for table in re.findall(r"((?:^\|.*\|\n)+)", text, re.M):
        rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in table.strip().splitlines()]
        header = [h.lower() for h in rows[0]]
        cols = [i for i, h in enumerate(header) if h.startswith("paper")]
        for row in rows[2:]:
            for i in cols:
                for tok in re.findall(r"\d+\.\d+|\d+", row[i] if i < len(row) else ""):
                    v = float(tok)
                    if v in (1, 2, 3, 4, 800, 4000, 3090):  # table, layer and device names, not results
                        continue
                    assert round(v, 4) in numbers or round(v / 1000, 4) in numbers, f"README quotes {tok} ({row[0]})"
                    checked += 1
    assert checked >= 8


def test_readme_says_what_to_do_offline_and_quotes_no_stale_test_count():
    text = README.read_text()
    assert "pip install\n/path/to/torch-*.whl" in text or "pip install /path/to/torch-*.whl" in text
    assert not re.search(r"\b\d{2,} tests\b", text), "a test count goes stale: say it without the number"
    assert "runs/gct-fkp/checkpoint.pt" not in re.search(r"```python\n(.*?)```", text, re.S).group(1)


def test_readme_is_a_front_door():
    """At most 150 lines; every page it links to exists and is in the book's table of contents."""
    text = README.read_text()
    assert len(text.splitlines()) <= 150, f"README.md has {len(text.splitlines())} lines"
    links = re.findall(r"\]\(([^)#]+)\)", text)
    assert len(links) >= 8
    toc = (ROOT / "book" / "_toc.yml").read_text()
    for link in links:
        assert (ROOT / link).exists(), f"README links to a missing {link}"
        if link.startswith("book/") and link.endswith(".md"):
            assert f"file: {link[5:-3]}" in toc, f"{link} is not in book/_toc.yml"
    assert len(RESULT_PAGES) >= 6


def test_results_pages_name_their_commands_and_figures_exist():
    for page in RESULT_PAGES:
        text = page.read_text()
        assert "python -m " in text or "gspfk " in text, f"{page.name} names no command"
        for fig in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
            assert (page.parent / fig).exists(), f"{page.name}: missing figure {fig}"
