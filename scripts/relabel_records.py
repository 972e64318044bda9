"""Copy committed runs into another study folder under this code's protocol version, when this
code computes exactly what they hold.

    .venv/bin/python scripts/relabel_records.py SRC DST --preset paper_v2 \
        --algos ensembledagger thriftydagger dagger bc --seeds 0 1 2

``experiment=paper_v2`` computes what protocol 2 computed (docs/CHANGELOG.md, versions 3 and
4: a smoke run at both commits, key for key), but its runs record this code's version, and
the report never mixes versions in one folder. So a new run under ``paper_v2`` (the ensemble
controls BC x5 and DAgger x5) can sit beside version 2's records of the other
algorithms only when those are relabelled. For each run ``SRC/<algo>/seed_<N>/`` this checks
that its config.yaml, read as the report reads it (config.load.recorded_config), equals key
for key what ``sdagger run --algo <algo> --seed N experiment=PRESET`` resolves to with this
code, but for ``protocol_version``, ``experiment`` (the preset's name) and the settings that
change no metric (``RUN_ONLY_KEYS``). Then it copies the run's files that git tracks into
``DST/<algo>/seed_<N>/``, with ``protocol_version`` and ``experiment`` rewritten in
config.yaml and one line added to log.txt saying so. A run that differs in any other key is
refused with the key named, before anything is written; a destination that exists is never
overwritten.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from datetime import UTC, datetime
from pathlib import Path

import yaml

from sdagger_cli.config.load import config_differences, load_config, recorded_config
from sdagger_cli.config.schema import PROTOCOL_VERSION, RUN_ONLY_KEYS
from sdagger_cli.io import atomic_write_text
from sdagger_cli.runs.loop import with_seed
from sdagger_cli.runs.rundir import LOG_STAMP, RunDir

ROOT = Path(__file__).resolve().parents[1]


def relabelled(config_yaml: Path, algo: str, seed: int, preset: str) -> tuple[str, int]:
    """(config.yaml's text under this code's version and ``preset``'s name, the version it
    had); SystemExit naming the file and the first differing key when the run is not that
    preset's."""
    tree = yaml.safe_load(config_yaml.read_text())
    expected = with_seed(load_config([f"experiment={preset}"], algo=algo), seed)
    differ = config_differences(recorded_config(tree), recorded_config(expected.to_dict()),
                                ignore=(*RUN_ONLY_KEYS, "protocol_version", "experiment"))
    if differ:
        raise SystemExit(f"{config_yaml}: {differ[0]} differs from experiment={preset} at "
                         f"protocol {PROTOCOL_VERSION}; nothing copied")
    before = tree.get("protocol_version", 1)
    tree["protocol_version"] = PROTOCOL_VERSION
    tree["experiment"] = preset
    return yaml.safe_dump(tree, sort_keys=False), before


def tracked(run: RunDir) -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "-z", str(run.path)], cwd=ROOT, check=True,
                            capture_output=True, text=True).stdout.split("\0")
    return [ROOT / path for path in listed if path]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("src", type=Path)
    parser.add_argument("dst", type=Path)
    parser.add_argument("--preset", required=True)
    parser.add_argument("--algos", nargs="+", required=True)
    parser.add_argument("--seeds", nargs="+", type=int, required=True)
    args = parser.parse_args(argv)
    pending = []
    for algo in args.algos:
        for seed in args.seeds:
            run, target = RunDir.of(args.src, algo, seed), RunDir.of(args.dst, algo, seed)
            if target.path.exists():
                raise SystemExit(f"{target.path} exists; nothing copied")
            text, before = relabelled(run.config, algo, seed, args.preset)
            files = tracked(run)
            if run.config.resolve() not in [f.resolve() for f in files]:
                raise SystemExit(f"{run.path}: git tracks no config.yaml there; nothing copied")
            pending.append((run, target, text, before, files))
    stamp = datetime.now(UTC).strftime(LOG_STAMP)
    for run, target, text, before, files in pending:
        for path in files:
            destination = target.path / path.resolve().relative_to(run.path.resolve())
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, destination)
        atomic_write_text(target.config, text)
        with target.log.open("a") as log:
            log.write(f"{stamp} relabelled from {run.path} (protocol_version {before}) to "
                      f"{PROTOCOL_VERSION}, experiment={args.preset}, by "
                      "scripts/relabel_records.py: this code's preset is this run's config\n")
        print(f"{target.path}: copied ({len(files)} files), protocol_version {before} -> "
              f"{PROTOCOL_VERSION}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
