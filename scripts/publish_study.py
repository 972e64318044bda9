"""Stage a long study's finished seeds for a commit, while later seeds still run.

    .venv/bin/python scripts/publish_study.py

For each study folder (``STUDIES``), a seed is complete when every algorithm of the study
has finished it (DONE). The committed record files (what .gitignore keeps) of complete
seeds, and of the extra algorithms' seed 0, are copied into a clean tree beside the README;
``sdagger report <folder> --readme README.md`` runs there, so that the report and the
README's blocks come from exactly the records that will be committed, not from the runs in
progress; the report, the README and the records are then copied back and staged with
``git add``. Nothing is committed: review ``git diff --cached`` and commit. The seeds of one
algorithm must have one config less their seed (``train.threads`` and ``protocol_version``
included): a seed made otherwise is refused, naming the keys.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIVE = ("bc", "dagger", "safedagger", "selective", "ensembledagger")
EXTRA = ("hgdagger", "lazydagger", "thriftydagger")
STUDIES = {"results/paper": FIVE, "results/calibrated/paper": FIVE}
"""Study folder -> the algorithms every seed must have finished."""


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
        shutil.copy2(ROOT / "README.md", clean / "README.md")
        staged = []
        for folder, algos in STUDIES.items():
            seeds = complete_seeds(folder, algos)
            print(f"{folder}: complete seeds {seeds}")
            mismatches = config_mismatches(folder, algos, seeds) if seeds else []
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
                if (algo in algos and seed in seeds) or (algo in EXTRA and seed == 0):
                    (clean / path).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(ROOT / path, clean / path)
                    staged.append(path)
            report = subprocess.run(
                [sys.executable, "-m", "sdagger_cli", "report", folder, "--readme", "README.md"],
                cwd=clean, capture_output=True, text=True)
            print(report.stdout.strip(), report.stderr.strip(), sep="\n")
            if report.returncode:
                return report.returncode
            shutil.rmtree(ROOT / folder / "report", ignore_errors=True)
            shutil.copytree(clean / folder / "report", ROOT / folder / "report")
        shutil.copy2(clean / "README.md", ROOT / "README.md")
    git("add", "README.md", *staged, *(f"{folder}/report" for folder in STUDIES))
    git("add", "-u", *(f"{folder}/report" for folder in STUDIES))  # removed report files
    print(f"staged {len(staged)} record files, the reports and README.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
