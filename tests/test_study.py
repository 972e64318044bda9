"""``sdagger study SPEC.yaml`` (runs.study, tools.study): a declared sweep runs every setting
as a compare grid, resumes, and writes its table and figure from the records alone; a bad
spec is one line naming the file and the field, with nothing written."""

from __future__ import annotations

import pytest
import yaml

from conftest import call_main

SPEC = {
    "name": "tiny",
    "algos": ["bc", "dagger"],
    "seeds": 1,
    "overrides": ["experiment=smoke", "loop.iterations=1"],
    "settings": {
        "linear": ["++algo_presets.dagger.beta_schedule=linear"],
        "indicator": {"overrides": ["++algo_presets.dagger.beta_schedule=indicator"],
                      "algos": ["dagger"]},
    },
    "table": "regime",
    "baseline": "linear",
}


def write_spec(tmp_path, spec: dict | str, name: str = "spec.yaml"):
    path = tmp_path / name
    path.write_text(spec if isinstance(spec, str) else yaml.safe_dump(spec, sort_keys=False))
    return path


def test_a_study_runs_each_setting_as_its_grid_resumes_and_writes_its_table(
        tmp_path, monkeypatch, capsys):
    spec, results = write_spec(tmp_path, SPEC), tmp_path / "results"
    code, out, err = call_main(monkeypatch, capsys, "study", str(spec), "--results",
                               str(results), "--workers", "1")
    assert code == 0, err
    folder = results / "tiny"
    runs = {(setting, algo): folder / setting / "smoke" / algo / "seed_0"
            for setting, algo in [("linear", "bc"), ("linear", "dagger"),
                                  ("indicator", "dagger")]}
    assert all((run / "DONE").is_file() for run in runs.values())
    assert not (folder / "indicator" / "smoke" / "bc").exists()  # the setting's own algos
    schedules = {key: yaml.safe_load((run / "config.yaml").read_text())["algo"]
                 .get("beta_schedule") for key, run in runs.items()}
    assert schedules == {("linear", "bc"): None, ("linear", "dagger"): "linear",
                         ("indicator", "dagger"): "indicator"}
    table = (folder / "study.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith(("| linear", "| indicator"))]
    assert [row.split(" | ")[:3] for row in rows] == [
        [f"| {cell}", rule, "1"] for cell in ("linear", "indicator")
        for rule in ("validation", "closed_loop", "last")]
    assert (folder / "study.png").is_file() and (folder / "study.pdf").is_file()
    code, out, err = call_main(monkeypatch, capsys, "study", str(spec), "--results",
                               str(results), "--workers", "1")
    assert code == 0, err
    assert "skipped 3 finished job(s)" in out
    assert (folder / "study.md").read_text() == table


def test_plan_lists_the_jobs_and_writes_nothing(tmp_path, monkeypatch, capsys):
    results = tmp_path / "results"
    code, out, err = call_main(monkeypatch, capsys, "study", str(write_spec(tmp_path, SPEC)),
                               "--results", str(results), "--plan")
    assert code == 0, err
    assert out.splitlines()[0] == f"study tiny: 3 job(s) in {results / 'tiny'}"
    assert "  indicator: dagger x 1 seed(s), 0 of 1 finished" in out
    assert not results.exists()


def _with(**changes) -> dict:
    spec = {**SPEC, **changes}
    return {k: v for k, v in spec.items() if v is not None}


@pytest.mark.parametrize("spec, words", [
    ("[1, 2]", ["the top level must be a mapping"]),
    ("name: a\nname: b\n", ["duplicate key 'name'"]),
    (_with(colour="red"), ["unknown key 'colour'"]),
    (_with(seeds=None), ["missing key 'seeds'"]),
    (_with(seeds=0), ["seeds must be an integer in [1, 1000]"]),
    (_with(seeds=True), ["seeds must be an integer"]),
    (_with(name="../up"), ["name must be a folder name"]),
    (_with(algos=["bc", "bc"]), ["algos lists 'bc' twice"]),
    (_with(algos=["bc", "dagger", "nosuch"]), ["settings.linear", "nosuch"]),
    (_with(overrides=["experiment=smoke", "train.lr=-1"]), ["settings.linear", "train.lr"]),
    (_with(settings={}), ["settings must be a non-empty mapping"]),
    (_with(settings={"a b": []}), ["'a b' is not a folder name"]),
    (_with(settings={"x": {"overrides": [], "seeds": 2}}), ["settings.x", "unknown key 'seeds'"]),
    (_with(settings={"x": ["train.lr"]}), ["settings.x must be a list of key=value"]),
    (_with(table="bars"), ["table must be one of regime, none"]),
    (_with(baseline="indicator"), ["baseline 'indicator' runs no bc"]),
    (_with(baseline="nowhere"), ["baseline must name a setting"]),
])
def test_a_bad_spec_is_one_line_naming_the_file_and_the_field(tmp_path, monkeypatch, capsys,
                                                              spec, words):
    path, results = write_spec(tmp_path, spec), tmp_path / "results"
    code, out, err = call_main(monkeypatch, capsys, "study", str(path), "--results",
                               str(results))
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith(f"sdagger: error: {path}: "), err
    assert all(word in err for word in words), err
    assert "Traceback" not in err and not results.exists()


def test_the_shipped_specs_plan(monkeypatch, capsys, tmp_path):
    """Every spec of studies/ parses and plans under this code (nothing runs)."""
    from pathlib import Path

    specs = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.yaml"))
    assert [p.name for p in specs] == ["beyond_thrifty_v4.yaml", "beyond_v4.yaml",
                                       "budget_design.yaml", "budget_v4.yaml", "regime_v4.yaml",
                                       "smoke.yaml"]
    for spec in specs:
        code, out, err = call_main(monkeypatch, capsys, "study", str(spec), "--results",
                                   str(tmp_path / "r"), "--plan")
        assert code == 0, (spec, err)
