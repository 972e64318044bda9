"""Progress off a terminal: plain lines, one per tenth of the work and per status change; and
compare's status line, read from the run directories of the running jobs."""

from __future__ import annotations

import io

from sdagger_cli.progress import PlainProgress, progress_bar
from sdagger_cli.runs.jobs import Job, job_status
from sdagger_cli.runs.rundir import RunDir


def lines_of(stream: io.StringIO) -> list[str]:
    text = stream.getvalue()
    assert "\r" not in text
    return text.splitlines()


def test_one_line_per_item_for_ten_items_or_fewer():
    out = io.StringIO()
    for _ in PlainProgress(range(4), desc="mix", unit="jobs", stream=out):
        pass
    assert lines_of(out) == [f"mix: {k}/4 jobs" for k in range(1, 5)]


def test_one_line_per_tenth_of_a_long_task():
    out = io.StringIO()
    bar = PlainProgress(total=1000, desc="driving", stream=out)
    for _ in range(1000):
        bar.update()
    assert lines_of(out) == [f"driving: {k}/1000 it" for k in range(100, 1001, 100)]


def test_a_status_change_is_a_line_and_a_repeat_is_not():
    out = io.StringIO()
    bar = PlainProgress(total=3, desc="compare", initial=1, unit="jobs", stream=out)
    bar.set_postfix_str("dagger s0 1/2")
    bar.set_postfix_str("dagger s0 1/2")
    bar.set_postfix_str("dagger s0 2/2")
    bar.update()
    assert lines_of(out) == ["compare: 1/3 jobs  dagger s0 1/2", "compare: 1/3 jobs  dagger s0 2/2",
                             "compare: 2/3 jobs  dagger s0 2/2"]


def test_progress_bar_is_plain_off_a_terminal(capsys):
    bar = progress_bar(range(2), desc="x")  # pytest's captured stderr is not a terminal
    assert isinstance(bar, PlainProgress)
    list(bar)
    assert capsys.readouterr().err == "x: 1/2 it\nx: 2/2 it\n"


def test_job_status_names_the_running_jobs_and_their_committed_iteration(tmp_path):
    running = Job("dagger", 0, (), str(tmp_path), iterations=10)
    idle = Job("bc", 0, (), str(tmp_path), iterations=10)
    for job in (running, idle):
        job.run.path.mkdir(parents=True)
        job.run.iterations.write_text("iteration,queries\n0,0\n1,16\n2,16\n")
    assert job_status([running, idle]) == ""
    with RunDir.of(tmp_path, "dagger", 0).exclusive():
        assert job_status([running, idle]) == "dagger s0 2/10"
    assert job_status([running, idle]) == ""
