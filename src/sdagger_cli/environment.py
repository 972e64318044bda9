"""The environment variables a user sets for sdagger, checked as an override is: a value
outside the accepted ones is one line listing them (UserInputError, exit code 2), never a
silent default.

Only the project's own variables are checked here. torch's caps that sdagger sets by default
(``ONEDNN_MAX_CPU_ISA``, ``ATEN_CPU_CAPABILITY``: sdagger_cli._cap_cpu_kernels) are torch's to
read and judge; ``SDAGGER_TEST_JOB_PIDS`` is a test hook (runs.executors).
"""

from __future__ import annotations

import os

from sdagger_cli import KERNELS_CHOICES, KERNELS_ENV
from sdagger_cli.errors import UserInputError

CHOICES = {KERNELS_ENV: KERNELS_CHOICES}
"""Each user-facing variable and the values it takes; unset or empty means the first."""


def check_environment(environ: dict[str, str] | None = None) -> None:
    """Refuse the first variable of :data:`CHOICES` set to a value it does not take."""
    environ = os.environ if environ is None else environ
    for name, accepted in CHOICES.items():
        value = environ.get(name, "")
        if value and value not in accepted:
            raise UserInputError(
                f"environment: {name}={value!r} is not one of "
                f"{', '.join(accepted)} (unset means {accepted[0]})")
