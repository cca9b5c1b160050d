"""Compiled code (jadsumo/numeric.py): the cache is stamped by every compiled source, so an
edited model coefficient is never run from stale machine code."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jadsumo
from jadsumo.numeric import COMPILED_SOURCES

PACKAGE = Path(jadsumo.__file__).resolve().parent
#: modules a compiled module imports whose names compiled code never reads: the scenario's
#: dataclasses reach the kernels only as run-time arguments (kernel_driver, loop positions)
RUNTIME_ONLY = {"scenario/schema.py"}


def _module_file(module: str) -> str:
    rel = module.removeprefix("jadsumo.").replace(".", "/")
    return f"{rel}/__init__.py" if (PACKAGE / rel).is_dir() else f"{rel}.py"


def test_the_compiled_sources_are_every_compiled_module_and_what_it_imports() -> None:
    compiled = set()
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text("utf-8"))
        decorators = [
            d.func if isinstance(d, ast.Call) else d
            for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef)
            for d in node.decorator_list
        ]
        if any(isinstance(d, ast.Name | ast.Attribute) and "njit" in ast.unparse(d)
               for d in decorators):  # fmt: skip
            compiled.add(path.relative_to(PACKAGE).as_posix())
    assert compiled, "no compiled function found"
    assert compiled <= set(COMPILED_SOURCES), compiled - set(COMPILED_SOURCES)
    for rel in compiled:
        tree = ast.parse((PACKAGE / rel).read_text("utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jadsumo"):
                dep = _module_file(node.module or "")
                assert dep in COMPILED_SOURCES or dep in RUNTIME_ONLY, (rel, dep)
    assert all((PACKAGE / name).is_file() for name in COMPILED_SOURCES)


_SCRIPT = """
import json, sys
import numpy as np
from jadsumo.scenario.schema import Driver
from jadsumo.truth.fuel import vt_micro_rate
from jadsumo.truth.kernel import advance_platoon, kernel_driver
pos, v, gc = np.array([100.0]), np.array([20.0]), np.zeros(1)
v_new, accel, idx, fuel = np.zeros(1), np.zeros(1), np.zeros(1, np.intp), np.zeros(1)
advance_platoon(pos, v, gc, np.array([0.0, 1e4]), np.zeros(2), kernel_driver(Driver()), 0.1,
                0, -1, np.nan, v_new, accel, idx, fuel)
stats = advance_platoon.stats
print(json.dumps({"kernel_ml": fuel[0], "numpy_ml": float(vt_micro_rate(20.0, accel[0])) * 100,
                  "accel": accel[0], "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def _run(root: Path, cache: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                         text=True, check=True, cwd=root)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_an_edited_fuel_coefficient_recompiles_the_kernel_that_calls_it(tmp_path: Path) -> None:
    """A copy of the package: the kernel compiled and cached, loaded from the cache, then the
    fuel model's intercept edited in ``fuel.py`` (not in ``kernel.py``, whose own file numba
    would watch): the next process recompiles and its kernel's fuel is the edited model's."""
    root = tmp_path / "src"
    shutil.copytree(PACKAGE, root / "jadsumo", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first = _run(root, cache)
    assert first["accel"] > 0 and first["misses"] == 1 and first["hits"] == 0
    again = _run(root, cache)
    assert again["hits"] == 1 and again["misses"] == 0  # cached machine code is used
    assert again["kernel_ml"] == first["kernel_ml"]
    fuel = root / "jadsumo" / "truth" / "fuel.py"
    text = fuel.read_text("utf-8")
    assert text.count("[-7.73452, 0.22946,") == 1  # L's intercept (a >= 0)
    fuel.write_text(text.replace("[-7.73452, 0.22946,", "[-6.73452, 0.22946,"), "utf-8")
    edited = _run(root, cache)
    assert edited["misses"] == 1 and edited["hits"] == 0  # recompiled, not loaded
    assert abs(edited["kernel_ml"] / edited["numpy_ml"] - 1) < 1e-12  # the edited model
    assert abs(edited["kernel_ml"] / first["kernel_ml"] - 2.718281828459045) < 1e-9  # e^(+1)
