"""The house rule, checked on the source: each unit of the package (a top-level module, or a wing
folder) sits in a layer and imports only its own layer and the layers below it, eagerly *or*
lazily (every import statement in a module counts, including those inside functions); the wing
folders import each other without a cycle; and ``import gspfk`` loads the core only.

Layers, bottom up (the README and ``CONTRIBUTING.md`` show the same picture):

0. core: the primitives at the top of ``gspfk/``, the ``platforms/`` wing and the ``newton/`` wing
   (the shared Newton loop and its compiled kernel);
1. the ``modes/`` wing (every assembly mode, certified by homotopy);
2. the ``solver/`` wing (exact FK, which may ask the certified modes), then ``calibration``;
3. learning: ``nn/`` (networks and their losses) below ``learning/`` (trainers, weights, metrics);
4. top: ``paper``, ``urdf``, ``mjcf``, ``cli``, ``report/``, ``viz/``, ``course/``.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "gspfk"

LAYER = {
    **dict.fromkeys(["geometry", "rotations", "ik", "workspace", "graph", "settings", "data", "version"], 0),
    **dict.fromkeys(["sampling", "files"], 0),
    **dict.fromkeys(["platform", "platforms", "newton"], 0),
    "modes": 1,
    "solver": 2,
    "calibration": 2.5,  # it solves FK
    "nn": 3,
    "learning": 3.5,  # above nn: the trainers import the networks, never the other way
    **dict.fromkeys(["paper", "urdf", "mjcf", "cli", "report", "viz", "course", "__main__"], 4),
}
NAMES = {0: "core", 1: "modes", 2: "solver", 2.5: "calibration", 3: "learning", 3.5: "learning", 4: "top"}
FOLDERS = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
THIRD_PARTY_TOP_ONLY = {"matplotlib", "meshcat", "IPython"}
#: the top of gspfk/ holds at most this many modules besides __init__ and __main__ (issue 29)
MAX_TOP_MODULES = 14


def _unit(parts: tuple[str, ...]) -> str:
    return parts[0]


def _layer(unit: str) -> float:
    if unit not in LAYER:
        raise AssertionError(f"gspfk.{unit} is in no layer: add it to tests/test_layering.py")
    return LAYER[unit]


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        parts = path.relative_to(PKG).with_suffix("").parts
        if parts == ("__init__",):
            continue
        yield path, parts


def _imports(path: Path, parts: tuple[str, ...]):
    """(gspfk unit or None, third-party root) for every import in the file."""
    tree = ast.parse(path.read_text())
    package = ("gspfk",) + parts[:-1]  # the package this module lives in
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                root = a.name.split(".")
                yield (root[1] if root[0] == "gspfk" and len(root) > 1 else None), root[0]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                full = list(base) + (node.module.split(".") if node.module else [])
                if len(full) == 1:  # "from . import graph, rotations" at the top of the package
                    for a in node.names:
                        yield a.name, "gspfk"
                else:
                    yield full[1], "gspfk"
            else:
                root = node.module.split(".")
                if root == ["gspfk"]:
                    for a in node.names:
                        yield a.name, "gspfk"
                else:
                    yield (root[1] if root[0] == "gspfk" and len(root) > 1 else None), root[0]


def _unit_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path, parts in _modules():
        unit = _unit(parts)
        for target, _ in _imports(path, parts):
            if target is not None and target in LAYER and target != unit:
                graph.setdefault(unit, set()).add(target)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack + [node, nxt]
            if nxt not in state:
                found = visit(nxt, stack + [node])
                if found:
                    return found
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node, [])
            if found:
                return found
    return None


def test_every_module_belongs_to_a_layer():
    for _, parts in _modules():
        _layer(_unit(parts))


def test_the_top_of_the_package_is_short():
    top = sorted(p.stem for p in PKG.glob("*.py") if p.stem not in ("__init__", "__main__"))
    assert len(top) <= MAX_TOP_MODULES, f"{len(top)} modules at the top of gspfk/: {top}"
    for folder in FOLDERS:
        doc = ast.get_docstring(ast.parse((PKG / folder / "__init__.py").read_text()))
        assert doc and len(doc) > 40, f"gspfk/{folder}/__init__.py does not say what the wing is for"


@pytest.mark.parametrize("path,parts", list(_modules()), ids=lambda v: "/".join(v) if isinstance(v, tuple) else "")
def test_imports_go_down_only(path, parts):
    unit = _unit(parts)
    layer = _layer(unit)
    for target, root in _imports(path, parts):
        if target is not None and target != unit:
            assert _layer(target) <= layer, (
                f"gspfk.{'.'.join(parts)} ({NAMES[layer]}) imports gspfk.{target} ({NAMES[_layer(target)]})"
            )
        if layer < 4:
            assert root not in THIRD_PARTY_TOP_ONLY, f"gspfk.{'.'.join(parts)} ({NAMES[layer]}) imports {root}"


def test_no_cycle_between_units():
    assert _cycle(_unit_graph()) is None, f"import cycle between units: {_cycle(_unit_graph())}"


def test_the_checker_sees_lazy_imports_and_cycles(tmp_path):
    # A test that cannot fail is a defect: a lazy import inside a function must be found, from a
    # wing folder too, and a cycle between two units must be seen.
    bad = tmp_path / "fk.py"
    bad.write_text("def f():\n    from ..learning.train import train\n    import meshcat\n    from .. import viz\n")
    found = set(_imports(bad, ("solver", "fk")))
    assert ("learning", "gspfk") in found and (None, "meshcat") in found and ("viz", "gspfk") in found
    assert _cycle({"solver": {"modes"}, "modes": {"solver"}}) is not None
    assert _cycle({"solver": {"modes"}, "modes": {"newton"}}) is None


HEAVY = ["gspfk.nn", "gspfk.learning", "gspfk.viz", "gspfk.cli", "gspfk.paper", "gspfk.report", "meshcat"]


@pytest.mark.parametrize(
    "module", ["gspfk", "gspfk.ik", "gspfk.solver", "gspfk.solver.single", "gspfk.modes", "gspfk.data"]
)
def test_core_imports_stay_light(module):
    code = f"import sys, {module}; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]", f"importing {module} loaded {out.strip()}"


def test_learning_stack_does_not_load_the_top_layer():
    top = ["gspfk.paper", "gspfk.report", "gspfk.viz", "gspfk.cli"]
    code = f"import sys, gspfk.learning.train, gspfk.nn; print([m for m in {top!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"


def test_the_first_fk_call_does_not_load_torchs_symbolic_shapes():
    # torch.broadcast_shapes imports torch.fx.experimental.symbolic_shapes and sympy on first use
    # (0.5 s on a 2-core VM); gspfk.ik.broadcast_shapes keeps a first FK call without them
    code = (
        "import sys, torch, gspfk\n"
        "g = gspfk.GSPGeometry.paper()\n"
        "legs = gspfk.inverse_kinematics(g, torch.zeros(3, 3, dtype=torch.float64), torch.eye(3).expand(3, 3, 3))\n"
        "gspfk.forward_kinematics(g, legs, init=(torch.zeros(3), torch.eye(3)))\n"
        "print('torch.fx.experimental.symbolic_shapes' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "False"
