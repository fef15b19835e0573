"""The README's Python example runs as written (with its checkpoint path pointed at a tiny run)."""

import re
from pathlib import Path

from gspfk.train import TrainConfig, train

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs(tmp_path):
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    cfg = TrainConfig(model="gct-fkp", model_kwargs={"hidden": 16, "blocks": 1}, epochs=1, n_total=500, n_eval=100)
    ckpt = train(cfg, tmp_path / "g", progress=False, cache_dir=tmp_path).checkpoint
    assert "runs/gct-fkp/checkpoint.pt" in code
    ns = {}
    exec(compile(code.replace("runs/gct-fkp/checkpoint.pt", str(ckpt)), "README.md", "exec"), ns)
    # (the last solve starts from a barely trained model, so not every pose need converge)
    assert ns["sol"].converged.shape == (4000,) and ns["ok"] and ns["position_mm"].shape == (4000, 3)


def test_readme_test_command_is_the_ci_command():
    ci = (README.parent / ".ci" / "run").read_text()
    cmd = "python3 -m pytest --nbval-lax --nbval-current-env tests notebooks"
    assert cmd in README.read_text() and cmd in ci
