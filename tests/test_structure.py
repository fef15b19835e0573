"""One concept per room, for the whole package (issue 16's measurable parts): no module over 400
lines, no function over 80, and the environment read only in ``gspfk.settings`` (torchrun's
WORLD_SIZE and LOCAL_RANK excepted, which the trainer reads where it starts a process group)."""

import ast
import re
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "gspfk"
MODULES = sorted(PKG.rglob("*.py"))
TORCHRUN = {"WORLD_SIZE", "LOCAL_RANK", "RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"}


def _id(p: Path) -> str:
    return str(p.relative_to(PKG))


def long_parts(src: str, max_module: int = 400, max_function: int = 80) -> list[str]:
    out = []
    n = len(src.splitlines())
    if n > max_module:
        out.append(f"module of {n} lines")
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            k = node.end_lineno - node.lineno + 1
            if k > max_function:
                out.append(f"{node.name} has {k} lines")
    return out


def environment_reads(src: str) -> list[str]:
    """The names read through os.environ / os.getenv that are not torchrun's."""
    names = re.findall(r"os\.(?:environ(?:\.get)?\s*[\[(]|getenv\s*\()\s*[\"'](\w+)", src)
    bare = len(re.findall(r"os\.environ|os\.getenv", src))
    unknown = ["<dynamic>"] * (bare - len(names))
    return [n for n in names if n not in TORCHRUN] + unknown


@pytest.mark.parametrize("path", MODULES, ids=_id)
def test_modules_and_functions_are_short(path):
    assert not long_parts(path.read_text()), f"gspfk/{_id(path)}: {long_parts(path.read_text())}"


@pytest.mark.parametrize("path", [p for p in MODULES if p.name != "settings.py"], ids=_id)
def test_the_environment_is_read_in_settings_only(path):
    assert not environment_reads(path.read_text()), f"gspfk/{_id(path)} reads {environment_reads(path.read_text())}"


def test_the_structure_checks_can_fail():
    long_fn = "def f():\n" + "    x = 1\n" * 90
    assert long_parts(long_fn) == ["f has 91 lines"]
    assert long_parts("x = 1\n" * 401) == ["module of 401 lines"]
    assert environment_reads('import os\nos.environ.get("GSPFK_CACHE")\nos.environ["WORLD_SIZE"]') == ["GSPFK_CACHE"]
    assert environment_reads("import os\nk = 'X'\nos.environ[k]") == ["<dynamic>"]
