"""Statistics of a benchmark study, recomputed from the raw samples of a results file.

The C++ tool (``bench::summarize`` in tools/bench.cpp) writes a median and a 95% confidence
interval for every series; this module computes the same numbers independently so that the
report and the schema checker can verify them, and adds what the C++ side does not: a normality
test per series and a bootstrap CI for the ratio of two medians.

Median CI (Le Boudec, "Performance Evaluation of Computer and Communication Systems", 2010,
Theorem 2.1 and its normal approximation): with the n samples sorted, the 95% CI of the median
runs from the sample of 1-based rank ``floor((n - 1.96 sqrt(n)) / 2)`` to the one of rank
``ceil(1 + (n + 1.96 sqrt(n)) / 2)``. It assumes only that the samples are independent and
identically distributed, not that they are normal. For n = 50 the ranks are 18 and 33.

Small n: for n <= 7 those ranks fall outside 1..n (the formula gives rank 0 or n + 1), so the
interval reported is min..max and ``ci_exact`` is False. (For n = 6 and 7 min..max does cover the
median with at least 95% probability, but it is not the interval the formula names; for n <= 5
no order-statistic interval reaches 95%.) For n = 0 every value is 0 and ``ci_exact`` is True,
as in the C++ code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Sequence

import numpy as np

Z95 = 1.96


@dataclass
class Summary:
    """A series' median and 95% CI, the same fields as a results file's stats object."""

    median: float = 0.0
    ci_low: float = 0.0
    ci_high: float = 0.0
    n: int = 0
    ci_exact: bool = True
    samples: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"median": self.median, "ci_low": self.ci_low, "ci_high": self.ci_high,
                "n": self.n, "ci_exact": self.ci_exact, "samples": list(self.samples)}


def median_ci_ranks(n: int) -> tuple[int, int]:
    """The 1-based ranks (lower, upper) of Le Boudec's 95% median CI; may fall outside 1..n."""
    half = Z95 * math.sqrt(n)
    return math.floor((n - half) / 2.0), math.ceil(1.0 + (n + half) / 2.0)


def median(samples: Sequence[float]) -> float:
    """The median as the C++ tool computes it: the middle sample, or the mean of the two middle ones."""
    v = sorted(float(x) for x in samples)
    n = len(v)
    if n == 0:
        return 0.0
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def summarize(samples: Iterable[float]) -> Summary:
    """Median and 95% CI of a series, bit for bit what ``bench::summarize`` writes."""
    raw = [float(x) for x in samples]
    s = Summary(n=len(raw), samples=raw)
    if not raw:
        return s
    v = sorted(raw)
    n = len(v)
    s.median = median(v)
    lo, hi = median_ci_ranks(n)
    if lo >= 1 and hi <= n:
        s.ci_low, s.ci_high = v[lo - 1], v[hi - 1]
    else:
        s.ci_low, s.ci_high, s.ci_exact = v[0], v[-1], False
    return s


def shapiro_p(samples: Sequence[float]) -> float | None:
    """Shapiro-Wilk p-value of a series: small p says the samples are not normal, which is why
    the study reports medians with distribution-free CIs. None when the test is undefined
    (n < 3, or all samples equal)."""
    x = np.asarray(samples, dtype=float)
    if x.size < 3 or not np.all(np.isfinite(x)) or np.ptp(x) == 0:
        return None
    from scipy import stats as sps

    return float(sps.shapiro(x).pvalue)


def bootstrap_ratio_ci(a: Sequence[float], b: Sequence[float], resamples: int = 10_000, seed: int = 12345,
                       level: float = 0.95) -> tuple[float, float, float]:
    """Ratio median(a) / median(b) with a percentile-bootstrap CI (seeded, so reports are stable).

    Each resample draws both series independently with replacement; the CI is the
    (1 - level)/2 and (1 + level)/2 quantiles of the resampled ratios. Returns (ratio, low, high);
    NaNs when either series is empty or the denominator's median is 0.
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.size == 0 or y.size == 0 or median(y) == 0:
        return math.nan, math.nan, math.nan
    ratio = median(x) / median(y)
    rng = np.random.default_rng(seed)
    mx = np.median(x[rng.integers(0, x.size, size=(resamples, x.size))], axis=1)
    my = np.median(y[rng.integers(0, y.size, size=(resamples, y.size))], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = mx / my
    r = r[np.isfinite(r)]
    if r.size == 0:
        return ratio, math.nan, math.nan
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(r, [alpha, 1.0 - alpha])
    return ratio, float(lo), float(hi)


# ---- pulling series out of results files -------------------------------------------------------

@dataclass
class Series:
    """One measured series of a results file: its record, which statistic, and the samples."""

    kind: str          # "build" or "trace"
    metric: str        # "total_ms", "stages_ms.<stage>", "ms" or "mrays_per_s"
    record: dict
    stats: dict
    device: str = ""
    source: str = ""

    @property
    def samples(self) -> list[float]:
        return list(self.stats.get("samples", []))

    def label(self) -> str:
        r = self.record
        if self.kind == "build":
            parts = [r.get("scene", "?"), r.get("builder", "?")]
            if r.get("variant"):
                parts.append(r["variant"])
            parts.append(f"{r.get('key_bits', '?')}-bit")
            if r.get("block_count"):
                parts.append(f"{r['block_count']} blocks")
        else:
            parts = [r.get("scene", "?"), r.get("ray_type", "?"), r.get("kernel", r.get("peer", "?")),
                     r.get("mode", "?")]
        if r.get("peer"):
            parts.insert(0, f"[{r['peer']}]")
        return " ".join(str(p) for p in parts) + f" {self.metric}"


def device_name(results: dict) -> str:
    return str(results.get("meta", {}).get("device", {}).get("name", "?"))


def iter_series(results: dict, kind: str | None = None, metric: str | None = None, source: str = "",
                **where) -> Iterator[Series]:
    """Every stats object of a results file as a Series, optionally only of one kind
    ("build"/"trace"), one metric ("total_ms", "stages_ms.sort", "mrays_per_s", ...) and records
    whose fields equal the keyword arguments (e.g. scene="conference", ray_type="ao")."""
    dev = device_name(results)
    for k in ("build", "trace"):
        if kind and k != kind:
            continue
        for rec in results.get(k, []):
            if any(rec.get(f) != v for f, v in where.items()):
                continue
            if k == "build":
                found = [("total_ms", rec.get("total_ms"))]
                found += [(f"stages_ms.{name}", st) for name, st in rec.get("stages_ms", {}).items()]
            else:
                found = [("ms", rec.get("ms")), ("mrays_per_s", rec.get("mrays_per_s"))]
            for m, st in found:
                if st is None or (metric and m != metric):
                    continue
                yield Series(k, m, rec, st, dev, source)


def series(results: dict, kind: str, metric: str, **where) -> list[float]:
    """The samples of the one series that matches (ValueError when none or several match)."""
    found = list(iter_series(results, kind, metric, **where))
    if len(found) != 1:
        raise ValueError(f"{len(found)} {kind} series match {metric} {where}")
    return found[0].samples
