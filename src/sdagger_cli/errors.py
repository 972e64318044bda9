"""The one exception type for bad user input (tracks, configs, overrides, paths)."""

from __future__ import annotations


class UserInputError(Exception):
    """Bad input from the user. The CLI prints its message as one line and exits with code 2."""

    exit_code = 2
