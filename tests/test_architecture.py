"""The package's shape, checked: the folders are the layers, imports only go down (or sideways
within a layer, without a cycle), every import names the module that defines the name, no
module re-exports another's names, and modules and functions stay short.

Layers, lowest first (a module may import from its own layer and the ones below)::

    base         jadsumo/__init__, numeric, units, rundir, threads, interrupts
    scenario     the TOML contract: schema, validation, loading
    truth        IDM+ with gradient, its compiled kernel, fuel, demand, loop measurement
    estimation   the sag CTM, observation model, EKF and open loop, the per-period driver
    control      state prediction, shadow trajectory, the control law, the JAD controller
    sim          the SUMO network and session, the co-simulation clock, the recorder
    analysis     travel metrics, estimation scores, twin comparison, outcome, plots
    experiments  one run, replay, executors, sweeps, the paper set, robustness, bench
    cli          the command line
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "jadsumo"
TESTS = Path(__file__).resolve().parent
LAYERS = ("base", "scenario", "truth", "estimation", "control", "sim", "analysis",
          "experiments", "cli")  # fmt: skip
#: functions allowed beyond MAX_FUNCTION_LINES: compiled kernels fused on purpose (each one's
#: docstring says why)
KERNELS = {"jadsumo.truth.kernel.advance_platoon", "jadsumo.estimation.ekf_kernel.ekf_forecast"}
MAX_MODULE_LINES = 360
MAX_FUNCTION_LINES = 80


def _module(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module(p): p for p in sorted(PKG.rglob("*.py"))}
TREES = {m: ast.parse(p.read_text("utf-8")) for m, p in MODULES.items()}


def _layer(module: str) -> int:
    parts = module.split(".")
    name = parts[1] if len(parts) > 1 and parts[1] in LAYERS else "base"
    return LAYERS.index(name)


def _names(node: ast.stmt) -> list[str]:
    if isinstance(node, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef):
        return [node.name]
    targets: list[ast.expr] = []
    if isinstance(node, ast.Assign):
        targets = list(node.targets)
    elif isinstance(node, ast.AnnAssign):
        targets = [node.target]
    out = []
    for t in targets:
        elts = t.elts if isinstance(t, ast.Tuple) else [t]
        out += [e.id for e in elts if isinstance(e, ast.Name)]
    return out


def _defined(module: str) -> set[str]:
    """Top-level names a module defines itself (not imports), TYPE_CHECKING blocks included."""
    out: set[str] = set()
    for node in TREES[module].body:
        out.update(_names(node))
        if isinstance(node, ast.If):
            for sub in node.body:
                out.update(_names(sub))
    return out


def _imports(tree: ast.Module) -> Iterator[tuple[ast.ImportFrom | ast.Import, str]]:
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] == "jadsumo":
                yield node, node.module
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "jadsumo":
                    yield node, a.name


def _targets(node: ast.ImportFrom | ast.Import, module: str) -> list[str]:
    """The jadsumo modules an import statement depends on."""
    if isinstance(node, ast.Import):
        return [module]
    return [f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module for a in node.names]


def _type_only(tree: ast.Module) -> set[int]:
    """ids of the import statements inside ``if TYPE_CHECKING:`` blocks (never run)."""
    return {
        id(sub)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for sub in node.body
    }


def _graph(runtime_only: bool = False) -> dict[str, set[str]]:
    """module -> the jadsumo modules it imports (at any depth; type-only ones unless
    ``runtime_only``)."""
    out = {}
    for m, tree in TREES.items():
        skip = _type_only(tree) if runtime_only else set()
        out[m] = {t for n, mod in _imports(tree) if id(n) not in skip for t in _targets(n, mod)}
        out[m] -= {m}
    return out


def test_no_import_cycle() -> None:
    graph = _graph(runtime_only=True)
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                cycles.append([*stack[stack.index(n) :], n] if n in stack else [m, n])
            elif n not in state:
                visit(n, [*stack, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_imports_only_go_down_the_layers() -> None:
    bad = [
        f"{m} ({LAYERS[_layer(m)]}) imports {t} ({LAYERS[_layer(t)]})"
        for m, targets in _graph().items()
        for t in targets
        if t in MODULES and _layer(t) > _layer(m)
    ]
    assert not bad, bad


def _through_reexport(tree: ast.Module) -> list[str]:
    bad = []
    for node, module in _imports(tree):
        if not isinstance(node, ast.ImportFrom) or module not in MODULES:
            bad += [] if isinstance(node, ast.Import) else [f"{module}: no such module"]
            continue
        defined = _defined(module)
        for a in node.names:
            if f"{module}.{a.name}" not in MODULES and a.name not in defined:
                bad.append(f"{a.name} from {module} (it only imports it)")
    return bad


def test_every_import_names_the_module_that_defines_the_name() -> None:
    bad = {m: _through_reexport(t) for m, t in TREES.items()}
    bad.update({p.name: _through_reexport(ast.parse(p.read_text("utf-8")))
                for p in TESTS.rglob("*.py")})  # fmt: skip
    assert not {m: b for m, b in bad.items() if b}


def test_no_module_reexports_names_it_does_not_define() -> None:
    bad = {}
    for m, tree in TREES.items():
        for node in tree.body:
            if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
            ):
                listed = {e.value for e in ast.walk(node.value) if isinstance(e, ast.Constant)}
                foreign = sorted(listed - _defined(m))
                if foreign:
                    bad[m] = foreign
    assert not bad, bad


def test_subpackage_inits_are_empty() -> None:
    inits = [p for p in PKG.rglob("__init__.py") if p.parent != PKG]
    assert inits
    assert {str(p.relative_to(PKG)): p.read_text("utf-8").strip() for p in inits} == {
        str(p.relative_to(PKG)): "" for p in inits
    }


def test_every_module_lives_in_a_layer_folder() -> None:
    top = sorted(p.name for p in PKG.glob("*.py"))
    assert top == ["__init__.py", "interrupts.py", "numeric.py", "rundir.py", "threads.py",
                   "units.py"]  # fmt: skip
    folders = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert folders == set(LAYERS) - {"base"}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_and_functions_are_short(module: str) -> None:
    lines = MODULES[module].read_text("utf-8").count("\n")
    assert lines <= MAX_MODULE_LINES, f"{module}: {lines} lines"
    long = [
        f"{n.name}: {n.end_lineno - n.lineno + 1} lines"
        for n in ast.walk(TREES[module])
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno is not None
        and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
        and f"{module}.{n.name}" not in KERNELS
    ]
    assert not long, long


def _root_public(module: str) -> set[str]:
    """The package root's public names (imported on first use, see jadsumo/__init__.py)."""
    import jadsumo

    return set(jadsumo.__all__) if module == "jadsumo" else set()


