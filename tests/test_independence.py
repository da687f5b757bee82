"""truth/ must not share code with the model under test (design.md, Layout)."""

import ast
import sys
from pathlib import Path

TRUTH = Path(__file__).resolve().parent.parent / "truth"
ALLOWED = {"numpy", "scipy"} | set(sys.stdlib_module_names)


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.module.split(".")[0], node.lineno


def test_truth_imports_only_numpy_scipy_and_stdlib():
    files = sorted(TRUTH.glob("*.py"))
    assert files, "truth/ has no modules"
    bad = [f"{f.name}:{line}: import {mod}" for f in files for mod, line in _imports(f)
           if mod not in ALLOWED]
    assert not bad, "truth/ imports outside numpy/scipy/stdlib:\n" + "\n".join(bad)


def test_the_checker_catches_a_cross_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import numpy\nfrom vtxo_validate.model.linear import propagate_linear\n")
    assert [m for m, _ in _imports(f) if m not in ALLOWED] == ["vtxo_validate"]
