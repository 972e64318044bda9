"""Shared test set-up: keep torch (imported by later parts of the package) on one thread, the
smoke grid that several modules read, and the groups that keep each shared fixture on one
pytest-xdist worker (`make test` runs `pytest -n auto --dist loadgroup`)."""

import subprocess
import sys
import time

import pytest

try:
    import torch
except ImportError:  # the simulator layer does not need torch
    pass
else:
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def smoke_grid(tmp_path_factory) -> dict:
    """The one smoke grid the experiment and CLI tests share: `sdagger compare
    experiment=smoke` (every registered algorithm, seed 0, two local workers), then `sdagger
    report`, through the real CLI and timed. Tests read it; one that changes a run copies it
    first."""
    base = tmp_path_factory.mktemp("cli")

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "sdagger_cli", *args],
                              capture_output=True, text=True, timeout=300)

    began = time.perf_counter()
    compared = run("compare", "--results", str(base), "experiment=smoke")
    reported = run("report", str(base / "smoke"))
    return {"base": base, "results": base / "smoke", "compare": compared, "report": reported,
            "elapsed": time.perf_counter() - began}


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The xdist group of a test that reads a fixture built once for many tests: the session
    fixture's name, or else the module of a module-scoped one; None lets the test go to any
    worker. A group runs on one worker, so its fixture is built once, as in a serial run."""
    definitions = getattr(item, "_fixtureinfo", None)
    if definitions is None:
        return None
    scopes = {name: defs[-1].scope for name, defs in definitions.name2fixturedefs.items()
              if defs and defs[-1].func.__module__.split(".")[-1].startswith(("test_", "conftest"))}
    for name in sorted(scopes):
        if scopes[name] == "session":
            return name
    if any(scope in ("module", "class", "package") for scope in scopes.values()):
        return item.module.__name__
    return None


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