#: dotted names that are not modules: the plug-ins' entry-point groups (jadsumo.scenario.plugins)
ENTRY_POINT_GROUPS = {"jadsumo.estimators", "jadsumo.controllers"}


def _dangling_references(text: str) -> list[str]:
    bad = []
    refs = set(re.findall(r"\bjadsumo(?:\.[A-Za-z_][A-Za-z0-9_]*)+", text)) - ENTRY_POINT_GROUPS
    for ref in sorted(refs):
        parts = ref.split(".")
        k = max(i for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in MODULES or i == 1)
        module = ".".join(parts[:k])
        if module not in MODULES:
            bad.append(ref)
        elif k < len(parts) and parts[k] not in _defined(module) | {"py"} | _root_public(module):
            if f"{module}.{parts[k]}" not in MODULES:
                bad.append(ref)
    root = PKG.parent
    bad += [p for p in sorted(set(re.findall(r"\bjadsumo/[\w/]+\.py\b", text)))
            if not (root / p).is_file()]  # fmt: skip
    return bad


def test_docs_and_docstrings_name_modules_and_names_that_exist() -> None:
    """Every ``jadsumo.<module>[.<name>]`` in the code, the README and docs/ resolves."""
    root = PKG.parent
    files = [*PKG.rglob("*.py"), *PKG.rglob("*.toml"), root / "README.md", *root.glob("docs/*.md")]
    bad = {
        str(p.relative_to(root)): d
        for p in files
        if (d := _dangling_references(p.read_text("utf-8")))
    }
    assert not bad, bad


def test_the_module_map_names_every_module() -> None:
    """docs/ARCHITECTURE.md has one line per module (a new module must be added there)."""
    text = (PKG.parent / "docs" / "ARCHITECTURE.md").read_text("utf-8")
    missing = [str(p.relative_to(PKG)) for p in sorted(PKG.rglob("*.py"))
               if p.name != "__init__.py" and f"`{p.name}`" not in text]  # fmt: skip
    assert not missing, missing
