"""scripts/relabel_records.py: a committed record is relabelled to this code's protocol version
only when this code's preset is its config, key for key; any other difference is refused,
naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from conftest import load_script
from sdagger_cli.config.load import config_differences, load_config, recorded_config
from sdagger_cli.config.schema import PROTOCOL_VERSION, RUN_ONLY_KEYS
from sdagger_cli.runs.loop import with_seed

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "results" / "paper" / "dagger" / "seed_1" / "config.yaml"
"""A version-2 record of the ten-seed study (experiment=paper at the time)."""


def relabel_module():
    return load_script("relabel_records")


def test_a_version_2_record_becomes_this_codes_paper_v2_run():
    text, before = relabel_module().relabelled(RECORD, "dagger", 1, "paper_v2")
    tree = yaml.safe_load(text)
    assert before == 2 and tree["protocol_version"] == PROTOCOL_VERSION
    assert tree["experiment"] == "paper_v2"
    today = with_seed(load_config(["experiment=paper_v2"], algo="dagger"), 1)
    assert config_differences(recorded_config(tree), recorded_config(today.to_dict()),
                              ignore=RUN_ONLY_KEYS) == []


def test_any_other_difference_is_refused_naming_the_key(tmp_path):
    tree = yaml.safe_load(RECORD.read_text())
    tree["train"]["lr"] = tree["train"]["lr"] * 2
    changed = tmp_path / "config.yaml"
    changed.write_text(yaml.safe_dump(tree, sort_keys=False))
    with pytest.raises(SystemExit, match="train.lr differs from experiment=paper_v2"):
        relabel_module().relabelled(changed, "dagger", 1, "paper_v2")
    with pytest.raises(SystemExit, match="differs from experiment=paper "):
        relabel_module().relabelled(RECORD, "dagger", 1, "paper")  # protocol 4's preset
