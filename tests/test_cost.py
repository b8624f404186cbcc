"""The cost model on synthetic timings: load on the step and the reference cancels, load on the
step alone does not; the reference probe; costs read from curves."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nvsbench.bench.stats import cost

STEP_S, REF_S = 0.010, 0.004  # an idle step and an idle reference
STEPS, EVERY = 2000, 25  # a reference sample every 25 steps


def simulate(step_load, ref_load, noise: float = 0.0, seed: int = 0):
    """A synthetic run: step ``k`` takes ``STEP_S · step_load(k)`` wall seconds, a reference
    sample after every ``EVERY`` steps takes ``REF_S · ref_load(k)`` (× lognormal noise).
    Returns (train_s at the end, samples as [train_s, wall_s, cpu_s] rows)."""
    rng = np.random.default_rng(seed)
    t, samples = 0.0, []
    for k in range(STEPS):
        t += STEP_S * step_load(k)
        if (k + 1) % EVERY == 0:
            r = REF_S * ref_load(k) * float(np.exp(noise * rng.standard_normal()))
            samples.append([t, r, REF_S])
    return t, samples


IDLE_UNITS = STEPS * STEP_S / REF_S  # the run's cost on an idle machine


def units(train_s, samples):
    return float(cost.ref_units_at([train_s], [s[0] for s in samples], [s[1] for s in samples])[0])


def test_a_slow_down_of_step_and_reference_together_cancels():
    def load(k):  # idle, then 3x slower for the middle third, then 1.5x
        return 1.0 if k < 700 else 3.0 if k < 1400 else 1.5

    wall, samples = simulate(load, load)
    idle_wall, idle_samples = simulate(lambda k: 1.0, lambda k: 1.0)
    assert wall / idle_wall > 1.7  # the wall clock moved a lot ...
    assert units(wall, samples) == pytest.approx(IDLE_UNITS, rel=0.01)  # ... the cost did not
    assert units(idle_wall, idle_samples) == pytest.approx(IDLE_UNITS, rel=1e-9)


def test_a_slow_down_of_the_step_alone_shows_in_the_cost():
    wall, samples = simulate(lambda k: 2.0, lambda k: 1.0)
    assert units(wall, samples) == pytest.approx(2 * IDLE_UNITS, rel=1e-9)
    # and a slower reference alone makes the same steps look cheaper, by the same factor
    wall, samples = simulate(lambda k: 1.0, lambda k: 2.0)
    assert units(wall, samples) == pytest.approx(IDLE_UNITS / 2, rel=1e-9)


def test_noisy_reference_samples_stay_within_a_few_percent():
    def load(k):
        return 1.0 + (k // 400) % 2  # alternating 1x / 2x, in blocks of 400 steps

    wall, samples = simulate(load, load, noise=0.1, seed=3)
    assert units(wall, samples) == pytest.approx(IDLE_UNITS, rel=0.05)


def test_local_reference_ignores_one_outlier_in_a_window():
    assert cost.local_reference([1.0, 1.0, 9.0, 1.0, 1.0]).tolist() == [1.0] * 5
    assert cost.local_reference([1.0, 3.0]).tolist() == [2.0, 2.0]  # window clipped at the ends
    with pytest.raises(ValueError, match="reference samples"):
        cost.local_reference([1.0, 0.0])


def test_cumulative_cost_at_checkpoints_is_piecewise_exact():
    # samples at t = 1 (ref 1 s) and t = 3 (ref 2 s): the pieces split at t = 2
    got = cost.ref_units_at([0.0, 1.0, 2.0, 4.0], [1.0, 3.0], [1.0, 2.0], half_window=0)
    np.testing.assert_allclose(got, [0.0, 1.0, 2.0, 3.0])


def test_cell_cost_takes_the_idle_reference_from_the_median_cpu_time_per_thread():
    # a shared core: each 0.25 s of reference CPU took 0.5 s of wall time
    samples = [[1.0, 0.5, 0.25], [2.0, 0.5, 0.2]]
    cc = cost.cell_cost([1.0, 2.0], samples, calibration=[[0.4, 0.3]])
    assert cc.idle_reference_s == 0.25 and cc.median_reference_s == 0.5
    np.testing.assert_allclose(cc.ref_units, [2.0, 4.0])
    np.testing.assert_allclose(cc.idle_s, [0.5, 1.0])  # what the run would take idle
    two = cost.cell_cost([2.0], samples, calibration=[[0.4, 0.3]], threads=2)  # median 0.25
    assert two.idle_reference_s == 0.125
    with pytest.raises(ValueError, match="threads"):
        cost.idle_reference_s([0.1], threads=0)


def test_cost_replicates_bracket_the_estimate_and_collapse_without_noise():
    wall, samples = simulate(lambda k: 1.0, lambda k: 1.0)
    reps = cost.cost_replicates([wall], samples, 50, np.random.default_rng(0))
    np.testing.assert_allclose(reps, IDLE_UNITS)
    wall, samples = simulate(lambda k: 1.0, lambda k: 1.0, noise=0.2)
    reps = cost.cost_replicates([wall / 2, wall], samples, 200, np.random.default_rng(0))
    assert reps.shape == (200, 2) and np.all(reps[:, 0] < reps[:, 1])
    est = units(wall, samples)
    assert np.quantile(reps[:, 1], 0.02) < est < np.quantile(reps[:, 1], 0.98)
    assert reps[:, 1].std() > 0


def test_cost_to_target_and_psnr_at_cost_read_the_curve_without_extrapolating():
    curve = [
        {"step": 1, "train_s": 1.0, "psnr": 10.0, "ref_units": 100.0},
        {"step": 2, "train_s": 2.0, "psnr": 20.0, "ref_units": 200.0},
        {"step": 4, "train_s": 4.0, "psnr": 25.0, "ref_units": 400.0},
    ]
    assert cost.cost_to_target(curve, 20.0) == 200.0
    assert cost.cost_to_target(curve, 15.0) == 200.0
    assert cost.cost_to_target(curve, 30.0) is None
    assert cost.psnr_at_cost(curve, 300.0) == 22.5  # halfway from 20 to 25 dB
    assert cost.psnr_at_cost(curve, 400.0) == 25.0 and cost.psnr_at_cost(curve, 100.0) == 10.0
    assert cost.psnr_at_cost(curve, 50.0) is None  # before the first checkpoint
    assert cost.psnr_at_cost(curve, 500.0) is None  # never spent that much
    assert cost.psnr_at_cost([{"psnr": 1.0, "train_s": 1.0}], 0.5) is None  # an older record


def test_equal_cost_steps_scale_with_the_target():
    assert cost.equal_cost_steps(100, 1000.0, 2500.0) == 250
    assert cost.equal_cost_steps(100, 1000.0, 1.0) == 1
    with pytest.raises(ValueError, match="equal cost"):
        cost.equal_cost_steps(100, 0.0, 10.0)


def test_reference_probe_times_its_work_and_leaves_the_global_rng_alone():
    torch.manual_seed(7)
    want = torch.rand(3)
    torch.manual_seed(7)
    probe = cost.ReferenceProbe("cpu")
    wall, cpu = probe.sample()
    assert wall > 0 and cpu > 0 and probe.threads == torch.get_num_threads()
    assert torch.equal(torch.rand(3), want)
    # the same inputs every time: the work is fixed
    again = cost.ReferenceProbe("cpu")
    assert torch.equal(again.a, probe.a) and torch.equal(again.index, probe.index)


def test_the_unit_clock_is_cpu_time_at_one_thread_with_cpu_positions():
    four = [[1.0, 0.5, 0.25, 0.9]]
    assert cost.unit_clock(four, threads=1) == cost.CLOCK_CPU
    assert cost.unit_clock(four, threads=2) == cost.CLOCK_WALL  # spin-waiting: CPU no measure
    assert cost.unit_clock(four, threads=2, passive=True) == cost.CLOCK_CPU  # workers sleep
    assert cost.unit_clock([[1.0, 0.5, 0.25]], threads=1) == cost.CLOCK_WALL  # older record
    assert cost.unit_clock([[1.0, 0.5, 0.0, 0.9]], threads=1) == cost.CLOCK_WALL
    with pytest.raises(ValueError, match="unit clock"):
        cost.unit_series(four, "gpu")


def test_time_slicing_cancels_on_the_cpu_clock_where_the_wall_clock_carries_it():
    """A shared core: every wall time of the run (steps and reference) stretched by a varying
    factor, CPU times untouched, plus a cache-cold slow-down of 20 % on CPU time that hits the
    step and the reference alike. The CPU-clock units equal the idle run's; the wall-clock
    units cancel the time-slicing only as far as the rolling window follows it."""

    def run(slice_factor, cold):
        t = c = 0.0
        samples = []
        for k in range(STEPS):
            t += STEP_S * slice_factor(k) * cold
            c += STEP_S * cold
            if (k + 1) % EVERY == 0:
                r_cpu = REF_S * cold
                samples.append([t, r_cpu * slice_factor(k), r_cpu, c])
        return t, c, samples

    _, c_idle, s_idle = run(lambda k: 1.0, 1.0)
    idle = cost.cell_cost([0.0], s_idle, [], threads=1, cpu_times=[c_idle])
    # each step and each reference sample caught by a scheduler slice or not (1× or 3× wall)
    slices = np.random.default_rng(0).choice([1.0, 3.0], size=STEPS)
    wall, c_busy, s_busy = run(lambda k: float(slices[k]), 1.2)
    busy = cost.cell_cost([wall], s_busy, [], threads=1, cpu_times=[c_busy])
    assert idle.clock == busy.clock == cost.CLOCK_CPU
    assert idle.ref_units[-1] == pytest.approx(IDLE_UNITS, rel=1e-9)
    assert busy.ref_units[-1] == pytest.approx(IDLE_UNITS, rel=1e-9)
    on_wall = cost.cell_cost([wall], s_busy, [], threads=2, cpu_times=[c_busy])
    assert on_wall.clock == cost.CLOCK_WALL
    assert abs(on_wall.ref_units[-1] / IDLE_UNITS - 1) > 0.01  # 3 % off: it misses part of it
    # a slower step on the CPU clock (the step alone does twice the work) is not cancelled
    _, c_slow, s_slow = run(lambda k: 1.0, 1.0)
    slow = cost.cell_cost([0.0], s_slow, [], threads=1, cpu_times=[2 * c_slow])
    assert slow.ref_units[-1] == pytest.approx(2 * IDLE_UNITS, rel=1e-9)


def test_cpu_clock_replicates_read_cpu_positions():
    samples = [[k * 0.1, 0.004 * (1 + 0.1 * (k % 3)), 0.004, k * 0.05] for k in range(1, 41)]
    reps = cost.cost_replicates([2.0], samples, 100, np.random.default_rng(0), cost.CLOCK_CPU)
    est = cost.cell_cost([4.0], samples, [], threads=1, cpu_times=[2.0]).ref_units[-1]
    assert est == pytest.approx(2.0 / 0.004) and np.allclose(reps, est)  # constant CPU samples


def test_reference_timing_reports_medians():
    t = cost.reference_timing("cpu", n=5)
    assert t["samples"] == 5 and t["threads"] == torch.get_num_threads()
    assert 0 < t["wall_p10_ms"] <= t["wall_ms"] <= t["wall_p90_ms"] and t["cpu_ms"] > 0


def test_equal_time_idle_constant_at_more_threads(monkeypatch):
    from omegaconf import OmegaConf

    from nvsbench.bench.cell import budget as budget_module
    from nvsbench.bench.cell.budget import idle_reference_seconds

    def recs(threads, clock, values=(0.004, 0.005, 0.009)):
        return [
            {
                "status": "ok",
                "config": {"device": "cpu"},
                "cost": {
                    "reference": cost.REFERENCE_NAME,
                    "threads": threads,
                    "clock": clock,
                    "idle_reference_s": v,
                },
            }
            for v in values
        ]

    one, spun, slept = recs(1, "cpu"), recs(2, "wall"), recs(2, "cpu")
    assert idle_reference_seconds(one, "cpu", 1) == 0.005  # the folder's median
    given = OmegaConf.create({"idle_reference_ms": 6.5, "idle_reference_threads": 2})
    assert idle_reference_seconds(spun, "cpu", 2, given) == pytest.approx(0.0065)
    # spinning workers: only a constant for their thread count, named in the error
    with pytest.raises(ValueError, match="OMP_WAIT_POLICY=PASSIVE.*idle_reference_threads=2"):
        idle_reference_seconds(spun, "cpu", 2, OmegaConf.create({"idle_reference_ms": None}))
    at_one = OmegaConf.create({"idle_reference_ms": 7.0, "idle_reference_threads": 1})
    with pytest.raises(ValueError, match="spinning"):
        idle_reference_seconds(spun, "cpu", 2, at_one)
    # sleeping workers: their own median (CPU per thread), or the constant at another thread
    # count scaled by the reference's CPU time there over here, per thread
    assert idle_reference_seconds(slept, "cpu", 2) == 0.005
    monkeypatch.setattr(cost, "thread_scaling", lambda at, threads, device: 1.25)
    monkeypatch.setattr(budget_module, "waits_passively", lambda: True)
    assert idle_reference_seconds(slept, "cpu", 2, at_one) == pytest.approx(0.007 * 1.25 / 2)
    assert idle_reference_seconds(one, "cpu", 2, at_one) == pytest.approx(0.007 * 1.25 / 2)
    monkeypatch.setattr(budget_module, "waits_passively", lambda: False)
    with pytest.raises(ValueError, match="spinning OpenMP workers inflate"):
        idle_reference_seconds(slept, "cpu", 2, at_one)
    with pytest.raises(ValueError, match="no ok record at 2 torch threads"):
        idle_reference_seconds([], "cpu", 2)


def test_thread_scaling_measures_cpu_time_and_restores_the_thread_count():
    before = torch.get_num_threads()
    scale = cost.thread_scaling(1, 2, n=3)  # near 1 with sleeping workers
    assert math.isfinite(scale) and scale > 0
    assert torch.get_num_threads() == before
    assert cost.thread_scaling(1, 1, n=3) == 1.0
