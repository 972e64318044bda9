"""Relabel protocol-3 runs made with ``loop.warm_start=false`` as protocol 4, which they are.

    .venv/bin/python scripts/relabel_v4.py STUDY [--check]

Protocol 4's ``experiment=paper`` is protocol 3's ``experiment=paper loop.warm_start=false``
(docs/CHANGELOG.md, version 4): the code that computes a run did not change, only the preset's
default did. So a run made by protocol 3's code with that override is a protocol-4 run, and
rerunning it would spend half an hour to write the same numbers. For every run
``STUDY/<algo>/seed_<N>/`` this checks that its config.yaml, read as the report reads it
(config.load.recorded_config), equals key for key what ``sdagger run --algo <algo> --seed N
experiment=paper`` resolves to with this code, but for ``protocol_version`` 3 (and the
settings that change no metric, ``RUN_ONLY_KEYS``); then it writes ``protocol_version: 4``
(atomically, every other byte kept) and adds one line to log.txt saying so. A run whose
config differs in any other key, or records another version, is refused with the key named,
and nothing is written. A run already at version 4 is left alone, so a second run changes
nothing. ``--check`` writes nothing and exits 1 if a file would change.

The checkpoints (``iter_*/policy_*.pt``) keep the config they were written with; nothing reads
the version from them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from sdagger_cli.config.load import config_differences, load_config, recorded_config
from sdagger_cli.config.schema import PROTOCOL_VERSION, RUN_ONLY_KEYS
from sdagger_cli.io import atomic_write_text
from sdagger_cli.runs.loop import with_seed
from sdagger_cli.runs.rundir import find_runs

FROM_VERSION, TO_VERSION = 3, 4
PRESET = ["experiment=paper"]
"""What the relabelled runs must equal under this code: the paper preset, nothing else."""


def relabelled(config_yaml: Path, algo: str, seed: int) -> str | None:
    """config.yaml's text at version 4, or None when it is already there; SystemExit naming
    the file and the first differing key when the run is not protocol 4's preset."""
    text = config_yaml.read_text()
    tree = yaml.safe_load(text)
    if yaml.safe_dump(tree, sort_keys=False) != text:
        raise SystemExit(f"{config_yaml}: yaml would not write it back byte for byte")
    version = tree.get("protocol_version", 1)
    if version == TO_VERSION:
        return None
    if version != FROM_VERSION:
        raise SystemExit(f"{config_yaml}: protocol_version is {version}, not {FROM_VERSION}")
    expected = with_seed(load_config(PRESET, algo=algo), seed)
    differ = config_differences(recorded_config(tree), recorded_config(expected.to_dict()),
                                ignore=(*RUN_ONLY_KEYS, "protocol_version"))
    if differ:
        raise SystemExit(f"{config_yaml}: {differ[0]} differs from experiment=paper at "
                         f"protocol {TO_VERSION}; not relabelled")
    tree["protocol_version"] = TO_VERSION
    return yaml.safe_dump(tree, sort_keys=False)


def relabel(study: Path, write: bool = True) -> list[Path]:
    """Check every run of ``study`` first, then relabel them; returns the config.yaml files
    that changed (or, with ``write=False``, would change)."""
    if PROTOCOL_VERSION != TO_VERSION:
        raise SystemExit(f"this code makes protocol {PROTOCOL_VERSION}, not {TO_VERSION}")
    pending = []
    for run in find_runs(study):
        text = relabelled(run.config, run.algo, run.seed)
        if text is not None:
            pending.append((run, text))
    for run, text in pending if write else ():
        atomic_write_text(run.config, text)
        with run.log.open("a") as log:
            log.write(f"relabelled protocol_version {FROM_VERSION} -> {TO_VERSION} by "
                      "scripts/relabel_v4.py: version 4's experiment=paper is this run's "
                      "config (docs/CHANGELOG.md)\n")
    return [run.config for run, _ in pending]


def main(argv: list[str]) -> int:
    args = [a for a in argv if a != "--check"]
    if len(args) != 1:
        raise SystemExit(__doc__.split("\n\n")[1])
    changed = relabel(Path(args[0]), write="--check" not in argv)
    verb = "would change" if "--check" in argv else "changed"
    print(f"{len(changed)} config.yaml {verb}")
    return 1 if "--check" in argv and changed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
