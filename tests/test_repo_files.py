"""The habits of a maintained package: the files exist, and pre-commit runs CI's ruff."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_maintenance_files_exist():
    for name in ("LICENSE", "CHANGELOG.md", "CITATION.cff", "CONTRIBUTING.md", ".pre-commit-config.yaml"):
        assert (ROOT / name).is_file(), name
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text()
    cff = (ROOT / "CITATION.cff").read_text()
    assert "cff-version:" in cff and "references:" in cff and "FKP regression" in cff


def test_pre_commit_uses_the_ruff_ci_installs():
    pinned = re.search(r'"ruff==([0-9.]+)"', (ROOT / "pyproject.toml").read_text())
    assert pinned, "the dev extra pins ruff (CI installs it)"
    rev = re.search(r"ruff-pre-commit\s+rev:\s*v([0-9.]+)", (ROOT / ".pre-commit-config.yaml").read_text())
    assert rev and rev.group(1) == pinned.group(1), "pre-commit's ruff and CI's differ"
