"""Track files (tracks/*.yaml): finding, reading and validating them into a Track (sim.track).

Every problem is one UserInputError line naming the file and the field. The reader is
defensive: a size limit before reading, UTF-8 text only, plain YAML (no aliases, merge or
duplicate keys, Python tags or deep nesting), then the types and ranges of every field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_plain_yaml
from sdagger_cli.paths import tracks_dir
from sdagger_cli.sim.track import Track, TrackSpec, check_closure, check_no_overlap

MIN_WIDTH_M = 3.0


MAX_WIDTH_M = 20.0


MAX_FILE_BYTES = 1 << 20
"""A track file is a few hundred bytes; anything over 1 MiB is refused before it is read."""


MAX_NESTING = 16
"""YAML nesting deeper than this is refused (a track needs 4 levels)."""


MAX_SEGMENTS = 1000


MAX_LENGTH_M = 10_000.0
"""The longest loop accepted (the shipped tracks are 1 to 2 km)."""


MAX_COORDINATE_M = 100_000.0


_TOP_KEYS = {"name", "width", "start", "segments", "description"}


_START_KEYS = {"x", "y", "heading_deg"}


_ARC_KEYS = {"radius", "angle_deg"}


def resolve_track_path(name_or_path: str | Path) -> Path:
    """A shipped track name (``train``) or a path to any track YAML file."""
    text = str(name_or_path)
    candidate = Path(text).expanduser()
    if candidate.suffix in {".yaml", ".yml"} or "/" in text or candidate.exists():
        if candidate.is_dir():
            raise UserInputError(f"track file {text}: is a directory, not a track YAML file")
        if not candidate.exists():
            raise UserInputError(f"track file not found: {text}")
        if not candidate.is_file():
            raise UserInputError(f"track file {text}: not a regular file")
        return candidate
    shipped = tracks_dir() / f"{text}.yaml"
    if not shipped.is_file():
        names = ", ".join(shipped_track_names()) or "none"
        raise UserInputError(f"unknown track {text!r}; shipped tracks: {names}, or give a path")
    return shipped


def shipped_track_names() -> list[str]:
    return sorted(p.stem for p in tracks_dir().glob("*.yaml"))


def read_track_yaml(path: Path) -> Any:
    """The parsed YAML of a track file: refused in one line, naming the file, when it is too
    big (checked before reading), not UTF-8 text, or not the plain YAML a track needs
    (io.read_plain_yaml)."""
    return read_plain_yaml(path, "a track file", MAX_FILE_BYTES, MAX_NESTING)


_BUILT: dict[tuple, Track] = {}
"""Tracks built in this process, by (file, its inode, size and modification time, the
minimum radius): a track is never changed once built, and the overlap check that builds it
costs a run's preflight most of its half second per track. A file written anew is read
anew."""


def load_track(name_or_path: str | Path, min_turn_radius: float = 0.0) -> Track:
    """Load, validate and build a track. Every problem is one UserInputError line."""
    path = resolve_track_path(name_or_path)
    try:
        info = path.stat()
        key = (str(path.resolve()), info.st_ino, info.st_size, info.st_mtime_ns,
               float(min_turn_radius))
    except OSError:  # read_track_yaml names the problem
        key = None
    if key in _BUILT:
        return _BUILT[key]
    spec = parse_track_spec(read_track_yaml(path), str(path), min_turn_radius)
    track = Track(spec)
    check_closure(track)
    check_no_overlap(track)
    if key is not None:
        _BUILT[key] = track
    return track


def _number(value: Any, where: str, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserInputError(f"{where}: must be a number, got {_show(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise UserInputError(f"{where}: must be finite, got a {len(str(value))}-digit number") \
            from None
    if not math.isfinite(value):
        raise UserInputError(f"{where}: must be finite, got {value}")
    if positive and value <= 0:
        raise UserInputError(f"{where}: must be positive, got {value:g}")
    return value


def _show(value: Any, limit: int = 40) -> str:
    """A value for an error line: its repr, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({type(value).__name__})"


def _type_name(value: Any) -> str:
    return "nothing (null)" if value is None else type(value).__name__


