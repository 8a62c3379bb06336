"""The package's imports point one way (docs/architecture.md): a module imports only modules of
its own layer or below, at module level or inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pmoc_rs

LAYERS = [
    {"_core", "errors", "_ipopt", "chain", "grid", "quadrature", "piecewise", "records", "animate", "plotting"},
    {"problem", "problem_file"},
    {"methods"},
    {"options"},
    {"solution", "switching"},
    {"problems"},
    {"solve"},
    {"verify"},
    {"refine"},
    {"api"},
    {"homotopy"},
    {"search"},
    {"tracking"},
    {"paper"},
    {"__init__"},
    {"cli", "__main__"},
]
RANK = {m: i for i, layer in enumerate(LAYERS) for m in layer}


def _imports(path: Path) -> set:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pmoc_rs":
            parts = node.module.split(".")
            if len(parts) > 1:
                out.add(parts[1])
            else:  # from pmoc_rs import x: a submodule, or a name of the package itself
                out.update(a.name if a.name in RANK else "__init__" for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "pmoc_rs":
                    out.add(parts[1] if len(parts) > 1 else "__init__")
    return out


#: Inside the paper package (pmoc_rs/paper): configuration, record, ranking, figures and report,
#: the runner, the package.
PAPER_LAYERS = [{"config"}, {"records"}, {"ranking"}, {"figures", "report"}, {"run"}, {"__init__"}]
PAPER_RANK = {m: i for i, layer in enumerate(PAPER_LAYERS) for m in layer}
ROOT = Path(pmoc_rs.__file__).parent


def _module(path: Path) -> str:
    return path.stem if path.parent == ROOT else path.parent.name


def _paper_imports(path: Path) -> set:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pmoc_rs.paper."):
            out.add(node.module.split(".")[2])
    return out


def test_every_module_has_a_layer():
    names = {_module(p) for p in ROOT.rglob("*.py")}
    assert names <= set(RANK), f"modules without a layer: {sorted(names - set(RANK))}"
    inner = {p.stem for p in (ROOT / "paper").glob("*.py")}
    assert inner == set(PAPER_RANK), sorted(inner ^ set(PAPER_RANK))


def test_imports_never_point_up():
    up = []
    for path in sorted(ROOT.rglob("*.py")):
        me = _module(path)
        for dep in _imports(path) - {me}:
            if RANK[dep] > RANK[me]:
                up.append(f"{path.relative_to(ROOT)} -> {dep}")
        if me == "paper":
            for dep in _paper_imports(path) - {path.stem}:
                if PAPER_RANK[dep] >= PAPER_RANK[path.stem] and path.stem != "__init__":
                    up.append(f"{path.relative_to(ROOT)} -> paper.{dep}")
    assert not up, "imports pointing up the layers: " + ", ".join(up)


def test_no_nlp_value_is_computed_in_python():
    """Every row, Jacobian and Hessian value comes from the Rust NLP: the only Python class with
    NLP callbacks is ``_ipopt._Callbacks``, which forwards each to the core, and nothing under
    ``pmoc_rs`` wraps a core to add rows (the path, hull and soft-goal blocks live in
    ``transcription::nlp::blocks``)."""
    root = Path(pmoc_rs.__file__).parent
    callbacks = {"constraints", "jacobian", "hessian", "gradient", "objective"}
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                names = {f.name for f in node.body if isinstance(f, ast.FunctionDef)}
                if names & callbacks:
                    found.append((path.name, node.name, sorted(names & callbacks)))
    assert found == [("_ipopt.py", "_Callbacks", sorted(callbacks))], found
    # The forwarding: each callback's body calls the core's method of the same name.
    src = (root / "_ipopt.py").read_text()
    cls = next(n for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ClassDef) and n.name == "_Callbacks")
    for f in (f for f in cls.body if isinstance(f, ast.FunctionDef) and f.name in callbacks):
        attrs = {a.attr for a in ast.walk(f) if isinstance(a, ast.Attribute)}
        assert f.name in attrs, f"_Callbacks.{f.name} does not forward to the core's {f.name}"


def test_only_the_figure_modules_import_matplotlib_and_none_sets_a_backend():
    """matplotlib is imported only by ``plotting``, ``animate`` and the paper's ``figures``, and no
    library code changes the global backend (``matplotlib.use``): figures are built on
    ``Figure`` + ``FigureCanvasAgg`` with no pyplot state."""
    allowed = {"plotting.py", "animate.py", "figures.py"}
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text())
        uses = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "use"
                and isinstance(n.value, ast.Name) and n.value.id == "matplotlib"]
        assert not uses, f"{path.name} calls matplotlib.use"
        mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        if "matplotlib" in mods:
            assert path.name in allowed, f"{path.name} imports matplotlib"
