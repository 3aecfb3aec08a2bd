"""grove_study.stats against known values, scipy, and the C++ rule it must match."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest
from scipy import stats as sps

from grove_study import stats


def test_ranks_n50():
    # floor((50 - 1.96 sqrt(50)) / 2) = floor(18.07) = 18; ceil(1 + (50 + 13.86) / 2) = ceil(32.93) = 33
    assert stats.median_ci_ranks(50) == (18, 33)


@pytest.mark.parametrize("n, lo, hi", [(8, 1, 8), (9, 1, 9), (10, 1, 10), (20, 5, 16), (100, 40, 61)])
def test_ranks_known(n, lo, hi):
    assert stats.median_ci_ranks(n) == (lo, hi)


def test_ranks_in_range_exactly_from_n8():
    for n in range(1, 2000):
        lo, hi = stats.median_ci_ranks(n)
        assert (1 <= lo and hi <= n) == (n >= 8), n


def test_summary_n50_uses_ranks_18_and_33():
    samples = [float(x) for x in range(1, 51)]
    random.Random(1).shuffle(samples)
    s = stats.summarize(samples)
    assert s.median == 25.5
    assert (s.ci_low, s.ci_high, s.ci_exact, s.n) == (18.0, 33.0, True, 50)
    assert s.samples == samples  # in run order, not sorted


@pytest.mark.parametrize("n", range(1, 8))
def test_small_n_is_min_max_and_flagged(n):
    samples = [3.0 * k + 1 for k in range(n)][::-1]
    s = stats.summarize(samples)
    assert (s.ci_low, s.ci_high) == (1.0, 3.0 * (n - 1) + 1)
    assert s.ci_exact is False
    assert s.ci_low <= s.median <= s.ci_high


def test_n8_is_exact():
    s = stats.summarize([5, 1, 7, 3, 2, 8, 6, 4])
    assert (s.median, s.ci_low, s.ci_high, s.ci_exact) == (4.5, 1.0, 8.0, True)


def test_empty():
    s = stats.summarize([])
    assert (s.median, s.ci_low, s.ci_high, s.n, s.ci_exact) == (0.0, 0.0, 0.0, 0, True)


def test_median_odd_even():
    assert stats.median([3, 1, 2]) == 2
    assert stats.median([4, 1, 3, 2]) == 2.5


def test_shapiro_matches_scipy():
    x = np.random.default_rng(7).normal(10, 2, size=40)
    assert stats.shapiro_p(x) == pytest.approx(sps.shapiro(x).pvalue, rel=1e-12)
    assert stats.shapiro_p(x) > 0.05
    skewed = np.random.default_rng(7).exponential(1, size=50) ** 3
    assert stats.shapiro_p(skewed) < 1e-3


def test_shapiro_undefined():
    assert stats.shapiro_p([1.0, 2.0]) is None
    assert stats.shapiro_p([2.0, 2.0, 2.0, 2.0]) is None


def test_bootstrap_ratio_contains_true_ratio():
    rng = np.random.default_rng(3)
    a = rng.lognormal(math.log(300.0), 0.05, size=50)   # true median 300
    b = rng.lognormal(math.log(200.0), 0.05, size=50)   # true median 200
    ratio, lo, hi = stats.bootstrap_ratio_ci(a, b)
    assert lo < 1.5 < hi
    assert lo <= ratio <= hi
    assert hi - lo < 0.1
    assert stats.bootstrap_ratio_ci(a, b) == (ratio, lo, hi)  # seeded: the same CI every time


def test_bootstrap_ratio_degenerate():
    assert all(math.isnan(v) for v in stats.bootstrap_ratio_ci([], [1.0]))
    assert all(math.isnan(v) for v in stats.bootstrap_ratio_ci([1.0], [0.0, 0.0]))


def test_series_helpers(fixture_doc):
    s = stats.series(fixture_doc, "trace", "mrays_per_s", scene="terrain:3000", ray_type="ao", kernel="stack",
                     mode="same")
    assert len(s) == 8
    build = list(stats.iter_series(fixture_doc, "build", "total_ms", builder="sah"))
    assert build and all(x.record["builder"] == "sah" for x in build)
    stages = {x.metric for x in stats.iter_series(fixture_doc, "build", scene="terrain:3000")}
    assert {"total_ms", "stages_ms.morton", "stages_ms.sort"} <= stages
    with pytest.raises(ValueError):
        stats.series(fixture_doc, "trace", "mrays_per_s", scene="terrain:3000")


def test_fixture_matches_cpp_summaries(fixture_doc):
    """The C++ tool wrote these; Python must give the same numbers bit for bit."""
    count = 0
    for s in stats.iter_series(fixture_doc):
        want = stats.summarize(s.samples)
        assert (s.stats["median"], s.stats["ci_low"], s.stats["ci_high"], s.stats["ci_exact"]) == \
            (want.median, want.ci_low, want.ci_high, want.ci_exact), s.label()
        count += 1
    assert count > 100
    assert any(not s.stats["ci_exact"] for s in stats.iter_series(fixture_doc))  # the small-n part
