"""PSNR at a training time from curves; paired bootstrap comparisons and their verdicts."""

from __future__ import annotations

import numpy as np
from scipy import stats
from test_report import make_record

from nvsbench.bench.report import writer as report
from nvsbench.bench.stats import verdicts as V

# A cell trained 12 s, checkpoints at 1, 3, 9 and 12 s; one stopped early at 4 s.
CURVE = [
    {"step": 1, "train_s": 1.0, "psnr": 10.0},
    {"step": 4, "train_s": 3.0, "psnr": 14.0},
    {"step": 16, "train_s": 9.0, "psnr": 18.0},
    {"step": 24, "train_s": 12.0, "psnr": 19.0},
]
STOPPED = CURVE[:2] + [{"step": 6, "train_s": 4.0, "psnr": 15.0}]


def test_psnr_at_time_is_the_last_checkpoint_at_or_before_t():
    assert V.psnr_at_time(CURVE, 3.0) == (14.0, "")  # exactly at a checkpoint
    assert V.psnr_at_time(CURVE, 8.99) == (14.0, "")  # never the next one
    assert V.psnr_at_time(CURVE, 10.0) == (18.0, "")
    assert V.psnr_at_time(CURVE, 12.0) == (19.0, "")
    value, why = V.psnr_at_time(STOPPED, 10.0)
    assert value is None and why == "trained only 4.0 s"  # it finished early: no failure
    value, why = V.psnr_at_time(CURVE, 0.5)
    assert value is None and "before first checkpoint" in why
    assert V.psnr_at_time(None, 1.0) == (None, "no curve")
    # over seeds: mean ± sample std; one seed that cannot say makes the entry say why
    assert V.at_time_cell([CURVE, CURVE], 10.0) == "18.00 ± 0.00"
    assert V.at_time_cell([CURVE, STOPPED], 10.0).startswith("trained only")


def test_late_gain_is_the_second_half_of_the_steps():
    # 24 steps: the last checkpoint at or before step 12 is step 4 (14 dB); the end is 19 dB
    assert V.late_gain(CURVE) == (5.0, 4)
    assert V.late_gain(CURVE, frac=0.7) == (1.0, 16)  # step 16 <= 0.7 * 24
    assert V.late_gain(None) == (None, None)
    assert V.late_gain([{"step": 10, "train_s": 1.0, "psnr": 20.0}]) == (None, None)


def test_identical_views_give_no_significant_difference():
    a = np.array([20.1, 25.3, 18.7, 22.0, 30.2, 19.9])
    c = V.compare(a, a.copy())
    assert c.low <= 0.0 <= c.high and c.mean == 0.0
    assert c.verdict == V.NO_DIFFERENCE


def test_a_one_db_shift_on_every_view_is_better_and_minus_one_is_worse():
    rng = np.random.default_rng(3)
    b = rng.uniform(15, 30, size=25)
    assert V.compare(b + 1.0, b).verdict == V.BETTER
    assert V.compare(b - 1.0, b).verdict == V.WORSE
    # with per-view noise around the shift, too
    c = V.compare(b + 1.0 + rng.normal(0, 0.2, 25), b)
    assert c.verdict == V.BETTER and c.low < 1.0 < c.high


def test_pairing_matters():
    """Views differ by several dB, A beats B by 0.3 dB on each: the paired interval excludes 0,
    the unpaired one (two independent samples) does not."""
    rng = np.random.default_rng(0)
    b = rng.uniform(15, 30, size=20)
    a = b + 0.3 + rng.normal(0, 0.05, 20)
    paired, unpaired = V.compare(a, b), V.compare(a, b, paired=False)
    assert paired.verdict == V.BETTER
    assert unpaired.verdict == V.NO_DIFFERENCE and unpaired.low < 0 < unpaired.high
    assert paired.mean == unpaired.mean


