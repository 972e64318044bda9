"""Stage a long study's finished seeds for a commit, while later seeds still run.

    .venv/bin/python scripts/publish_study.py

For each study folder (``STUDIES``) that holds runs, a seed is complete when every algorithm
of the study has finished it (DONE): all eight under the paper protocol, the paper's five
under ``calibrated``. The committed record files (what .gitignore keeps) of complete seeds
are copied into a clean tree beside the README and docs/results.md;
``sdagger report <folder> --doc ...`` runs there (each document of ``DOCUMENTS_OF``), so that the
report and the documents' generated blocks come from exactly the records that will be
committed, not from the runs in progress; the report, the two documents and the records are
then copied back and staged with ``git add``. Nothing is committed: review
``git diff --cached`` and commit. The seeds of one algorithm must have one config less their
seed (``train.threads`` and ``protocol_version`` included): a seed made otherwise is
refused, naming the keys.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIVE = ("bc", "dagger", "safedagger", "selective", "ensembledagger")
EIGHT = (*FIVE, "hgdagger", "lazydagger", "thriftydagger")
STUDIES = {"results/paper": EIGHT, "results/calibrated/paper": FIVE}
"""Study folder (the final study, protocol version 2) -> the algorithms every seed must have
finished. Version 1's records are under results/v1/, committed and not touched here."""
DOCUMENTS_OF = {"results/paper": ("README.md", "docs/results.md"),
                "results/calibrated/paper": ("docs/results.md",)}
"""Study folder -> the documents holding its generated block (the README's headline is the
paper protocol's only)."""
DOCUMENTS = tuple(dict.fromkeys(doc for docs in DOCUMENTS_OF.values() for doc in docs))
"""The documents whose generated blocks the report rewrites."""


def git(*args: str) -> list[str]:
    out = subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True, text=True)
    return out.stdout.splitlines()


def seed_of(path: str, folder: str) -> tuple[str, int] | None:
    """(algo, seed) of a run's file under ``folder``; None for the report and the rest."""
    parts = Path(path).relative_to(folder).parts
    if len(parts) < 3 or not parts[1].startswith("seed_"):
        return None
    return parts[0], int(parts[1].removeprefix("seed_"))


def complete_seeds(folder: str, algos: tuple[str, ...]) -> list[int]:
    seeds = sorted(int(p.name.removeprefix("seed_"))
                   for p in (ROOT / folder / algos[0]).glob("seed_*"))
    return [s for s in seeds
            if all((ROOT / folder / a / f"seed_{s}" / "DONE").is_file() for a in algos)]


def config_mismatches(folder: str, algos: tuple[str, ...], seeds: list[int]) -> list[str]:
    """One line per complete seed whose config.yaml differs from its algorithm's first seed's
    in any key but ``seed``."""
    import yaml

    from sdagger_cli.config.load import config_differences, recorded_config

    lines = []
    for algo in algos:
        paths = [ROOT / folder / algo / f"seed_{s}" / "config.yaml" for s in seeds]
        first, *rest = [recorded_config(yaml.safe_load(p.read_text()) or {}) for p in paths]
        for path, other in zip(paths[1:], rest, strict=True):
            keys = config_differences(first, other, ignore=("seed",))
            if keys:
                lines.append(f"{path.relative_to(ROOT)}: config differs from seed {seeds[0]}'s "
                             f"in {', '.join(keys)}")
    return lines


def main() -> int:
    kept = git("ls-files", "--cached", "--others", "--exclude-standard", "results")
    with tempfile.TemporaryDirectory() as tmp:
        clean = Path(tmp)
        for document in DOCUMENTS:
            (clean / document).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / document, clean / document)
        staged, reported = [], []
        for folder, algos in STUDIES.items():
            if not (ROOT / folder).is_dir():
                print(f"{folder}: not begun")
                continue
            seeds = complete_seeds(folder, algos)
            if not seeds:
                print(f"{folder}: no complete seed yet")
                continue
            print(f"{folder}: complete seeds {seeds}")
            mismatches = config_mismatches(folder, algos, seeds)
            if mismatches:
                print(*mismatches, sep="\n")
                return 1
            for path in kept:
                if not path.startswith(folder + "/"):
                    continue
                run = seed_of(path, folder)
                if run is None or not (ROOT / path).is_file():
                    continue
                algo, seed = run
                if algo in algos and seed in seeds:
                    (clean / path).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(ROOT / path, clean / path)
                    staged.append(path)
            report = subprocess.run(
                [sys.executable, "-m", "sdagger_cli", "report", folder,
                 *(arg for document in DOCUMENTS_OF[folder] for arg in ("--doc", document))],
                cwd=clean, capture_output=True, text=True)
            print(report.stdout.strip(), report.stderr.strip(), sep="\n")
            if report.returncode:
                return report.returncode
            shutil.rmtree(ROOT / folder / "report", ignore_errors=True)
            shutil.copytree(clean / folder / "report", ROOT / folder / "report")
            reported.append(folder)
        if not reported:
            print("nothing to publish")
            return 0
        for document in DOCUMENTS:
            shutil.copy2(clean / document, ROOT / document)
    reports = [f"{folder}/report" for folder in reported]
    git("add", *DOCUMENTS, *staged, *reports)
    git("add", "-u", *reports)  # removed report files
    print(f"staged {len(staged)} record files, the reports and {', '.join(DOCUMENTS)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
