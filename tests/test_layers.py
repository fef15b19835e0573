"""The house rule: the core (geometry, rotations, kinematics, graph) and `import gspfk` never pull in
models, training, plotting or meshcat."""

import subprocess
import sys

import pytest

HEAVY = ["gspfk.nn", "gspfk.train", "gspfk.viz", "gspfk.cli", "meshcat"]


@pytest.mark.parametrize("module", ["gspfk", "gspfk.geometry", "gspfk.rotations", "gspfk.kinematics", "gspfk.graph"])
def test_core_imports_stay_light(module):
    code = f"import sys, {module}; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]", f"importing {module} loaded {out.strip()}"