def _mapping(value: Any, where: str, required: set[str], allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise UserInputError(f"{where}: must be a mapping, got {_type_name(value)}")
    unknown = sorted((key for key in value if key not in allowed), key=str)
    if unknown:
        raise UserInputError(
            f"{where}: unknown key {_show(unknown[0])} (allowed: {sorted(allowed)})"
        )
    missing = sorted(required - set(value))
    if missing:
        raise UserInputError(f"{where}: missing field {missing[0]!r}")
    return value


def parse_track_spec(raw: Any, source: str, min_turn_radius: float = 0.0) -> TrackSpec:
    """Check keys, types and ranges of a parsed track file (closure is checked on the Track)."""
    if not isinstance(raw, dict):
        raise UserInputError(
            f"{source}: the top level must be a mapping (name, width, start, segments), got "
            f"{_type_name(raw)}"
        )
    top = _mapping(raw, source, _TOP_KEYS - {"description"}, _TOP_KEYS)
    name = top["name"]
    if not isinstance(name, str) or not name.strip():
        raise UserInputError(f"{source}: name must be a non-empty string, got {_show(name)}")
    if not isinstance(top.get("description", ""), str):
        raise UserInputError(f"{source}: description must be a string, got "
                             f"{_type_name(top['description'])}")
    width = _number(top["width"], f"{source}: width")
    if not MIN_WIDTH_M <= width <= MAX_WIDTH_M:
        raise UserInputError(
            f"{source}: width {width:g} m is outside [{MIN_WIDTH_M:g}, {MAX_WIDTH_M:g}] m"
        )
    start = _mapping(top["start"], f"{source}: start", _START_KEYS, _START_KEYS)
    x, y = (_number(start[key], f"{source}: start.{key}", positive=False) for key in "xy")
    for key, value in (("x", x), ("y", y)):
        if abs(value) > MAX_COORDINATE_M:
            raise UserInputError(f"{source}: start.{key} {value:g} m is outside "
                                 f"+-{MAX_COORDINATE_M:g} m")
    heading = _number(start["heading_deg"], f"{source}: start.heading_deg", False)
    if abs(heading) > 3600:
        raise UserInputError(f"{source}: start.heading_deg {heading:g} is outside +-3600")
    start_pose = (x, y, math.radians(heading))
    segments_raw = top["segments"]
    if not isinstance(segments_raw, list) or not segments_raw:
        got = "an empty list" if segments_raw == [] else _type_name(segments_raw)
        raise UserInputError(f"{source}: segments must be a non-empty list, got {got}")
    if len(segments_raw) > MAX_SEGMENTS:
        raise UserInputError(f"{source}: {len(segments_raw)} segments, at most {MAX_SEGMENTS}")
    segments = []
    length = 0.0
    for i, item in enumerate(segments_raw):
        where = f"{source}: segments[{i}]"
        if not isinstance(item, dict) or len(item) != 1:
            raise UserInputError(
                f"{where}: must be one of {{straight: L}}, {{left: {{radius, angle_deg}}}}, "
                "{right: {radius, angle_deg}}"
            )
        (kind, body), = item.items()
        if kind == "straight":
            segments.append(("straight", _number(body, f"{where}.straight"), 0.0))
            length += segments[-1][1]
        elif kind in ("left", "right"):
            arc = _mapping(body, f"{where}.{kind}", _ARC_KEYS, _ARC_KEYS)
            radius = _number(arc["radius"], f"{where}.{kind}.radius")
            angle = _number(arc["angle_deg"], f"{where}.{kind}.angle_deg")
            if angle > 360:
                raise UserInputError(f"{where}.{kind}.angle_deg: {angle:g} exceeds 360")
            floor = max(min_turn_radius, width / 2)
            if radius < floor:
                raise UserInputError(
                    f"{where}.{kind}.radius: {radius:g} m is below the minimum of {floor:.2f} m "
                    "(the vehicle's turning radius, or half the road width)"
                )
            segments.append((kind, radius, angle))
            length += radius * math.radians(angle)
        else:
            raise UserInputError(
                f"{where}: unknown segment kind {_show(kind)} (straight, left, right)"
            )
        if length > MAX_LENGTH_M:
            raise UserInputError(f"{where}: the loop is longer than {MAX_LENGTH_M:g} m by here")
    return TrackSpec(name.strip(), width, start_pose, tuple(segments), source)
