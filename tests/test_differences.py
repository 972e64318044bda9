"""The report's paired_iterations figure (report.differences): each panel draws, per
iteration 1..N, the mean of the first algorithm's train-track eval l2 minus the second's over
the seeds both have, with its 95% t-interval; a pair without a common seed is no panel."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sdagger_cli.report.differences import drawable_pairs, paired_iterations_figure
from test_report import _claims_run


def test_each_panel_is_the_paired_difference_per_iteration_with_its_interval():
    dagger = [_claims_run("dagger", s, eval_l2=(2.0, 1.0 + s, 0.5 * s)) for s in (0, 1, 2)]
    bc = [_claims_run("bc", s, eval_l2=(2.0, 2.0, 2.0 - s)) for s in (1, 2, 3)]  # seed 3: no pair
    selective = [_claims_run("selective", 0, eval_l2=(2.0, 1.0, 1.0))]
    runs = {"dagger": dagger, "bc": bc, "selective": selective}  # no safedagger: one panel
    assert drawable_pairs(runs) == [("dagger", "bc")]
    fig = paired_iterations_figure(runs)
    (ax,) = fig.axes
    (line,) = ax.get_lines()[:1]
    # seeds 1 and 2: iteration 1 gives 2 - 2 = 0 and 3 - 2 = 1; iteration 2 gives 0.5 - 1 and
    # 1 - 0 (BC seed s's iteration 2 is 2 - s)
    expected = {1: [0.0, 1.0], 2: [-0.5, 1.0]}
    assert list(line.get_xdata()) == [1, 2]
    assert line.get_ydata() == pytest.approx([np.mean(v) for v in expected.values()])
    band = ax.collections[0].get_paths()[0].vertices  # the 95% band's outline: (x, y)
    for i, values in expected.items():
        half = stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / np.sqrt(2)
        at_i = band[np.isclose(band[:, 0], i), 1]
        assert at_i.min() == pytest.approx(np.mean(values) - half)
        assert at_i.max() == pytest.approx(np.mean(values) + half)
    assert ax.get_title() == "DAgger − BC (n=2)"


def test_both_pairs_are_panels_and_no_common_seed_is_none():
    runs = {algo: [_claims_run(algo, 0, eval_l2=(1.0, value))]
            for algo, value in (("dagger", 0.5), ("bc", 1.5), ("selective", 0.2),
                                ("safedagger", 0.4))}
    fig = paired_iterations_figure(runs)
    assert [ax.get_title() for ax in fig.axes] == ["DAgger − BC (n=1)",
                                                   "Selective SafeDAgger − SafeDAgger (n=1)"]
    assert [y for ax in fig.axes for y in ax.get_lines()[0].get_ydata()] == pytest.approx(
        [-1.0, -0.2])
    assert all(not ax.collections for ax in fig.axes)  # one seed: no interval, no band
    apart = {"dagger": runs["dagger"], "bc": [_claims_run("bc", 1, eval_l2=(1.0, 1.5))]}
    assert drawable_pairs(apart) == []
    with pytest.raises(ValueError, match="no pair"):
        paired_iterations_figure(apart)
