"""The published numbers of Bicer et al., "Selective SafeDAgger", transcribed from the LaTeX.

Three tables of the paper's Training and Results sections:

- "Query to expert" (``table:query``): :data:`QUERY_SELECTIVE`, :data:`QUERY_SAFEDAGGER`,
  :data:`QUERY_TOTAL_SELECTIVE`, :data:`QUERY_TOTAL_SAFEDAGGER`;
- "Coefficient of weakness for each class" (``table:coeff``): :data:`WEAKNESS`,
  :data:`WEAKNESS_DOMINANT` (the entries printed in bold);
- "Mean l2-Norm on Unseen Test Track" (``table``): :data:`TEST_TRACKS`.

Values are copied exactly as printed, including one inconsistency: the selective row of
"Iteration 8" sums to 327, not 320, while the printed total is 3200 (the per-class column
sums add up to 3207). The paper's figures carry no numbers, so nothing of them is here.
"""

from __future__ import annotations

PAPER_CLASSES = ("LL", "HL", "LR", "HR", "LS", "HS")
"""Column order of the paper's tables (the six unsafe classes)."""

QUERY_SELECTIVE: dict[int, dict[str, int]] = {
    iteration: dict(zip(PAPER_CLASSES, row, strict=True))
    for iteration, row in {
        1: (0, 127, 38, 155, 0, 0),
        2: (0, 44, 0, 228, 0, 48),
        3: (19, 63, 0, 238, 0, 0),
        4: (27, 12, 0, 281, 0, 0),
        5: (0, 165, 0, 155, 0, 0),
        6: (31, 189, 0, 100, 0, 0),
        7: (0, 93, 0, 227, 0, 0),
        8: (2, 162, 0, 156, 2, 5),
        9: (83, 0, 0, 237, 0, 0),
        10: (0, 205, 0, 115, 0, 0),
    }.items()
}
"""Table "Query to expert", Selective SafeDAgger block: iteration -> class -> queries."""

QUERY_SAFEDAGGER: dict[int, int] = {iteration: 320 for iteration in range(1, 11)}
"""Table "Query to expert", SafeDAgger column ("unsafe"): iteration -> queries."""

QUERY_TOTAL_SELECTIVE = 3200
"""Table "Query to expert", Total row, Selective SafeDAgger (as printed)."""

QUERY_TOTAL_SAFEDAGGER = 3200
"""Table "Query to expert", Total row, SafeDAgger (as printed)."""

WEAKNESS: dict[int, dict[str, float]] = {
    iteration: dict(zip(PAPER_CLASSES, row, strict=True))
    for iteration, row in {
        1: (0.004, 0.321, 0.019, 0.694, 0.002, 0.010),
        2: (0.505, 0.122, 0.037, 0.278, 0.001, 0.023),
        3: (0.635, 0.264, 0.028, 0.607, 0.001, 0.062),
        4: (0.751, 0.515, 0.046, 0.646, 0.001, 0.010),
        5: (0.018, 0.678, 0.034, 0.755, 0.001, 0.010),
        6: (0.009, 0.752, 0.039, 0.849, 0.000, 0.006),
        7: (0.717, 0.790, 0.038, 0.780, 0.001, 0.004),
        8: (0.028, 0.787, 0.017, 0.794, 0.001, 0.006),
        9: (0.670, 0.634, 0.011, 0.713, 0.001, 0.005),
        10: (0.012, 0.768, 0.020, 0.809, 0.001, 0.003),
    }.items()
}
"""Table "Coefficient of weakness for each class": iteration -> class -> c_i.

The paper's iteration k lists the weakness of the policy that drives aggregation k, that is
pi_{k-1} (iteration 1 picks HL and HR, which are the classes queried in "Iteration 1").
"""

WEAKNESS_DOMINANT: dict[int, tuple[str, str]] = {
    1: ("HL", "HR"),
    2: ("LL", "HR"),
    3: ("LL", "HR"),
    4: ("LL", "HR"),
    5: ("HL", "HR"),
    6: ("HL", "HR"),
    7: ("HL", "HR"),
    8: ("HL", "HR"),
    9: ("LL", "HR"),
    10: ("HL", "HR"),
}
"""Table "Coefficient of weakness for each class": the two classes printed in bold."""

TEST_TRACKS: dict[str, dict[str, float]] = {
    "test1": {"selective": 0.4794, "safedagger": 0.5518},
    "test2": {"selective": 0.3295, "safedagger": 0.4986},
    "test3": {"selective": 0.3254, "safedagger": 0.3632},
}
"""Table "Mean l2-Norm on Unseen Test Track": track -> algorithm -> mean l2.

The paper's "1. Test Track" .. "3. Test Track" are this project's tracks test1 .. test3.
"""
