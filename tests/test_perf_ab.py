"""nvs-perf's costs in reference units: per-cell columns, the A/B verdict, a bad revision."""

from __future__ import annotations

import numpy as np
import pytest

from nvsbench.bench.perf import ab as perf_ab
from nvsbench.bench.perf import cli as perf
from nvsbench.bench.stats.verdicts import MIN_PAIRS


def test_reference_columns_divide_each_round_by_its_own_reference():
    # the machine slows down 2x in round 2: step and reference alike, the units do not move
    times = [0.010, 0.020, 0.010]
    refs = [(0.002, 0.002), (0.004, 0.002), (0.002, 0.002)]
    cols = perf.reference_columns(times, refs, threads=1)
    assert cols["step_ref_units"] == pytest.approx(5.0)
    assert cols["step_ref_units_ci"] == "[5, 5]"
    assert cols["step_idle_ms"] == pytest.approx(1000 * 5.0 * 0.002)
    assert perf.reference_columns(times, None) == {}


def test_ab_verdict_pairs_rounds_and_needs_enough_of_them():
    rng = np.random.default_rng(0)
    load = np.exp(rng.normal(0, 0.3, 12))  # round-to-round load, shared by both sides
    a = 5.0 * load * np.exp(rng.normal(0, 0.01, 12))
    v = perf_ab.ab_verdict(a, 1.5 * a)
    assert v["ratio"] == pytest.approx(1.5) and v["verdict"] == "faster" and v["n"] == 12
    v = perf_ab.ab_verdict(a, a / 1.2)
    assert v["ratio"] == pytest.approx(1 / 1.2) and v["verdict"] == "slower"
    v = perf_ab.ab_verdict(a, a * np.exp(rng.normal(0, 0.01, 12)))
    assert v["low"] < 1 < v["high"] and v["verdict"] == "no significant difference"
    few = perf_ab.ab_verdict(a[: MIN_PAIRS - 1], 2 * a[: MIN_PAIRS - 1])
    assert few["verdict"] == f"too few rounds ({MIN_PAIRS - 1} < {MIN_PAIRS})"


def test_an_unknown_revision_is_one_line_and_exit_2(tmp_path, capsys):
    rc = perf.main(
        ["--ab", "no-such-rev-xyz", "--scene", "lego_brick", "--cache-dir", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "--ab 'no-such-rev-xyz'" in err and len(err.strip().splitlines()) == 1
