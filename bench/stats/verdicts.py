"""Verdicts from records: PSNR at a training time (from anytime curves) and paired comparisons
with bootstrap confidence intervals.

Paired comparisons pair two configurations' per-view PSNRs by (seed, test view): both saw the
same views and trained with the same seeds, so the view-to-view spread (some views are simply
harder) cancels in the differences, which a comparison of two means would not see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95
# Bootstrap resamples: enough for stable 95 % interval ends at these sample sizes (tens of pairs).
N_RESAMPLES = 4999
# Fixed, so that a report regenerated from the same records prints the same intervals.
BOOTSTRAP_SEED = 0
BETTER, WORSE, NO_DIFFERENCE = "better", "worse", "no significant difference"
# Fewer (view, seed) pairs than this give an interval too unstable to call (the smoke budget's 2
# test views): the verdict says so instead.
MIN_PAIRS = 5


# --- PSNR at a training time ---


def psnr_at_time(curve: list[dict] | None, t: float) -> tuple[float | None, str]:
    """PSNR of the last checkpoint at or before ``t`` training seconds, and why there is none.

    Returns ``(psnr, "")``, or ``(None, reason)`` when the curve cannot say: no curve, a cell
    that never trained ``t`` seconds (it stopped earlier: its schedule ended or a time limit),
    or ``t`` before the first checkpoint. Never extrapolates.
    """
    if not curve:
        return None, "no curve"
    last = curve[-1]
    if last["train_s"] < t:
        return None, f"trained only {last['train_s']:.1f} s"
    before = [p for p in curve if p["train_s"] <= t]
    if not before:
        return None, f"before first checkpoint ({curve[0]['train_s']:.1f} s)"
    return float(before[-1]["psnr"]), ""


def late_gain(curve: list[dict] | None, frac: float = 0.5) -> tuple[float | None, int | None]:
    """How much a run was still improving when its budget ended: PSNR at the last checkpoint
    minus PSNR at the last checkpoint at or before ``frac`` of its steps, and that step.
    ``(None, None)`` without a curve or without a checkpoint that early."""
    if not curve:
        return None, None
    last = curve[-1]
    early = [p for p in curve if p["step"] <= frac * last["step"]]
    if not early:
        return None, None
    return float(last["psnr"] - early[-1]["psnr"]), int(early[-1]["step"])


def at_time_cell(curves: list[list[dict] | None], t: float) -> str:
    """One table entry: the mean over seeds of PSNR at ``t`` (± std when several), or the
    first reason a seed's curve cannot say."""
    values = []
    for curve in curves:
        v, why = psnr_at_time(curve, t)
        if v is None:
            return why
        values.append(v)
    return mean_pm_std(values)


def mean_pm_std(values, fmt: str = ".2f") -> str:
    """``mean`` for one value, ``mean ± std`` (sample standard deviation) for several."""
    values = [float(v) for v in values]
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{np.mean(values):{fmt}} ± {np.std(values, ddof=1):{fmt}}"


# --- Paired comparisons ---


@dataclass
class Comparison:
    mean: float  # mean difference a - b
    low: float  # confidence interval of the mean difference
    high: float
    n: int  # pairs (views x seeds)

    @property
    def verdict(self) -> str:
        if self.n < MIN_PAIRS:
            return f"too few views × seeds ({self.n} < {MIN_PAIRS})"
        if self.low > 0:
            return BETTER
        if self.high < 0:
            return WORSE
        return NO_DIFFERENCE


def lower_is_better_verdict(c: Comparison) -> str:
    """The verdict on A of a comparison of A − B in a figure where lower is better (depth
    error, floaters): better where the interval lies below 0."""
    return {BETTER: WORSE, WORSE: BETTER}.get(c.verdict, c.verdict)


def compare(a, b, paired: bool = True, confidence: float = CONFIDENCE) -> Comparison:
    """Mean of ``a - b`` with a bootstrap confidence interval (``scipy.stats.bootstrap``, BCa).

    Args:
        a, b: ``[n]`` per-(view, seed) PSNRs; with ``paired`` the i-th entries belong together
            (resampled as pairs), else the two samples are resampled independently and the
            difference of their means is bootstrapped.

    All differences equal (e.g. identical inputs) leaves nothing to resample: the interval is
    that one value.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if paired and a.shape != b.shape:
        raise ValueError(f"paired comparison needs equal lengths, got {a.shape} and {b.shape}")
    mean = float(np.mean(a) - np.mean(b))
    spread = np.ptp(a - b) if paired else max(np.ptp(a), np.ptp(b))
    if a.size < 2 or spread == 0.0:
        return Comparison(mean, mean, mean, int(a.size))
    if paired:

        def statistic(x, y, axis=-1):
            return np.mean(x - y, axis=axis)

    else:

        def statistic(x, y, axis=-1):
            return np.mean(x, axis=axis) - np.mean(y, axis=axis)

    def interval(method: str) -> tuple[float, float]:
        res = stats.bootstrap(
            (a, b),
            statistic,
            paired=paired,
            vectorized=True,
            confidence_level=confidence,
            n_resamples=N_RESAMPLES,
            method=method,
            random_state=np.random.default_rng(BOOTSTRAP_SEED),
        )
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    low, high = interval("BCa")
    if not (math.isfinite(low) and math.isfinite(high)):  # BCa undefined here: percentile
        low, high = interval("percentile")
    return Comparison(mean, low, high, int(a.size))


def paired_samples(a: dict, b: dict) -> tuple[np.ndarray, np.ndarray]:
    """Two ``{(seed, view): psnr}`` maps → aligned arrays over the keys both have."""
    keys = sorted(set(a) & set(b))
    return np.array([a[k] for k in keys]), np.array([b[k] for k in keys])


# --- Which pairs a report compares ---

KEYS = ("field", "integrator")


def method_pairs(frame: pd.DataFrame):
    """Every pair of integrators on one field and every pair of fields on one integrator, in
    a fixed order: yields ``(same, value, a_name, b_name, group)`` with ``same`` the shared key
    column, ``value`` its value and ``group`` the rows of ``frame`` that share it."""
    for same, other in (KEYS, KEYS[::-1]):
        for value, g in frame.groupby(same):
            names = sorted(g[other].unique())
            for i, a_name in enumerate(names):
                for b_name in names[i + 1 :]:
                    yield same, value, a_name, b_name, g


def pairs_table(rows: list[dict]) -> str | None:
    """Rows of :func:`method_pairs` comparisons as one markdown table (``None`` for none): both
    key columns first (one integrator, or one field, gives rows of only one kind: the other
    column empty), then the rest in the rows' order."""
    if not rows:
        return None
    t = pd.DataFrame(rows)
    t = t.reindex(columns=[*KEYS] + [c for c in t.columns if c not in KEYS])
    return t.astype(object).fillna("").to_markdown(index=False, disable_numparse=True)
