"""DESIGN §7 metrics on hand-checked figures and a few properties (the doctests run with
--doctest-modules)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipeline.metrics import (
    cost_ratio,
    delta_histogram,
    exact_match,
    missed_thresholds,
    sharp_turn_rate,
    success_coefficient,
    summarize,
)


def test_success_coefficient_matches_paper_eq_1() -> None:
    # 24 optimal nodes; the agent took 24, 25, 30 and 48 nodes; then a failure.
    delta = success_coefficient([24, 24, 24, 24, 24], [24, 25, 30, 48, 24],
                                [True, True, True, True, False])
    np.testing.assert_allclose(delta, [100.0, 96.0, 80.0, 50.0, 0.0])


def test_success_coefficient_is_capped_at_100() -> None:
    # An agent route with fewer nodes but higher cost than the optimum scores 100, not 125.
    assert success_coefficient([10], [8], [True])[0] == 100.0


def test_cost_ratio_and_exact_match_by_hand() -> None:
    c_opt = np.array([120.0, 120.0, 120.0, 120.0])
    c_agent = np.array([120.0, 150.0, 120.0 * (1 + 5e-7), 120.0])
    reached = np.array([True, True, True, False])
    np.testing.assert_allclose(cost_ratio(c_opt, c_agent, reached), [100.0, 80.0, 100.0 / 1.0000005,
                                                                     0.0])
    assert exact_match(c_opt, c_agent, reached).tolist() == [True, False, True, False]
    # 2e-6 relative is not an exact match.
    assert not exact_match([120.0], [120.0 * (1 + 2e-6)], [True])[0]


def test_failed_episode_with_infinite_cost_scores_zero() -> None:
    assert cost_ratio([60.0], [np.inf], [False])[0] == 0.0
    assert not exact_match([60.0], [np.nan], [True])[0]


def test_summary_by_hand() -> None:
    delta = [100.0] * 6 + [80.0, 50.0]
    ratio = [100.0] * 6 + [90.0, 70.0]
    s = summarize(delta, ratio, [True] * 6 + [False] * 2, [True] * 8)
    assert s["scenarios"] == 8
    assert s["delta_mean"] == pytest.approx(91.25)
    # population std: sqrt(mean((d - 91.25)^2)) = sqrt((6*8.75^2 + 11.25^2 + 41.25^2) / 8)
    assert s["delta_std"] == pytest.approx(np.sqrt((6 * 8.75**2 + 11.25**2 + 41.25**2) / 8))
    assert s["delta_min"] == 50.0
    assert s["cost_ratio_mean"] == pytest.approx(95.0)  # (600 + 90 + 70) / 8
    assert s["exact_match_rate"] == pytest.approx(75.0)
    assert s["success_rate"] == 100.0
    assert sum(s["delta_hist"]) == 8 and s["delta_hist"][-1] == 6
    assert len(s["delta_hist"]) == len(s["delta_hist_edges"]) - 1 == 20


def test_summary_of_nothing_is_an_error() -> None:
    with pytest.raises(ValueError):
        summarize([], [], [], [])


def test_histogram_puts_100_in_the_last_bin() -> None:
    assert delta_histogram([100.0, 95.0, 94.9, 0.0]) == [1] + [0] * 17 + [1, 2]


def test_missed_thresholds_names_each_figure() -> None:
    summary = {"delta_mean": 98.9, "success_rate": 99.0, "exact_match_rate": 95.0}
    missed = missed_thresholds(summary, {"delta_mean": 99.0, "success_rate": 99.0,
                                         "exact_match_rate": 96.0})
    assert missed == ["delta_mean 98.9 < 99", "exact_match_rate 95 < 96"]


def test_sharp_turn_rate() -> None:
    assert sharp_turn_rate([91.0, 30.0, 89.0, 120.0, 0.0]) == pytest.approx(40.0)
    assert sharp_turn_rate([]) == 0.0


@given(st.lists(st.tuples(st.integers(2, 60), st.integers(0, 40), st.booleans()),
                min_size=1, max_size=50))
def test_delta_in_0_100_and_100_iff_not_longer(rows: list[tuple[int, int, bool]]) -> None:
    n_opt = np.array([r[0] for r in rows])
    n_agent = n_opt + np.array([r[1] for r in rows])
    reached = np.array([r[2] for r in rows])
    delta = success_coefficient(n_opt, n_agent, reached)
    assert ((delta >= 0) & (delta <= 100)).all()
    assert ((delta == 100) == (reached & (n_agent == n_opt))).all()
    s = summarize(delta, delta, reached, reached)
    assert s["delta_min"] <= s["delta_mean"] <= 100.0
    assert s["delta_std"] >= 0


@given(st.floats(1.0, 1e4), st.floats(1.0, 3.0))
def test_cost_ratio_at_most_100_when_agent_not_cheaper(c_opt: float, factor: float) -> None:
    ratio = cost_ratio([c_opt], [c_opt * factor], [True])[0]
    assert 0 < ratio <= 100.0 + 1e-9
    assert exact_match([c_opt], [c_opt * factor], [True])[0] == (factor - 1 <= 1e-6)
