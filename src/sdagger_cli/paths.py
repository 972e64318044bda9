"""Where the shipped configs and tracks live: the repository checkout, or the installed wheel."""

from __future__ import annotations

from functools import cache
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


@cache
def _data_root() -> Path:
    bundled = _PACKAGE_DIR / "_data"
    if (bundled / "conf").is_dir():
        return bundled
    return _PACKAGE_DIR.parent.parent


def conf_dir() -> Path:
    return _data_root() / "conf"


def tracks_dir() -> Path:
    return _data_root() / "tracks"
