"""Every tensor and module of the learner on its device, read from the source: in
``learning/`` and ``algorithms/`` a ``.numpy()`` reads a tensor that went through ``.cpu()``
(or one the allow-list names as CPU-only, with its reason), and a network built outside a
network's own methods reaches ``.to(device)`` (or a Policy, which moves it) before it
computes. A CUDA run would otherwise fail, or mix devices, only on a GPU."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "src" / "sdagger_cli"
CHECKED = ("learning", "algorithms")

CPU_ONLY_NUMPY = {
    ("learning/members.py", "bootstrap_indices"):
        "torch.randint from a CPU generator: a CPU tensor",
    ("learning/risk.py", "draw"): "torch.randperm/randint from a CPU generator: CPU tensors",
    ("learning/train.py", "_batches"): "torch.randperm from a CPU generator: a CPU tensor",
    ("learning/train.py", "_train_class_head"):
        "classes made by torch.from_numpy: a CPU tensor, moved per batch",
}
"""(module, function) -> why its ``.numpy()`` reads a tensor that is always on the CPU."""

MOVES_A_MODULE = ("Policy",)
"""Calls that take a network and move it to their device (learning.policy.Policy)."""


def _sources(folders=CHECKED):
    for folder in folders:
        for path in sorted((PACKAGE / folder).rglob("*.py")):
            yield path.relative_to(PACKAGE).as_posix(), ast.parse(path.read_text())


def _with_parents(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            child.parent = node
    return tree


def _enclosing(node: ast.AST, kinds) -> ast.AST | None:
    node = getattr(node, "parent", None)
    while node is not None and not isinstance(node, kinds):
        node = getattr(node, "parent", None)
    return node


def _function_name(node: ast.AST) -> str:
    function = _enclosing(node, (ast.FunctionDef, ast.AsyncFunctionDef))
    return function.name if function else "<module>"


def _called_methods(expr: ast.AST) -> list[str]:
    """The method names of a call chain ``a.b().c().d`` from its receiver outwards."""
    names = []
    while isinstance(expr, (ast.Call, ast.Attribute, ast.Subscript)):
        if isinstance(expr, ast.Call):
            if isinstance(expr.func, ast.Attribute):
                names.append(expr.func.attr)
            expr = expr.func.value if isinstance(expr.func, ast.Attribute) else expr.func
        else:
            expr = expr.value
    return names


def numpy_without_cpu(sources) -> list[tuple[str, str, int]]:
    """(module, function, line) of every ``.numpy()`` whose receiver never calls ``.cpu()``."""
    found = []
    for name, tree in sources:
        _with_parents(tree)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "numpy" and not node.args
                    and "cpu" not in _called_methods(node.func.value)):
                found.append((name, _function_name(node), node.lineno))
    return found


def _module_classes(sources) -> set[str]:
    """Classes of the checked packages that subclass nn.Module, and the functions annotated as
    returning one (builders: their callers move what they return)."""
    classes, builders = {"Module"}, []
    for _, tree in sources:
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and any(
                    isinstance(b, ast.Attribute) and b.attr == "Module" for b in node.bases):
                classes.add(node.name)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns:
                builders.append((node.name, ast.unparse(node.returns)))
    return classes | {name for name, returns in builders if returns in classes}


def _callee(call: ast.Call) -> str:
    func = call.func
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def _moves_to_device(call: ast.Call) -> bool:
    """``x.to(device)`` (a device, not only a memory format or dtype keyword) or a Policy."""
    if _callee(call) in MOVES_A_MODULE:
        return True
    return (isinstance(call.func, ast.Attribute) and call.func.attr == "to"
            and (bool(call.args) or any(k.arg == "device" for k in call.keywords)))


def _under_meta_device(node: ast.AST) -> bool:
    """Inside ``with torch.device("meta")``: built to read shapes, never computed with."""
    with_node = _enclosing(node, (ast.With,))
    while with_node is not None:
        if any("meta" in ast.unparse(item.context_expr) for item in with_node.items):
            return True
        with_node = _enclosing(with_node, (ast.With,))
    return False


def _reaches_device(node: ast.AST, function: ast.AST, builder: bool) -> bool:
    """Whether the network made at ``node`` is built on a device (a ``device=`` argument) or
    flows into a move to one within ``function``: through the calls and attributes it is an
    argument or receiver of, then through the name it is assigned to; a builder may hand it
    back (``return``)."""
    if isinstance(node, ast.Call) and any(k.arg == "device" for k in node.keywords):
        return True
    expr = node
    while isinstance(expr.parent, (ast.Call, ast.Attribute, ast.keyword, ast.Starred)):
        expr = expr.parent
        if isinstance(expr, ast.Call) and _moves_to_device(expr):
            return True
    statement, target = expr.parent, None
    if isinstance(statement, ast.Return):
        return builder
    if isinstance(statement, ast.Assign) and len(statement.targets) == 1:
        target = statement.targets[0]
    elif (isinstance(statement, ast.Tuple) and isinstance(statement.parent, ast.Assign)
          and isinstance(statement.parent.targets[0], ast.Tuple)):  # a, b = x, Net()
        target = statement.parent.targets[0].elts[statement.elts.index(expr)]
        statement = statement.parent
    if not isinstance(target, ast.Name):
        return False
    name = target.id
    for use in ast.walk(function):
        if isinstance(use, ast.Name) and use.id == name and isinstance(use.ctx, ast.Load):
            if use.lineno > statement.lineno and _reaches_device(use, function, builder):
                return True
    return False


def modules_off_device(sources) -> list[tuple[str, str, int]]:
    """(module, function, line) of every network built, outside a network's own methods and
    the meta device, that never reaches ``.to(device)``."""
    sources = list(sources)
    classes = _module_classes(sources)
    found = []
    for name, tree in sources:
        _with_parents(tree)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Call) and _callee(node) in classes):
                continue
            function = _enclosing(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            owner = _enclosing(node, (ast.ClassDef,))
            if function is None or _under_meta_device(node) or (
                    owner is not None and owner.name in classes):
                continue
            builder = function.returns is not None and ast.unparse(function.returns) in classes
            if not _reaches_device(node, function, builder):
                found.append((name, function.name, node.lineno))
    return found


def test_every_numpy_read_is_of_a_cpu_tensor():
    found = numpy_without_cpu(_sources())
    unexplained = [f for f in found if f[:2] not in CPU_ONLY_NUMPY]
    assert unexplained == []
    assert {f[:2] for f in found} == set(CPU_ONLY_NUMPY)  # no stale allow-list entry


def test_every_network_built_reaches_its_device():
    assert modules_off_device(_sources()) == []


RISK_BEFORE = '''
class TwinQ(nn.Module):
    def __init__(self, width):
        super().__init__()
        self.weights = nn.ParameterList()

class RiskCritic:
    def __call__(self, frames, speeds, actions):
        return self.values(self.inputs(self.features(frames, speeds), actions)).double().numpy()

def fit_risk_critic(learner, drives, params, episode_steps, generator):
    critic = RiskCritic(policy, None)
    x = critic.inputs(critic.features(frames, speeds), actions)
    net = TwinQ(x.shape[1], params.risk_hidden, generator, 2 if bellman else 1)
    critic.net = net.eval()
    target = copy.deepcopy(net)
    q = net(x[idx])
'''
"""learning/risk.py's critic as it was before it moved TwinQ and its values off the device."""


@pytest.mark.parametrize("check", [numpy_without_cpu, modules_off_device])
def test_the_checks_catch_the_unmoved_risk_critic(check):
    found = check([("learning/risk.py", ast.parse(RISK_BEFORE))])
    assert [f[:2] for f in found] == [
        ("learning/risk.py", "__call__" if check is numpy_without_cpu else "fit_risk_critic")]