def test_report_at_time_table_and_paired_section(tmp_path):
    results = tmp_path / "results"
    views = [20.0, 24.0, 18.0, 26.0]
    for seed in (0, 1):
        make_record(results, "nerf", "quadrature", 22.0, seed=seed, curve=CURVE, per_view=views)
        make_record(
            results,
            "nerf",
            "ours_trapezoid",
            23.0,
            seed=seed,
            curve=STOPPED,
            per_view=[v + 1.0 for v in views],
        )
        make_record(results, "plenoxels", "quadrature", 22.0, seed=seed, per_view=views)
        make_record(results, "plenoxels", "ours_trapezoid", 22.0, seed=seed, per_view=views)
    out = tmp_path / "r.md"
    assert report.main([str(results), "-o", str(out), "--at-time", "3,10"]) == 0
    text = out.read_text()
    row = next(
        line
        for line in text.splitlines()
        if "| nerf" in line and "| ours_trapezoid" in line and "trained only" in line
    )
    assert "14.00 ± 0.00" in row and "trained only 4.0 s" in row
    assert "## Paired comparisons (95% CI)" in text
    sec = text[text.index("## Paired comparisons") :]
    # a triangular matrix per field (A down, B across): nerf's ours_trapezoid row, column
    # quadrature, is +1 dB and better (▲); plenoxels' is no significant difference (≈)
    nerf_m = sec[sec.index("field `nerf`:") :]
    header = next(line for line in nerf_m.splitlines() if line.startswith("| A \\ B"))
    assert header.split("|")[2].strip() == "quadrature"
    better = next(line for line in nerf_m.splitlines() if line.startswith("| ours_trapezoid"))
    assert "+1.00" in better and better.rstrip(" |").endswith("▲")
    plen_m = sec[sec.index("field `plenoxels`:") :]
    same = next(line for line in plen_m.splitlines() if line.startswith("| ours_trapezoid"))
    assert same.rstrip(" |").endswith("≈")
    assert "every entry pairs 8 views × seeds" in sec
    # the main table marks the plenoxels tie as within noise, not nerf's clear ranking
    pivot = text[text.index("PSNR, field × integrator") :]
    plen = next(line for line in pivot.splitlines() if line.startswith("| plenoxels"))
    nerf = next(line for line in pivot.splitlines() if line.startswith("| nerf"))
    # (the field's best is starred, the entry its CI cannot separate from the best marked ≈)
    assert plen.count("≈") == 1 and "≈" not in nerf
    assert "rest on that seed" not in text  # two seeds ran
    assert (out.parent / "r_files" / "toy_curves.png").stat().st_size > 0
    assert report.main([str(results), "-o", str(out), "--at-time", "ten"]) == 2


def test_four_pairs_are_too_few_to_call_and_five_give_a_verdict():
    """The smoke budget's few test views must not produce a verdict: fewer than 5 (view, seed)
    pairs say so; 5 pairs, every one 1 dB better, are called better."""
    b = np.array([20.0, 24.0, 18.0, 26.0, 22.0])
    four, five = V.compare(b[:4] + 1.0, b[:4]), V.compare(b + 1.0, b)
    assert (four.n, five.n) == (4, 5)
    assert four.low > 0  # the interval alone would say better ...
    assert four.verdict == "too few views × seeds (4 < 5)"  # ... but 4 pairs are too few
    assert five.verdict == V.BETTER
    assert V.Comparison(-1.0, -1.5, -0.5, 5).verdict == V.WORSE
    assert V.Comparison(-1.0, -1.5, -0.5, 4).verdict.startswith("too few")


def test_mean_pm_std_is_the_mean_and_the_sample_std():
    assert V.mean_pm_std([20.0]) == "20.00"
    assert V.mean_pm_std([1.0, 2.0, 3.0]) == "2.00 ± 1.00"  # sample std of 1, 2, 3 is 1
    assert V.mean_pm_std([18.5], fmt=".1f") == "18.5"


def test_two_pairs_resample_to_their_range():
    """With two pairs a resample's mean is the smaller, the mid or the larger difference (with
    chances 1/4, 1/2, 1/4): the 95 % interval is the two differences' range, not one value."""
    c = V.compare([1.0, 2.0], [0.0, 0.0])
    assert (c.mean, c.low, c.high, c.n) == (1.5, 1.0, 2.0, 2)
    one = V.compare([3.0], [1.0])
    assert (one.mean, one.low, one.high) == (2.0, 2.0, 2.0)


def test_the_interval_is_scipys_bca_at_the_documented_settings():
    """A skewed sample (one view far better), where BCa and percentile intervals differ: the
    interval is BCa with 4999 resamples and seed 0, as the docstring and the report say."""
    d = np.array([0.0] * 9 + [5.0])
    ref = stats.bootstrap(
        (d, np.zeros(10)),
        lambda x, y, axis=-1: np.mean(x - y, axis=axis),
        paired=True,
        vectorized=True,
        confidence_level=0.95,
        n_resamples=4999,
        method="BCa",
        random_state=np.random.default_rng(0),
    ).confidence_interval
    c = V.compare(d, np.zeros(10))
    assert (c.low, c.high) == (ref.low, ref.high)
    pct = stats.bootstrap(
        (d, np.zeros(10)),
        lambda x, y, axis=-1: np.mean(x - y, axis=axis),
        paired=True,
        vectorized=True,
        n_resamples=4999,
        method="percentile",
        random_state=np.random.default_rng(0),
    ).confidence_interval
    assert abs(pct.high - ref.high) > 0.1  # the two methods are told apart here


def test_paired_samples_keep_only_the_shared_keys_in_order():
    a = {(0, 2): 20.0, (0, 0): 21.0, (1, 0): 22.0}
    b = {(0, 0): 19.0, (0, 2): 18.0, (2, 0): 30.0}
    x, y = V.paired_samples(a, b)
    assert x.tolist() == [21.0, 20.0] and y.tolist() == [19.0, 18.0]  # keys (0, 0), (0, 2)
