"""``sdagger tracks list``: the shipped tracks, their length and turn mix."""

from __future__ import annotations

from sdagger_cli.config.world import VehicleConfig
from sdagger_cli.sim.env import load_track_for
from sdagger_cli.sim.track_file import shipped_track_names


def track_rows(vehicle: VehicleConfig) -> list[dict]:
    """One row per shipped track: length, width, metres of left, right and straight road, and
    the tightest arc's radius (None on a track without arcs)."""
    rows = []
    for name in shipped_track_names():
        track = load_track_for(name, vehicle)
        mix = track.turn_mix()
        arcs = [p for p in track.pieces if p.is_arc]
        rows.append({
            "name": name, "length_m": round(track.length, 1), "width_m": track.width,
            "left_m": round(mix["left_m"], 1), "right_m": round(mix["right_m"], 1),
            "straight_m": round(mix["straight_m"], 1),
            "min_radius_m": round(min(p.radius for p in arcs), 1) if arcs else None,
        })
    return rows


def track_table(rows: list[dict]) -> list[str]:
    """:func:`track_rows` as aligned lines, a header first."""
    wide = max(len("track"), *(len(r["name"]) for r in rows))
    lines = [f"{'track':<{wide}} {'length':>8} {'width':>6} {'left':>7} {'right':>7} "
             f"{'straight':>9} {'min R':>6}"]
    for r in rows:
        lines.append(f"{r['name']:<{wide}} {r['length_m']:>7.0f}m {r['width_m']:>5.1f}m "
                     f"{r['left_m']:>6.0f}m {r['right_m']:>6.0f}m {r['straight_m']:>8.0f}m "
                     f"{r['min_radius_m'] or 0:>5.0f}m")
    return lines
