"""Track geometry: the pieces of a circuit, queries along it, its checks and the highway-env road.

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

import numpy as np

from sdagger_cli.errors import UserInputError

MAX_PIECE_RAD = math.pi / 2
CLOSURE_TOLERANCE_M = 0.05
CLOSURE_TOLERANCE_DEG = 0.1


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
    block = 1024  # rows at a time: memory stays O(block x count) on a long loop
    for first in range(0, count, block):
        rows = slice(first, first + block)
        ds = np.abs(s[rows, None] - s[None, :])
        along = np.minimum(ds, track.length - ds)
        dist = np.hypot(pts[rows, None, 0] - pts[None, :, 0], pts[rows, None, 1] - pts[None, :, 1])
        clash = (along > 3 * track.width) & (dist < track.width + 1.0)
        if clash.any():
            i, j = np.argwhere(clash)[0]
            _overlap(track, s[first + i], s[j], dist[i, j])


def _overlap(track: Track, s_i: float, s_j: float, gap: float) -> None:
    raise UserInputError(
        f"{track.spec.source}: the road overlaps itself near s = {s_i:.0f} m and "
        f"s = {s_j:.0f} m (centrelines {gap:.1f} m apart, width {track.width:g} m)"
    )
