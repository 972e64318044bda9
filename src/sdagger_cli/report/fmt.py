"""How the report writes a number: fixed decimals, counts, mean ± half-width (with its n);
'' for NaN."""

from __future__ import annotations

import math


def fmt_float(value: float, digits: int) -> str:
    """Fixed decimals; '' for NaN; never '-0.000'."""
    if not math.isfinite(value):
        return ""
    return f"{round(value, digits) + 0.0:.{digits}f}"


def fmt_count(value: float) -> str:
    """An integer as such, a non-integral mean (over seeds) with one decimal; '' for NaN."""
    if not math.isfinite(value):
        return ""
    if abs(value - round(value)) < 1e-9:
        return str(int(round(value)))
    return fmt_float(value, 1)


def fmt_ci(mean: float, half: float, digits: int) -> str:
    """``mean ± half``; the mean alone when the half-width is NaN (one seed)."""
    if not math.isfinite(mean):
        return ""
    if not math.isfinite(half):
        return fmt_float(mean, digits)
    return f"{fmt_float(mean, digits)} ± {fmt_float(half, digits)}"


def fmt_ci_n(mean: float, half: float, n: int, digits: int) -> str:
    """``mean ± half (n=6)``: :func:`fmt_ci` with its number of seeds; '' for NaN."""
    text = fmt_ci(mean, half, digits)
    return f"{text} (n={n})" if text else ""


def seed_ranges(seeds: list[int]) -> str:
    """Sorted seeds in words: [0, 1, 2, 4] -> '0-2, 4'."""
    parts, start = [], None
    for i, seed in enumerate(seeds):
        if start is None:
            start = seed
        if i + 1 == len(seeds) or seeds[i + 1] != seed + 1:
            parts.append(str(start) if start == seed else f"{start}-{seed}")
            start = None
    return ", ".join(parts)
