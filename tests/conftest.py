"""Shared test set-up: keep torch (imported by later parts of the package) on one thread and
on the CPU, the smoke grid that several modules read, and the xdist groups that keep each
module-scoped fixture's tests on one worker (`make test` runs `pytest -n auto --dist
loadgroup`)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from filelock import FileLock

VISIBLE_GPUS = os.environ.get("CUDA_VISIBLE_DEVICES")
"""The GPUs of the machine as the suite found them: only the cuda-marked tests use them, in
child processes (tests/test_cuda_smoke.py)."""
os.environ["CUDA_VISIBLE_DEVICES"] = ""  # auto is the CPU here: the fixtures are CPU numbers

try:
    import torch
except ImportError:  # the simulator layer does not need torch
    pass
else:
    torch.set_num_threads(1)

HANG_GUARD_S = 3600
"""A subprocess's limit, only so that a hang cannot stall the suite: far beyond what any step
takes on a loaded machine. The suite asserts no wall-clock time (`sdagger bench` measures)."""

BUILT_ONCE = ("smoke_grid",)
"""Session fixtures built once for all xdist workers (under a file lock), so their tests need
no group and spread over the workers."""


def build_smoke_grid(base: Path) -> dict:
    """`sdagger compare experiment=smoke` (every registered algorithm, seed 0, two local
    workers), then `sdagger report`, through the real CLI, into ``base``."""
    def run(*args: str) -> dict:
        done = subprocess.run([sys.executable, "-m", "sdagger_cli", *args],
                              capture_output=True, text=True, timeout=HANG_GUARD_S)
        return {"args": done.args, "returncode": done.returncode, "stdout": done.stdout,
                "stderr": done.stderr}

    compared = run("compare", "--results", str(base), "experiment=smoke")
    reported = run("report", str(base / "smoke"))
    return {"compare": compared, "report": reported}


@pytest.fixture(scope="session")
def smoke_grid(tmp_path_factory) -> dict:
    """The one smoke grid the experiment and CLI tests share (build_smoke_grid). Under xdist
    the first worker to ask builds it in the run's shared temporary folder and the others
    wait for it and read it. Tests read it; one that changes a run copies it first."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        base = tmp_path_factory.mktemp("cli")
        record = build_smoke_grid(base)
    else:  # the run's folder above every worker's own basetemp
        shared = tmp_path_factory.getbasetemp().parent
        base, recorded = shared / "smoke_grid", shared / "smoke_grid.json"
        # no timeout: however long the builder takes under load, the others wait for it; the
        # lock is an flock, so a builder that dies releases it and the next one builds anew
        with FileLock(shared / "smoke_grid.lock"):
            if not recorded.is_file():
                shutil.rmtree(base, ignore_errors=True)  # what a builder that died left
                base.mkdir()
                recorded.write_text(json.dumps(build_smoke_grid(base)))
        record = json.loads(recorded.read_text())
    processes = {step: subprocess.CompletedProcess(**record[step]) for step in ("compare",
                                                                                "report")}
    return {"base": base, "results": base / "smoke", **processes}


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The xdist group of a test that reads a fixture built once for many tests: the first of
    its module- or session-scoped fixtures defined here or in a test module (not BUILT_ONCE),
    by name; None lets the test go to any worker. A group runs on one worker, so its fixture
    is built once, as in a serial run."""
    definitions = getattr(item, "_fixtureinfo", None)
    if definitions is None:
        return None
    shared = sorted(name for name, defs in definitions.name2fixturedefs.items()
                    if defs and defs[-1].scope != "function" and name not in BUILT_ONCE
                    and defs[-1].func.__module__.split(".")[-1].startswith(("test_", "conftest")))
    if not shared:
        return None
    return f"{item.module.__name__}:{shared[0]}"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        group = shared_fixture_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


def call_main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """The CLI's entry point in this process (cheap: no interpreter start): (code, out, err)."""
    from sdagger_cli.cli import main

    monkeypatch.setattr(sys, "argv", ["sdagger", *args])
    with pytest.raises(SystemExit) as exited:
        main()
    out, err = capsys.readouterr()
    return exited.value.code or 0, out, err


def load_script(name: str):
    """scripts/<name>.py as a module (the scripts are no package), for their tests."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
