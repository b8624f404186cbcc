"""nvs-perf's costs in reference units: per-cell columns; the A/B: its verdict and exit status
(pure functions on synthetic rounds), its arguments, a bad revision."""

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


def _rounds(n=12, seed=0):
    """Synthetic step seconds of paired rounds: a round-to-round load both sides share, and a
    little noise of their own."""
    rng = np.random.default_rng(seed)
    load = np.exp(rng.normal(0, 0.3, n))
    return 0.2 * load * np.exp(rng.normal(0, 0.01, n)), rng


def test_ab_verdict_is_tree_over_rev_paired_by_round():
    rev, rng = _rounds()

    def noise():
        return np.exp(rng.normal(0, 0.01, 12))

    v = perf_ab.ab_verdict(1.5 * rev * noise(), rev)  # the working tree 1.5x the revision's
    assert v["ratio"] == pytest.approx(1.5, rel=0.02) and v["n"] == 12
    assert v["verdict"] == perf_ab.SLOWER and v["why"] == ""
    assert 1 < v["low"] <= v["ratio"] <= v["high"]
    v = perf_ab.ab_verdict(rev / 1.2 * noise(), rev)
    assert v["ratio"] == pytest.approx(1 / 1.2, rel=0.02) and v["verdict"] == perf_ab.FASTER
    assert v["high"] < 1
    # a 5 % slowdown under a load that moves each round by 30 %: pairing still sees it
    v = perf_ab.ab_verdict(1.05 * rev * noise(), rev)
    assert v["verdict"] == perf_ab.SLOWER and v["low"] > 1.0
    # (the load alone moves the rounds far more than 5 %)
    assert np.ptp(np.log(rev)) > 0.5


def test_ab_verdict_cannot_tell_when_the_interval_holds_1_or_rounds_are_few():
    rev, rng = _rounds()
    v = perf_ab.ab_verdict(rev * np.exp(rng.normal(0, 0.01, 12)), rev)
    assert v["low"] < 1 < v["high"]
    assert v["verdict"] == perf_ab.CANNOT_TELL and v["why"] == "the interval holds 1"
    few = perf_ab.ab_verdict(
        2 * rev[: MIN_PAIRS - 1] * [1.0, 1.01, 0.99, 1.0], rev[: MIN_PAIRS - 1]
    )
    assert few["verdict"] == perf_ab.CANNOT_TELL
    assert few["why"] == f"too few rounds ({MIN_PAIRS - 1} < {MIN_PAIRS})"
    # the default number of rounds is enough for a verdict
    assert perf_ab.AB_ROUNDS >= MIN_PAIRS
    n = perf_ab.AB_ROUNDS
    slower = 2 * rev[:n] * np.exp(rng.normal(0, 0.01, n))
    assert perf_ab.ab_verdict(slower, rev[:n])["verdict"] == perf_ab.SLOWER


def test_exit_code_is_set_by_a_slower_cell_then_by_a_failed_one():
    S, F, C = perf_ab.SLOWER, perf_ab.FASTER, perf_ab.CANNOT_TELL
    assert perf_ab.exit_code([F, C, C]) == 0
    assert perf_ab.exit_code([]) == 0
    assert perf_ab.exit_code([F, S, C]) == perf_ab.SLOWER_EXIT
    assert perf_ab.exit_code([F, C], failed=1) == 1
    assert perf_ab.exit_code([S], failed=2) == perf_ab.SLOWER_EXIT
    assert perf_ab.SLOWER_EXIT not in (0, 1, 2)  # 1: a failed cell, 2: a misused argument


def test_ab_line_names_the_cell_ratio_interval_and_verdict():
    rev, _ = _rounds()
    wall = perf_ab.ab_verdict(1.5 * rev * np.exp(np.linspace(-0.01, 0.01, 12)), rev)
    line = perf_ab.ab_line("ours_grid x ours_unbiased", wall, wall, (300.0, 200.0))
    assert "ours_grid x ours_unbiased" in line and "1.500 [" in line
    assert line.split("]")[1].split()[0] == "slower" and "300.0 vs 200.0 ms/step" in line
    few = perf_ab.ab_verdict(rev[:3] * [1.0, 1.01, 0.99], rev[:3])
    assert "cannot tell (too few rounds (3 < 5))" in perf_ab.ab_line("c", few, None, (1, 1))


