"""The README's commands and example do what it says."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from gspfk.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _bash_blocks():
    return re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)


@pytest.mark.slow
def test_readme_example_runs(tmp_path):
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    cfg = TrainConfig(model="gct-fkp", model_kwargs={"hidden": 16, "blocks": 1}, epochs=1, n_total=500, n_eval=100)
    ckpt = train(cfg, tmp_path / "g", progress=False, cache_dir=tmp_path).checkpoint
    assert "runs/gct-fkp/checkpoint.pt" in code
    ns = {}
    exec(compile(code.replace("runs/gct-fkp/checkpoint.pt", str(ckpt)), "README.md", "exec"), ns)
    # (the solve from a barely trained model need not converge everywhere)
    assert ns["sol"].converged.shape == (4000,) and ns["one"].converged and ns["position_mm"].shape == (4000, 3)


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


def test_readme_pretrained_table_is_generated_from_the_shipped_metadata():
    from benchmarks.pretrained_table import readme_block, table

    assert readme_block(README.read_text()) == table().strip(), (
        "run: python -m benchmarks.pretrained_table --write-readme"
    )
