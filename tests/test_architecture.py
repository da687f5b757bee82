"""The import graph of vtxo_validate/: no cycle between modules, and each
package imports only the layers below it (docs/architecture.md draws them).

Every import counts, at module level or inside a function: a lazy import
hides a cycle from the interpreter, not from a reader."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "vtxo_validate"

#: The layers, lowest first; a unit (a top-level module or package of
#: vtxo_validate/) may import units of its own layer's predecessors only.
#: docs/architecture.md says what each holds.
LAYERS = [
    {"constants", "errors", "_version", "_data", "argtypes", "terminal"},
    {"provenance"},
    {"orbital"},
    {"models"},
    {"cases"},
    {"store"},
    {"pipeline"},
    {"plots"},
    {"figures_worker"},
    {"deltav"},
    {"verdicts"},
    {"api"},
    {"maps"},
    {"__init__"},
    {"cli"},
    {"__main__"},
]


def modules(root):
    """{dotted module name: path} of a package tree."""
    out = {}
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root.parent).with_suffix("")
        out[".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)] = f
    return out


def imports(mods, top):
    """{module: {imported module of the tree}}; ``from pkg import name``
    names the submodule when there is one, else the package."""
    edges = {}
    for m, f in mods.items():
        pkg = m if f.name == "__init__.py" else m.rpartition(".")[0]
        out = set()
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                if base.split(".")[0] != top:
                    continue
                for a in node.names:
                    out.add(f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base)
        out.discard(m)
        edges[m] = {x for x in out if x in mods}
    return edges


def cycles(edges):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def unit(module):
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def upward(edges, layers):
    """Imports of a unit from its own layer's successors or peers outside it."""
    rank = {u: k for k, layer in enumerate(layers) for u in layer}
    bad = []
    for m, targets in edges.items():
        for t in targets:
            a, b = unit(m), unit(t)
            if a != b and rank.get(b, len(layers)) >= rank.get(a, -1):
                bad.append(f"{m} imports {t} ({a} may import only layers below it)")
    return sorted(bad)


def test_the_import_graph_has_no_cycle():
    mods = modules(ROOT)
    assert len(mods) > 50, "the package tree was not found"
    found = cycles(imports(mods, "vtxo_validate"))
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_each_package_imports_only_the_layers_below_it():
    mods = modules(ROOT)
    units = {unit(m) for m in mods}
    named = set().union(*LAYERS)
    assert units <= named, f"units with no layer (add them to LAYERS and docs/architecture.md): {units - named}"
    bad = upward(imports(mods, "vtxo_validate"), LAYERS)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("plant", ["cycle", "lazy cycle", "upward"])
def test_the_checks_catch_what_they_guard(tmp_path, plant):
    pkg = tmp_path / "vtxo_validate"
    (pkg / "orbital").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "orbital" / "__init__.py").write_text("")
    (pkg / "constants.py").write_text("X = 1\n")
    a = "from vtxo_validate.orbital import kepler\n"
    body = {"cycle": "from vtxo_validate.orbital.linear import f\n",
            "lazy cycle": "def g():\n    from vtxo_validate.orbital import linear\n",
            "upward": "from vtxo_validate import api\n"}[plant]
    (pkg / "orbital" / "linear.py").write_text(a + "def f():\n    pass\n")
    (pkg / "orbital" / "kepler.py").write_text(body)
    (pkg / "api.py").write_text("")
    edges = imports(modules(pkg), "vtxo_validate")
    if plant == "upward":
        assert upward(edges, LAYERS) == ["vtxo_validate.orbital.kepler imports vtxo_validate.api "
                                         "(orbital may import only layers below it)"]
    else:
        assert cycles(edges) == [["vtxo_validate.orbital.kepler", "vtxo_validate.orbital.linear"]]
