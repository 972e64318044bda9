"""The package's layers, enforced: every import of every module (function-local ones too) goes
down the dependency order, never up.

    errors io paths progress outputs environment  <  config  <  labels  <  sim  <  data  <  learning
        <  algorithms  <  runs  <  report  <  tools  <  api  <  cli

and, within that order:
- ``sim/`` never imports torch (the simulator runs without it);
- ``report/`` reads a results tree only through ``runs.records`` and ``runs.rundir`` (plus the
  shared vocabulary, ``sim.track``/``sim.track_file`` to draw the road, and the algorithm
  registry ``sdagger_cli.algorithms`` itself, not its modules, for names and order), never
  torch directly;
- ``runs.records`` (each module of the package) and ``runs.rundir`` never import torch (the
  report imports them);
- only ``config/load.py`` imports Hydra or OmegaConf; only the ``cli`` package imports Typer;
- ``algorithms/base.py`` (the algorithm interface) runs without the rollout engine
  (``algorithms/rollout.py``, ``sim/fleet.py``), which it names for type hints only.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "sdagger_cli"
LAYERS = {
    "errors": 0, "io": 0, "paths": 0, "progress": 0, "outputs": 0, "environment": 0,
    "config": 1, "labels": 2,
    "sim": 3, "data": 4,
    "learning": 5, "algorithms": 6, "runs": 7, "report": 8, "tools": 9, "api": 10, "cli": 11,
    "__main__": 11, "__init__": 0,
}
REPORT_MAY_IMPORT = ("sdagger_cli.runs.records", "sdagger_cli.runs.rundir",
                     "sdagger_cli.labels", "sdagger_cli.io", "sdagger_cli.errors",
                     "sdagger_cli.progress",
                     "sdagger_cli.sim.track", "sdagger_cli.sim.track_file", "sdagger_cli.report")
REPORT_MAY_NAME = ("sdagger_cli.algorithms",)
"""Imported as itself only (the registry's names and order), never a submodule."""


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of its code."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            if node.module == "sdagger_cli":  # from sdagger_cli import x
                found.update(f"sdagger_cli.{alias.name}" for alias in node.names)
    return found


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS[parts[1]] if len(parts) > 1 else 0


MODULES = {module_name(p): imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_module_belongs_to_a_layer():
    unknown = [m for m in MODULES if m != "sdagger_cli" and m.split(".")[1] not in LAYERS]
    assert not unknown, f"modules outside the layers: {unknown}"


def test_imports_go_down_the_layers():
    """Every module at once: the failure lists each module that imports a higher layer."""
    upward = {module: sorted(target for target in targets if target.startswith("sdagger_cli.")
                             and target.split(".")[1] in LAYERS
                             and layer(target) > layer(module))
              for module, targets in MODULES.items()}
    upward = {module: targets for module, targets in upward.items() if targets}
    assert not upward, f"modules importing a higher layer: {upward}"


def _top(target: str) -> str:
    return target.split(".")[0]


def test_the_simulator_never_imports_torch():
    """Statically (no sim module names torch) and at run time (nothing the simulator imports,
    third-party libraries included, pulls torch in)."""
    import subprocess
    import sys

    offenders = {m: sorted(t for t in targets if _top(t) == "torch")
                 for m, targets in MODULES.items() if m.startswith("sdagger_cli.sim")}
    assert not any(offenders.values()), offenders
    code = "import sys, sdagger_cli.sim.fleet; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_report_reads_only_the_run_records():
    for module, targets in MODULES.items():
        if not module.startswith("sdagger_cli.report"):
            continue
        ours = [t for t in targets if t.startswith("sdagger_cli")]
        stray = [t for t in ours if t not in REPORT_MAY_NAME
                 and not any(t == allowed or t.startswith(f"{allowed}.")
                             for allowed in REPORT_MAY_IMPORT)]
        assert not stray, f"{module} imports {stray}"
        assert not any(_top(t) == "torch" for t in targets), module


RECORD_MODULES = sorted(m for m in MODULES if m == "sdagger_cli.runs.rundir"
                        or m == "sdagger_cli.runs.records"
                        or m.startswith("sdagger_cli.runs.records."))


@pytest.mark.parametrize("module", RECORD_MODULES)
def test_the_run_record_needs_no_torch(module):
    assert not any(_top(t) == "torch" for t in MODULES[module])


@pytest.mark.parametrize("library, owner", [("hydra", "sdagger_cli.config.load"),
                                            ("omegaconf", "sdagger_cli.config.load"),
                                            ("typer", "sdagger_cli.cli")])
def test_one_owner_per_framework(library, owner):
    """The owner is a module or a package (the package's modules then share it)."""
    users = sorted(m for m, targets in MODULES.items()
                   if any(_top(t) == library for t in targets))
    assert users and all(m == owner or m.startswith(f"{owner}.") for m in users), users


def test_the_algorithm_interface_holds_no_rollout_engine():
    """The interface (algorithms/base.py, algorithms/types.py) never imports the engine
    (algorithms/rollout.py, sim/fleet.py), not even for type hints, and defines none of it;
    types.py holds no geometry; the engine's callers import it from algorithms.rollout (the
    runner does)."""
    for name in ("base", "types"):
        source = (PACKAGE / "algorithms" / f"{name}.py").read_text()
        assert "TYPE_CHECKING" not in source, name
        targets = MODULES[f"sdagger_cli.algorithms.{name}"]
        assert not targets & {"sdagger_cli.algorithms.rollout", "sdagger_cli.sim.fleet"}, name
        defined = {n.name for n in ast.parse(source).body
                   if isinstance(n, ast.ClassDef | ast.FunctionDef)}
        assert not defined & {"collect", "drive_alone"}, defined
    types = MODULES["sdagger_cli.algorithms.types"]
    assert not any(t.startswith(("sdagger_cli.sim", "math")) for t in types), types
    engine_users = sorted(m for m, targets in MODULES.items()
                          if "sdagger_cli.algorithms.rollout" in targets)
    assert "sdagger_cli.runs.loop" in engine_users


def test_no_import_cycle_within_the_package():
    """No module reaches itself through the package's imports (function-local ones and
    type-checking ones count too: the walker sees every import)."""
    graph = {m: {t for t in targets if t in MODULES} for m, targets in MODULES.items()}
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            raise AssertionError(f"import cycle: {' -> '.join(path[path.index(module):])} "
                                 f"-> {module}")
        if module in done:
            return
        for target in sorted(graph[module]):
            visit(target, [*path, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def test_the_walker_sees_function_local_imports(tmp_path):
    """The rule test itself: an import inside a function counts."""
    source = tmp_path / "x.py"
    source.write_text("def f():\n    from sdagger_cli.cli import main\n    import torch.nn\n")
    assert imports(source) == {"sdagger_cli.cli", "torch.nn"}


MAX_MODULE_LINES = 400
"""The house rule: no module over 400 lines (a longer one is split by responsibility)."""


def test_no_module_is_longer_than_the_rule_allows():
    lengths = {module_name(p): len(p.read_text().splitlines())
               for p in sorted(PACKAGE.rglob("*.py"))}
    too_long = {m: n for m, n in lengths.items()
                if n > MAX_MODULE_LINES}
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines: {too_long}"


LOOP = PACKAGE / "runs" / "loop.py"
MAX_LOOP_PARAMETERS = 5
"""The most parameters (less ``self``) a function of the loop's module takes: what a function
needs beyond that lives on the run (runs.loop.Run)."""
MAX_ALGORITHM_1_LINES = 40
"""Algorithm 1 (Run.aggregate) reads in one screen beside the paper's."""


def _functions(tree: ast.AST):
    return [node for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)]


def test_the_loop_passes_no_positional_plumbing():
    """Every function of runs/loop.py takes at most 5 parameters besides ``self``."""
    too_many = []
    for node in _functions(ast.parse(LOOP.read_text())):
        args = node.args
        names = [a.arg for a in (*args.posonlyargs, *args.args, *args.kwonlyargs)]
        names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
        names = [name for name in names if name not in ("self", "cls")]
        if len(names) > MAX_LOOP_PARAMETERS:
            too_many.append(f"{node.name}({', '.join(names)})")
    assert not too_many, too_many


def test_algorithm_1_is_one_short_method_of_the_run():
    """Run.aggregate is Algorithm 1, at most 40 lines, docstring included."""
    tree = ast.parse(LOOP.read_text())
    run = next(node for node in tree.body if isinstance(node, ast.ClassDef)
               and node.name == "Run")
    aggregate = next(node for node in run.body if isinstance(node, ast.FunctionDef)
                     and node.name == "aggregate")
    assert aggregate.end_lineno - aggregate.lineno + 1 <= MAX_ALGORITHM_1_LINES


def test_the_loop_names_no_algorithm_and_no_variant():
    """runs/loop.py holds no code of one algorithm or one variant: no registered algorithm's
    name, no value of loop.protocol, algo.detector or algo.weakness_on appears in it (they
    live behind the Algorithm hooks)."""
    from sdagger_cli.algorithms import available
    from sdagger_cli.config.schema import PROTOCOLS

    words = set(available()) | set(PROTOCOLS) | {"own_drive", "OwnDrive", "detector_data",
                                                "thrifty", "selective", "ensemble"}
    words -= {"paper"}  # the paper is the whole protocol, and its docstrings cite it
    text = LOOP.read_text()
    found = sorted(word for word in words
                   if any(token == word or token.startswith(word + "_")
                          for token in _tokens(text)))
    assert not found, found


def _tokens(text: str) -> list[str]:
    import re

    return re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text)
