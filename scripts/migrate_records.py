"""Correct the committed records' config.yaml to what ran, idempotently.

    .venv/bin/python scripts/migrate_records.py [--check]

Before that correction every run recorded ``seed: 0`` (``Config.seed`` was never set from the run's
seed) and ``train.threads: null`` (torch's default for ``run``, cpus / workers for a
``compare`` job). The committed records were all made by ``compare --workers 2`` on a 2-core
machine, so they ran at 1 thread. In every git-tracked ``seed_<N>/config.yaml`` of the
MIGRATED studies this rewrites only:

- ``seed``: N, the seed of its folder;
- ``train.threads``: null becomes 1 (a number stays);
- ``protocol_version``: added as 1 (the top level's last key, where a run writes it).

Every other key and byte of the file is kept (the script refuses a file that yaml would not
write back byte for byte), and each file is written atomically (sdagger_cli.io). A file already
migrated is left alone, so a second run changes nothing. Untracked runs are never touched: what
thread count they ran at is not known. ``--check`` writes nothing and exits 1 if a file would
change.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from sdagger_cli.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RECORDED_THREADS = 1
"""What the committed records ran at: compare's cpus // workers = 2 // 2."""


MIGRATED = ("results/v1/paper", "results/v1/calibrated")
"""The study folders whose version-1 records this migration corrected (then at
``results/paper`` and ``results/calibrated``; moved under ``results/v1/`` since, see
:func:`path_at_migration`); later records (the regime study, the gate checks, the version-2
study) were written with the fields it adds."""


def path_at_migration(path: str) -> str:
    """Where a record of MIGRATED (a path from the project root) was when it was migrated."""
    return path.replace("results/v1/", "results/", 1)


def record_configs(root: Path = ROOT) -> list[Path]:
    """The git-tracked config.yaml of every run of the MIGRATED studies
    (``<study>/**/seed_<N>/config.yaml``)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--", *MIGRATED], cwd=root, check=True,
                            capture_output=True, text=True).stdout.split("\0")
    return sorted(root / path for path in listed
                  if path.endswith("/config.yaml") and Path(path).parent.name.startswith("seed_"))


def dump(tree: dict) -> str:
    """config.yaml's text, as runs write it (config.load.save_config)."""
    return yaml.safe_dump(tree, sort_keys=False)


def migrated(path: Path) -> str:
    """The corrected text of one run's config.yaml."""
    text = path.read_text()
    tree = yaml.safe_load(text)
    if not isinstance(tree, dict) or not isinstance(tree.get("train"), dict):
        raise SystemExit(f"{path}: not a run's config.yaml")
    if dump(tree) != text:
        raise SystemExit(f"{path}: yaml would not write it back byte for byte; not touched")
    tree["seed"] = int(path.parent.name.removeprefix("seed_"))
    if tree["train"].get("threads") is None:
        tree["train"]["threads"] = RECORDED_THREADS
    tree.setdefault("protocol_version", 1)
    return dump(tree)


def migrate(root: Path = ROOT, write: bool = True) -> list[Path]:
    """Migrate every committed record under ``root``; returns the files that changed (or, with
    ``write=False``, would change)."""
    changed = []
    for path in record_configs(root):
        text = migrated(path)
        if text != path.read_text():
            changed.append(path)
            if write:
                atomic_write_text(path, text)
    return changed


def main(argv: list[str]) -> int:
    check = "--check" in argv
    changed = migrate(write=not check)
    verb = "would change" if check else "changed"
    print(f"{len(record_configs())} records' config.yaml, {len(changed)} {verb}")
    for path in changed:
        print(f"  {path.relative_to(ROOT)}")
    return 1 if check and changed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