def test_a_workers_error_is_its_exception_line():
    hydra = (
        "Traceback (most recent call last):\n  File ...\n"
        "hydra.errors.MissingConfigException: In 'bench': Could not find 'integrator/splat'\n"
        "\nAvailable options in 'integrator':\n\tquadrature\nConfig search path:\n"
        "\tprovider=schema, path=structured://\n"
    )
    assert perf_ab.last_error(hydra).endswith("Could not find 'integrator/splat'")
    assert perf_ab.last_error("  ...\nValueError: bad\n") == "ValueError: bad"
    assert perf_ab.last_error("killed\n") == "killed"
    assert perf_ab.last_error("") == "no output"


def test_ab_cells_are_every_field_by_every_integrator():
    cells = perf_ab.ab_cells(["ours_grid", "nerf"], ["quadrature", "ours_unbiased"])
    assert [(f, i) for f, i, _ in cells] == [
        ("ours_grid", "quadrature"),
        ("ours_grid", "ours_unbiased"),
        ("nerf", "quadrature"),
        ("nerf", "ours_unbiased"),
    ]
    assert all(why is None for *_, why in cells)
    # an image rasteriser is timed (a step is a view); a pair that cannot run says why
    ((*_, why),) = perf_ab.ab_cells(["gaussians"], ["splat"])
    assert why is None
    ((*_, why),) = perf_ab.ab_cells(["nerf"], ["splat"])
    assert why is not None and "splat" in why


def test_ab_arguments_need_no_baseline_and_default_to_enough_rounds(monkeypatch, tmp_path):
    seen = {}

    def fake_run_ab(a, device):
        seen.update(vars(a))
        return perf_ab.SLOWER_EXIT

    monkeypatch.setattr(perf_ab, "run_ab", fake_run_ab)
    args = ["--ab", "HEAD", "--fields", "ours_grid,plenoxels", "--integrators", "ours_unbiased"]
    rc = perf.main([*args, "--cache-dir", str(tmp_path), "-o", str(tmp_path)])
    assert rc == perf_ab.SLOWER_EXIT  # run_ab's status is nvs-perf's
    assert seen["repeats"] == perf_ab.AB_ROUNDS and seen["fields"] == "ours_grid,plenoxels"
    rc = perf.main([*args, "--repeats", "7", "--cache-dir", str(tmp_path), "-o", str(tmp_path)])
    assert rc == perf_ab.SLOWER_EXIT and seen["repeats"] == 7


def test_tables_still_check_the_baseline(tmp_path, capsys):
    rc = perf.main(["--integrators", "ours_unbiased", "--cache-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "--baseline" in err and len(err.strip().splitlines()) == 1


def test_help_documents_the_exit_statuses(capsys):
    with pytest.raises(SystemExit):
        perf.main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "exit status" in out and "3 when a cell of the working tree is slower" in out


def test_an_unknown_revision_is_one_line_and_exit_2(tmp_path, capsys):
    rc = perf.main(
        ["--ab", "no-such-rev-xyz", "--scene", "lego_brick", "--cache-dir", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "--ab 'no-such-rev-xyz'" in err and len(err.strip().splitlines()) == 1


def test_ab_env_gives_revs_side_its_variables_and_refuses_a_malformed_pair(
    monkeypatch, tmp_path, capsys
):
    assert perf_ab.ab_environment(["OMP_WAIT_POLICY=ACTIVE", "A=x=y", "EMPTY="]) == {
        "OMP_WAIT_POLICY": "ACTIVE",
        "A": "x=y",
        "EMPTY": "",
    }
    with pytest.raises(ValueError, match="KEY=VALUE"):
        perf_ab.ab_environment(["NOEQUALS"])
    seen = {}
    monkeypatch.setattr(perf_ab, "run_ab", lambda a, device: seen.update(vars(a)) or 0)
    common = ["--fields", "dvgo", "--cache-dir", str(tmp_path), "-o", str(tmp_path)]
    assert perf.main(["--ab", "HEAD", "--ab-env", "OMP_WAIT_POLICY=ACTIVE", *common]) == 0
    assert seen["ab_env"] == ["OMP_WAIT_POLICY=ACTIVE"]
    for bad, says in (
        (["--ab", "HEAD", "--ab-env", "=x"], "KEY=VALUE"),
        (["--ab-env", "K=V"], "--ab only"),
    ):
        rc = perf.main([*bad, *common])
        err = capsys.readouterr().err
        assert rc == 2 and says in err and len(err.strip().splitlines()) == 1, err
