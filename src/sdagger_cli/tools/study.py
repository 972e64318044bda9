"""``sdagger study SPEC.yaml``: plan a declared sweep (runs.study), run it on compare's
executors, and write its table and figure from the records alone.

The study writes, in ``<results>/<name>/``:

- ``study.md``: the spec's table (``table: regime``: report.regime's DAgger - BC per setting and
  selection rule, paired by seed with the baseline setting's BC), under a line naming the spec
  and the command that regenerates it;
- ``study.png`` and ``study.pdf``: the per-iteration DAgger - BC figure of report.regime.

Rerunning the same study skips its finished jobs, resumes its interrupted ones and rewrites
the table from every finished run; ``--plan`` lists the jobs and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_text
from sdagger_cli.runs.jobs import Job, Outcome
from sdagger_cli.runs.study import StudySpec, plan_study, read_study_spec

TABLE = "study.md"
FIGURE = "study"
"""The figure's stem: study.png and study.pdf."""


@dataclass(frozen=True)
class PlannedStudy:
    """A checked spec and its jobs: nothing written yet."""

    spec: StudySpec
    jobs: list[Job]
    folders: dict[str, Path]
    """Each setting's runs folder, by setting name (runs.study.experiment_folder)."""
    results: Path
    executor: str
    workers: int

    @property
    def folder(self) -> Path:
        return self.spec.folder(self.results)

    def lines(self) -> list[str]:
        """The plan in words: per setting, its folder and its jobs."""
        out = [f"study {self.spec.name}: {len(self.jobs)} job(s) in {self.folder}"]
        for setting in self.spec.settings:
            folder = self.folders[setting.name]
            mine = [job for job in self.jobs if Path(job.results) == folder]
            done = sum(job.run.finished for job in mine)
            out.append(f"  {setting.name}: {', '.join(setting.algos)} x {self.spec.seeds} "
                       f"seed(s), {done} of {len(mine)} finished ({folder})")
        return out


def plan(spec_path: Path, results: Path, executor: str = "local",
         workers: int = 2) -> PlannedStudy:
    """Read and check the spec, then plan every setting's jobs (every check, nothing
    written)."""
    spec = read_study_spec(spec_path)
    jobs, folders = plan_study(spec, Path(results), workers, executor)
    return PlannedStudy(spec, jobs, folders, Path(results), executor, workers)


def run(planned: PlannedStudy, address: str | None = None, progress: bool = True,
        log=print) -> Outcome:
    """Run the study's jobs as one grid (finished ones skipped), then write its table."""
    from sdagger_cli.runs.grid import run_grid

    planned.folder.mkdir(parents=True, exist_ok=True)
    for path in write_preregistration(planned.spec, planned.folders):
        log(f"pre-registered: {path}")
    outcome = run_grid(planned.jobs, planned.executor, address, planned.workers, progress, log)
    for path in write_outputs(planned.spec, planned.results, planned.folders):
        log(f"wrote {path}")
    return outcome


def write_preregistration(spec: StudySpec, folders: dict[str, Path]) -> list[Path]:
    """The spec's declaration (runs.records.preregistration) as ``preregistration.yaml`` in every
    setting's runs folder, before any run; one already there must say the same, else the study
    is refused in one line (a declaration is never changed after the runs began). Returns the
    files written."""
    if spec.preregistered is None:
        return []
    import yaml

    from sdagger_cli.runs.records.preregistration import PREREGISTRATION, read_preregistration

    text = yaml.safe_dump(spec.preregistered.raw, sort_keys=False)
    written = []
    for folder in folders.values():
        path = folder / PREREGISTRATION
        if path.is_file():
            kept = read_preregistration(path)
            if kept != spec.preregistered:
                raise UserInputError(f"{path}: declares other seeds or claims than "
                                     f"{spec.source}'s preregistered block; a declaration is "
                                     "not changed once its runs began (remove the folder to "
                                     "start a new study)")
            continue
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, f"# Declared by {spec.source} before any run (sdagger study)."
                                f"\n{text}")
        written.append(path)
    return written


def write_outputs(spec: StudySpec, results: Path, folders: dict[str, Path]) -> list[Path]:
    """The spec's table and figure from the finished runs of every setting (report.read), in
    ``folders`` (each setting's runs folder, by name)."""
    if spec.table == "none":
        return []
    from sdagger_cli.report.read import discover_runs
    from sdagger_cli.report.regime import cell_rows, regime_figure, regime_markdown

    cells = {setting.name: discover_runs(folders[setting.name])[0]
             for setting in spec.settings}
    folder = spec.folder(results)
    table = folder / TABLE
    atomic_write_text(table, f"Study `{spec.name}` ({spec.source}; regenerate: `sdagger study "
                             f"{spec.source} --results {results}`), DAgger - BC paired by seed "
                             f"with `{spec.baseline}`'s BC, test tracks, means ± 95% "
                             f"t-intervals.\n\n" + regime_markdown(cell_rows(cells, spec.baseline)))
    return [table, *regime_figure(cells, spec.baseline, folder / FIGURE)]
