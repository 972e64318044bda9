"""An OSError that reaches the CLI names its place: the writers of sdagger_cli.io attach the
file they were writing where the system gave none (a write into an open file on a full
disk), and torch.save's failed writes arrive as such an OSError too."""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import numpy as np
import pytest

from sdagger_cli.io import TEMP_NAME, atomic_write_npz, atomic_write_text


def no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")  # as a write(2) gives it: no file


def test_a_full_disk_during_a_run_prints_the_file_it_was_writing(tmp_path, monkeypatch,
                                                                 capsys):
    """ENOSPC at the write of the run's first file (config.yaml): one line naming it,
    exit 2, no traceback, no temporary file left."""
    from sdagger_cli.cli import main

    real = Path.write_text

    def full_disk(self, *args, **kwargs):
        if TEMP_NAME.match(self.name) and self.name.startswith(".config."):
            no_space()
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_disk)
    results = tmp_path / "results"
    monkeypatch.setattr(sys, "argv", ["sdagger", "run", "--algo", "bc", "--results",
                                      str(results), "experiment=smoke"])
    with pytest.raises(SystemExit) as exited:
        main()
    out, err = capsys.readouterr()
    run = results / "smoke" / "bc" / "seed_0"
    assert (exited.value.code, out) == (2, "")
    assert err == f"sdagger: error: {run / 'config.yaml'}: No space left on device\n"
    assert list(run.iterdir()) == []


def _npz(path: Path) -> None:
    atomic_write_npz(path, {"a": np.zeros(3)})


def _checkpoint(path: Path) -> None:
    from sdagger_cli.learning.checkpoint import save_checkpoint
    from test_bad_input import _policy

    save_checkpoint(_policy(), path)


TORCH_FULL_DISK = RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos "
                               "576 vs 534")
"""What torch.save raised on a full 1 MiB tmpfs (torch 2.13)."""


@pytest.mark.parametrize(("writer", "patched", "raised", "code"), [
    (lambda path: atomic_write_text(path, "x"), (Path, "write_text"), no_space, errno.ENOSPC),
    (_npz, (np, "savez_compressed"), no_space, errno.ENOSPC),
    (_checkpoint, ("torch", "save"), TORCH_FULL_DISK, errno.EIO),
], ids=["text", "npz", "checkpoint"])
def test_each_writer_names_its_target_when_the_write_fails(tmp_path, monkeypatch, writer,
                                                           patched, raised, code):
    import importlib

    owner, name = patched
    owner = importlib.import_module(owner) if isinstance(owner, str) else owner
    target = tmp_path / "folder" / "file.out"

    def fail(*args, **kwargs):
        if isinstance(raised, Exception):
            raise raised
        raised()

    monkeypatch.setattr(owner, name, fail)
    with pytest.raises(OSError) as error:
        writer(target)
    assert error.value.filename == str(target)
    assert error.value.errno == code
    assert list(target.parent.iterdir()) == []  # no temporary file left beside it


def test_an_error_that_names_its_file_keeps_it(tmp_path):
    """A system error that names a real place (the folder that could not be made) is not
    renamed to the file that was to be written in it."""
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(OSError) as error:
        atomic_write_text(blocker / "sub" / "file.txt", "x")
    assert Path(error.value.filename) == blocker / "sub"
