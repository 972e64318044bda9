"""The Python API: `import sdagger_cli` stays light, every public name resolves, and the
README's example runs as written (on the smoke preset, shortened, in a fresh folder)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import sdagger_cli
from sdagger_cli import api

ROOT = Path(__file__).resolve().parents[1]
MARKER = "<!-- api example: tests/test_api.py runs the next code block -->"
EXAMPLE_OVERRIDES = 'overrides = ["experiment=smoke"]'
TINY = ('overrides = ["experiment=smoke", "loop.iterations=1", "loop.stress_tracks=[]", '
        '"eval.samples=40"]')


def readme_example() -> str:
    """The first ```python block after the marker line of README.md."""
    text = (ROOT / "README.md").read_text()
    after = text[text.index(MARKER):]
    start = after.index("```python\n") + len("```python\n")
    return after[start:after.index("```\n", start)]


def test_import_is_light_and_the_api_is_reexported():
    code = ("import sys, sdagger_cli; "
            "assert not {'torch', 'hydra', 'omegaconf'} & set(sys.modules), sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert sorted(sdagger_cli._API) == sorted(api.__all__)
    for name in api.__all__:
        assert getattr(sdagger_cli, name) is getattr(api, name)
        assert getattr(api, name).__doc__, name


def test_the_readme_api_example_runs(tmp_path, monkeypatch, capsys):
    code = readme_example()
    assert code.count(EXAMPLE_OVERRIDES) == 1
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    exec(compile(code.replace(EXAMPLE_OVERRIDES, TINY), "README.md", "exec"), namespace)
    summary, report = namespace["summary"], namespace["report"]
    assert summary["algo"] == "dagger" and set(summary["test_mean_l2"]) == {"test1"}
    run = tmp_path / "results" / "smoke"
    assert sorted(p.name for p in run.iterdir() if not p.name.startswith("_")) == [
        "bc", "dagger", "report"]
    assert all((run / algo / "seed_0" / "DONE").is_file() for algo in ("bc", "dagger"))
    assert report.complete and report.report_dir.resolve() == (run / "report").resolve()
    assert report.runs == {"dagger": [0], "bc": [0]}
    assert str(report.report_dir) in capsys.readouterr().out


def test_overrides_beside_a_loaded_config_are_refused_in_one_line(tmp_path):
    import pytest

    from sdagger_cli.errors import UserInputError

    config = api.load_config(["experiment=smoke"], algo="dagger")
    with pytest.raises(UserInputError, match="overrides or config, not both") as error:
        api.run_experiment("dagger", 0, ["loop.iterations=1"], results=tmp_path, config=config)
    assert "\n" not in str(error.value) and not any(tmp_path.iterdir())
