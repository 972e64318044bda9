"""Track files (tracks/*.yaml): loading, validation, geometry queries and the highway-env road.

Sign convention, used everywhere in sdagger: the world frame is x east, y north; headings are
counter-clockwise from +x; curvature, steering and lateral offset are positive to the LEFT.
highway-env's lanes follow the same convention in this y-up frame (its ``clockwise=True``
CircularLane turns left here; it only looks clockwise on its y-down screen).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sdagger_cli.errors import UserInputError
from sdagger_cli.paths import tracks_dir

MAX_PIECE_RAD = math.pi / 2
CLOSURE_TOLERANCE_M = 0.05
CLOSURE_TOLERANCE_DEG = 0.1
MIN_WIDTH_M = 3.0
MAX_WIDTH_M = 20.0
_TOP_KEYS = {"name", "width", "start", "segments", "description"}
_START_KEYS = {"x", "y", "heading_deg"}
_ARC_KEYS = {"radius", "angle_deg"}


@dataclass(frozen=True)
class Piece:
    """A straight or an arc of at most 90 degrees; curvature > 0 turns left."""

    s0: float
    length: float
    x0: float
    y0: float
    heading0: float
    curvature: float

    @property
    def is_arc(self) -> bool:
        return self.curvature != 0.0

    @property
    def radius(self) -> float:
        return 1.0 / abs(self.curvature)

    @property
    def center(self) -> tuple[float, float]:
        r = 1.0 / self.curvature
        return (self.x0 - r * math.sin(self.heading0), self.y0 + r * math.cos(self.heading0))

    def pose(self, ds: float) -> tuple[float, float, float]:
        if not self.is_arc:
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            return self.x0 + ds * c, self.y0 + ds * s, self.heading0
        k = self.curvature
        h = self.heading0 + k * ds
        x = self.x0 + (math.sin(h) - math.sin(self.heading0)) / k
        y = self.y0 - (math.cos(h) - math.cos(self.heading0)) / k
        return x, y, h

    def local(self, x: float, y: float) -> tuple[float, float]:
        """(distance along the piece, lateral offset, left positive) of a world point."""
        if not self.is_arc:
            dx, dy = x - self.x0, y - self.y0
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            return dx * c + dy * s, -dx * s + dy * c
        cx, cy = self.center
        direction = 1.0 if self.curvature > 0 else -1.0
        phase0 = math.atan2(self.y0 - cy, self.x0 - cx)
        phase = math.atan2(y - cy, x - cx)
        swept = direction * (phase - phase0)
        swept = (swept + math.pi) % (2 * math.pi) - math.pi
        r = math.hypot(x - cx, y - cy)
        return swept * self.radius, direction * (self.radius - r)


@dataclass(frozen=True)
class TrackSpec:
    """A validated track file."""

    name: str
    width: float
    start: tuple[float, float, float]
    segments: tuple[tuple[str, float, float], ...]
    source: str


class Track:
    """The centreline as pieces, with fast queries shared by the expert, labels and renderer."""

    def __init__(self, spec: TrackSpec):
        self.spec = spec
        self.name = spec.name
        self.width = spec.width
        self.pieces = _build_pieces(spec)
        self.length = self.pieces[-1].s0 + self.pieces[-1].length
        self._starts = [p.s0 for p in self.pieces]
        self._starts_np = np.array(self._starts)
        self._curv_np = np.array([p.curvature for p in self.pieces])

    def piece_index(self, s: float) -> int:
        return bisect.bisect_right(self._starts, s % self.length) - 1

    def pose_at(self, s: float) -> tuple[float, float, float]:
        """Centreline (x, y, heading) at arc length s (wraps around the loop)."""
        s = s % self.length
        piece = self.pieces[self.piece_index(s)]
        return piece.pose(s - piece.s0)

    def heading_at(self, s: float) -> float:
        return self.pose_at(s)[2]

    def curvature_at(self, s: float) -> float:
        return self.pieces[self.piece_index(s)].curvature

    def curvatures(self, s: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(self._starts_np, np.mod(s, self.length), side="right") - 1
        return self._curv_np[idx]

    def poses(self, s: np.ndarray) -> np.ndarray:
        """Vectorised pose_at: an (N, 3) array of x, y, heading."""
        return np.array([self.pose_at(float(v)) for v in np.ravel(s)]).reshape(-1, 3)

    def project(self, x: float, y: float, hint: int | None = None) -> tuple[float, float, int]:
        """Arc length s, lateral offset (left positive) and piece index of a world point.

        With a ``hint`` (the piece index from the previous query) only that piece and its two
        neighbours are searched; a point that none of them covers falls back to all pieces.
        """
        n = len(self.pieces)
        candidates = range(n) if hint is None else (hint, (hint + 1) % n, (hint - 1) % n)
        best = None
        for i in candidates:
            piece = self.pieces[i]
            along, lateral = piece.local(x, y)
            overshoot = max(-along, along - piece.length, 0.0)
            cost = math.hypot(overshoot, lateral)
            if best is None or cost < best[0]:
                best = (cost, i, min(max(along, 0.0), piece.length), lateral, overshoot)
            if overshoot == 0.0 and abs(lateral) <= self.width:
                break
        assert best is not None
        cost, i, along, lateral, overshoot = best
        if hint is not None and (cost > self.width or overshoot > 0.0):
            return self.project(x, y, None)
        return (self.pieces[i].s0 + along) % self.length, lateral, i

    def sample(self, spacing_m: float = 1.0) -> np.ndarray:
        """Centreline poses every ``spacing_m`` metres: (N, 3) of x, y, heading."""
        count = max(int(math.ceil(self.length / spacing_m)), 8)
        return self.poses(np.linspace(0.0, self.length, count, endpoint=False))

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        pts = self.sample(0.5)
        pad = self.width / 2
        return (
            float(pts[:, 0].min() - pad),
            float(pts[:, 1].min() - pad),
            float(pts[:, 0].max() + pad),
            float(pts[:, 1].max() + pad),
        )

    def turn_mix(self) -> dict[str, float]:
        """Metres of left turn, right turn and straight along one lap."""
        mix = {"left_m": 0.0, "right_m": 0.0, "straight_m": 0.0}
        for p in self.pieces:
            key = "straight_m" if not p.is_arc else ("left_m" if p.curvature > 0 else "right_m")
            mix[key] += p.length
        return mix

    def road_network(self):
        """The track as a highway-env RoadNetwork: one lane per piece, nodes in driving order."""
        from highway_env.road.lane import CircularLane, LineType, StraightLane
        from highway_env.road.road import RoadNetwork

        network = RoadNetwork()
        lines = [LineType.CONTINUOUS, LineType.CONTINUOUS]
        n = len(self.pieces)
        for i, p in enumerate(self.pieces):
            if p.is_arc:
                cx, cy = p.center
                direction = 1.0 if p.curvature > 0 else -1.0
                phase0 = math.atan2(p.y0 - cy, p.x0 - cx)
                phase1 = phase0 + direction * p.length / p.radius
                lane = CircularLane(
                    (cx, cy), p.radius, phase0, phase1, clockwise=direction > 0,
                    width=self.width, line_types=lines,
                )
            else:
                x1, y1, _ = p.pose(p.length)
                lane = StraightLane((p.x0, p.y0), (x1, y1), width=self.width, line_types=lines)
            network.add_lane(f"n{i}", f"n{(i + 1) % n}", lane)
        return network

    def lane_index(self, piece_index: int) -> tuple[str, str, int]:
        n = len(self.pieces)
        return (f"n{piece_index}", f"n{(piece_index + 1) % n}", 0)


def _build_pieces(spec: TrackSpec) -> list[Piece]:
    x, y, heading = spec.start
    s = 0.0
    pieces: list[Piece] = []
    for kind, length_or_radius, angle in spec.segments:
        if kind == "straight":
            chunks = [(length_or_radius, 0.0)]
        else:
            sign = 1.0 if kind == "left" else -1.0
            total = math.radians(angle)
            count = max(1, math.ceil(total / MAX_PIECE_RAD - 1e-9))
            chunks = [(length_or_radius * total / count, sign / length_or_radius)] * count
        for length, curvature in chunks:
            piece = Piece(s, length, x, y, heading, curvature)
            pieces.append(piece)
            x, y, heading = piece.pose(length)
            s += length
    return pieces


# ----------------------------------------------------------------------------- loading


def resolve_track_path(name_or_path: str | Path) -> Path:
    """A shipped track name (``train``) or a path to any track YAML file."""
    text = str(name_or_path)
    candidate = Path(text).expanduser()
    if candidate.suffix in {".yaml", ".yml"} or "/" in text or candidate.exists():
        if not candidate.is_file():
            raise UserInputError(f"track file not found: {text}")
        return candidate
    shipped = tracks_dir() / f"{text}.yaml"
    if not shipped.is_file():
        names = ", ".join(shipped_track_names()) or "none"
        raise UserInputError(f"unknown track {text!r}; shipped tracks: {names}, or give a path")
    return shipped


def shipped_track_names() -> list[str]:
    return sorted(p.stem for p in tracks_dir().glob("*.yaml"))


def load_track(name_or_path: str | Path, min_turn_radius: float = 0.0) -> Track:
    """Load, validate and build a track. Every problem is one UserInputError line."""
    path = resolve_track_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise UserInputError(f"{path}: not valid YAML{where}") from None
    spec = parse_track_spec(raw, str(path), min_turn_radius)
    track = Track(spec)
    check_closure(track)
    check_no_overlap(track)
    return track


def _number(value: Any, where: str, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserInputError(f"{where}: must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise UserInputError(f"{where}: must be finite, got {value}")
    if positive and value <= 0:
        raise UserInputError(f"{where}: must be positive, got {value:g}")
    return value


def _mapping(value: Any, where: str, required: set[str], allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise UserInputError(f"{where}: must be a mapping, got {type(value).__name__}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise UserInputError(f"{where}: unknown key {unknown[0]!r} (allowed: {sorted(allowed)})")
    missing = sorted(required - set(value))
    if missing:
        raise UserInputError(f"{where}: missing field {missing[0]!r}")
    return value


def parse_track_spec(raw: Any, source: str, min_turn_radius: float = 0.0) -> TrackSpec:
    """Check keys, types and ranges of a parsed track file (closure is checked on the Track)."""
    top = _mapping(raw, source, _TOP_KEYS - {"description"}, _TOP_KEYS)
    name = top["name"]
    if not isinstance(name, str) or not name.strip():
        raise UserInputError(f"{source}: name must be a non-empty string")
    width = _number(top["width"], f"{source}: width")
    if not MIN_WIDTH_M <= width <= MAX_WIDTH_M:
        raise UserInputError(
            f"{source}: width {width:g} m is outside [{MIN_WIDTH_M:g}, {MAX_WIDTH_M:g}] m"
        )
    start = _mapping(top["start"], f"{source}: start", _START_KEYS, _START_KEYS)
    start_pose = (
        _number(start["x"], f"{source}: start.x", positive=False),
        _number(start["y"], f"{source}: start.y", positive=False),
        math.radians(_number(start["heading_deg"], f"{source}: start.heading_deg", False)),
    )
    segments_raw = top["segments"]
    if not isinstance(segments_raw, list) or not segments_raw:
        raise UserInputError(f"{source}: segments must be a non-empty list")
    segments = []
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
        else:
            raise UserInputError(f"{where}: unknown segment kind {kind!r} (straight, left, right)")
    return TrackSpec(name.strip(), width, start_pose, tuple(segments), source)


def check_closure(track: Track) -> None:
    x0, y0, h0 = track.spec.start
    last = track.pieces[-1]
    x1, y1, h1 = last.pose(last.length)
    gap = math.hypot(x1 - x0, y1 - y0)
    turn = math.degrees(h1 - h0)
    heading_gap = (turn + 180.0) % 360.0 - 180.0
    if gap > CLOSURE_TOLERANCE_M or abs(heading_gap) > CLOSURE_TOLERANCE_DEG:
        raise UserInputError(
            f"{track.spec.source}: the loop does not close: it ends {gap:.2f} m and "
            f"{heading_gap:+.2f} deg away from the start (net turn {turn:.1f} deg)"
        )
    if abs(abs(turn) - 360.0) > 1.0:
        raise UserInputError(
            f"{track.spec.source}: the loop turns {turn:.1f} deg in all; a simple circuit "
            "turns +360 (anticlockwise) or -360 (clockwise)"
        )


def check_no_overlap(track: Track, spacing_m: float = 1.0) -> None:
    """The road must not touch itself: centreline points far apart along the loop must be
    at least one road width (plus a 1 m verge) apart."""
    count = max(int(math.ceil(track.length / spacing_m)), 8)
    s = np.linspace(0.0, track.length, count, endpoint=False)
    pts = track.poses(s)[:, :2]
    ds = np.abs(s[:, None] - s[None, :])
    along = np.minimum(ds, track.length - ds)
    dist = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    clash = (along > 3 * track.width) & (dist < track.width + 1.0)
    if clash.any():
        i, j = np.argwhere(clash)[0]
        raise UserInputError(
            f"{track.spec.source}: the road overlaps itself near s = {s[i]:.0f} m and "
            f"s = {s[j]:.0f} m (centrelines {dist[i, j]:.1f} m apart, width {track.width:g} m)"
        )
