"""The exceptions the CLI turns into one line: bad user input (exit code 2) and a run that
failed for another reason (exit code 1)."""

from __future__ import annotations


class UserInputError(Exception):
    """Bad input from the user. The CLI prints its message as one line and exits with code 2."""

    exit_code = 2


class RunInUse(UserInputError):
    """A run directory another sdagger process holds (each stays single-writer)."""


class RunFailed(Exception):
    """Work that failed although its input was good (a job of a compare whose worker died).
    The CLI prints its message as one line and exits with code 1 (a subclass may say another:
    runs.jobs.CompareStopped exits with 128 + the signal that stopped it)."""

    exit_code = 1


def escaped(text: object) -> str:
    """``text`` (a name read from a file, a path, a message) as printed: every character that
    is not printable (a newline, a carriage return, an escape sequence) written as its Python
    escape, so that a track's ``name`` can neither break a line nor forge one such as
    ``sdagger: error: ...``. Printable text is unchanged."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
                   for ch in text)


def os_error_line(error: OSError) -> str:
    """An OSError that reached the CLI (ENOSPC, EACCES, EROFS) as one line naming the place it
    concerns: ``error.filename`` (and ``filename2``, a rename's target) where set, which the
    writers of sdagger_cli.io always set, then what the system said."""
    places = [str(name) for name in (error.filename, error.filename2) if name is not None]
    what = error.strerror or str(error) or type(error).__name__
    return f"{' -> '.join(places)}: {what}" if places else what
