"""The report's cost section: costs to a target, PSNR at equal cost, speed-ups with intervals."""

from __future__ import annotations

import json

import numpy as np
from records_helpers import PROTOCOL, record, write_record

from nvsbench.bench.records.results import write_json_atomic
from nvsbench.bench.report import cost as report_cost
from nvsbench.bench.report import writer as report

REF_S = 0.004


def cost_record(
    root, field, integrator, seed, step_s, *, with_cost=True, noise=0.02, noise_seed=0, threads=1
):
    """A record whose curve rises 10 → 30 dB over 100 steps of ``step_s`` seconds each, with a
    reference sample (``REF_S`` × noise) after every 10 steps."""
    rng = np.random.default_rng([seed, noise_seed])
    config = {"field": {"name": field}, "integrator": {"name": integrator}, "seed": seed}
    steps = [1, 10, 30, 100]
    samples = [
        [k * step_s, REF_S * float(np.exp(noise * rng.standard_normal())), REF_S, k * step_s]
        for k in range(10, 101, 10)
    ]
    times = [s * step_s for s in steps]
    units = report_cost.cost.ref_units_at(times, [s[0] for s in samples], [s[1] for s in samples])
    curve = [
        {"step": s, "train_s": t, "psnr": 10 + 20 * s / 100}
        | ({"ref_units": float(u), "idle_s": float(u) * REF_S, "cpu_s": t} if with_cost else {})
        for s, t, u in zip(steps, times, units, strict=True)
    ]
    rec = record(
        field,
        integrator,
        config,
        f"{field}-{integrator}-s{seed}",
        seed=seed,
        timing={"train_s": times[-1], "render_s_per_image": 0.01, "cpu_s": times[-1]},
        metrics={"psnr": 30.0, "ssim": 0.9},
        eval_counts={"color_evals_per_ray": 16, "density_evals_per_ray": 16},
        protocol=PROTOCOL,
        curve=curve,
    )
    if with_cost:
        rec["cost"] = {
            "samples": samples,
            "ref_units": float(units[-1]),
            "idle_s": float(units[-1]) * REF_S,
            "threads": threads,
            "clock": "wall",
            "idle_reference_s": REF_S,
        }
    write_record(root, rec)


def section(results, tmp_path) -> str:
    out, _, _ = report.write_report(results, tmp_path / "r.md")
    text = out.read_text()
    assert ("## Cost" in text) == (text.count("## Cost") == 1)
    return text[text.index("## Cost") :] if "## Cost" in text else ""


def test_a_twice_faster_integrator_is_called_faster_with_enough_seeds(tmp_path):
    results = tmp_path / "results"
    for seed in range(4):
        cost_record(results, "nerf", "quick", seed, step_s=0.01)
        cost_record(results, "nerf", "slow", seed, step_s=0.02)
    text = section(results, tmp_path)
    assert "target 30 dB" in text
    row = next(line for line in text.splitlines() if "| quick" in line and "| slow" in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    ratio = float(cells[cells.index("4") + 1].rstrip("×"))
    low, high = (float(v) for v in cells[cells.index("4") + 2].strip("[]").split(","))
    assert abs(ratio - 2.0) < 0.05 and low < 2.0 < high and low > 1.8 and high < 2.2
    assert cells[-1] == "faster"
    # the cost to the target, in units: 100 steps x 0.01 s / 0.004 s = 250 for 'quick'
    quick = next(line for line in text.splitlines() if line.startswith("| nerf    | quick"))
    assert "250" in quick


def test_equal_speeds_are_no_significant_difference(tmp_path):
    results = tmp_path / "results"
    for seed in range(4):
        cost_record(results, "nerf", "a", seed, step_s=0.01, noise=0.05)
        cost_record(results, "nerf", "b", seed, step_s=0.01, noise=0.05, noise_seed=1)
    text = section(results, tmp_path)
    assert "no significant difference" in text


def test_one_seed_says_so_in_one_line_with_the_fix(tmp_path):
    """No table of "too few seeds" rows: one line that names the seeds to rerun with."""
    results = tmp_path / "results"
    for integ in ("quick", "slow", "slower"):
        cost_record(results, "nerf", integ, 0, step_s=0.01)
    text = section(results, tmp_path)
    assert "too few seeds" not in text and "Speed-ups to" not in text
    line = next(x for x in text.splitlines() if x.startswith("Speed-ups and PSNR at equal cost"))
    assert f"ran 1 seed (a verdict needs {report_cost.MIN_SEEDS})" in line and "seed=0,1,2" in line
    assert "| nerf    | quick" in text  # the per-configuration costs stay


def test_some_seeds_short_of_a_verdict_keep_their_rows(tmp_path):
    results = tmp_path / "results"
    for seed in range(3):
        cost_record(results, "nerf", "quick", seed, step_s=0.01)
    cost_record(results, "nerf", "slow", 0, step_s=0.02)
    text = section(results, tmp_path)
    assert "Speed-ups to" in text and f"too few seeds (1 < {report_cost.MIN_SEEDS})" in text


def test_records_without_costs_get_no_cost_section(tmp_path):
    results = tmp_path / "results"
    cost_record(results, "nerf", "quick", 0, step_s=0.01, with_cost=False)
    assert section(results, tmp_path) == ""


def test_idle_seconds_are_shown_at_one_thread_only(tmp_path):
    results = tmp_path / "results"
    cost_record(results, "nerf", "one", 0, step_s=0.01)
    cost_record(results, "nerf", "two", 0, step_s=0.01, threads=2)
    rows = {
        line.split("|")[2].strip(): [c.strip() for c in line.strip("|").split("|")]
        for line in section(results, tmp_path).splitlines()
        if line.startswith("| nerf ")
    }
    header = next(
        [c.strip() for c in line.strip("|").split("|")]
        for line in section(results, tmp_path).splitlines()
        if line.startswith("| field") and "idle s" in line
    )
    col = header.index("idle s")
    assert rows["one"][col] == "1.0"  # 250 units x 0.004 s
    assert rows["two"][col] == "–"


def equal_cost_rows(text: str) -> list[list[str]]:
    part = text[text.index("PSNR at equal cost (") :]
    part = part[: part.index("\n## ")] if "\n## " in part else part
    return [
        [c.strip() for c in line.strip("|").split("|")]
        for line in part.splitlines()
        if line.startswith("| nerf ")
    ]


def test_psnr_at_equal_cost_compares_pairs_with_an_interval(tmp_path):
    results = tmp_path / "results"
    for seed in range(4):
        cost_record(results, "nerf", "quick", seed, step_s=0.01, noise=0.0)
        cost_record(results, "nerf", "slow", seed, step_s=0.02, noise=0.0)
    text = section(results, tmp_path)
    # equal cost: the 250 units 'quick' spent in all (30 dB at its end); 'slow' is between its
    # checkpoints at step 30 (150 units, 16 dB) and 100 (500 units, 30 dB): 16 + 14 x 100 / 350
    # = 20 dB, so +10 dB
    assert "PSNR at equal cost (250 units)" in text
    (row,) = equal_cost_rows(text)
    assert row[2:5] == ["quick", "slow", "4"] and row[5] == "+10.00"
    assert row[6] == "[+10.00, +10.00]" and row[-1] == "better"  # no timing noise
    # with timing noise the interval widens and still excludes zero
    for seed in range(4):
        cost_record(results, "nerf", "quick", seed, step_s=0.01)
        cost_record(results, "nerf", "slow", seed, step_s=0.02)
    (row,) = equal_cost_rows(section(results, tmp_path))
    low, high = (float(v) for v in row[6].strip("[]").split(","))
    assert 0 < low < float(row[5]) < high and low < high and row[-1] == "better"


def test_psnr_at_equal_cost_of_equal_runs_is_no_significant_difference(tmp_path):
    results = tmp_path / "results"
    for seed in range(4):
        cost_record(results, "nerf", "a", seed, step_s=0.01, noise=0.05)
        cost_record(results, "nerf", "b", seed, step_s=0.01, noise=0.05, noise_seed=1)
    (row,) = equal_cost_rows(section(results, tmp_path))
    assert row[-1] in ("no significant difference", "better", "worse")
    low, high = (float(v) for v in row[6].strip("[]").split(","))
    assert low <= 0 <= high and row[-1] == "no significant difference"


def test_idle_seconds_use_one_constant_for_the_report(tmp_path):
    """Two one-thread cells whose records hold different idle reference times: both are
    converted with the report's median, so their idle seconds keep their units' ratio."""
    results = tmp_path / "results"
    cost_record(results, "nerf", "quick", 0, step_s=0.01)
    cost_record(results, "nerf", "slow", 0, step_s=0.02)
    records, _ = report_cost_records(results)
    cells = report_cost.cost_cells(records)
    cells.loc[cells.integrator == "slow", "idle_reference_s"] = 3 * REF_S
    idle = report_cost.idle_seconds(cells)
    ratio = cells.ref_units / cells.ref_units[cells.integrator == "quick"].iloc[0]
    np.testing.assert_allclose(idle / idle[cells.integrator == "quick"].iloc[0], ratio)
    np.testing.assert_allclose(idle, cells.ref_units * 2 * REF_S)  # median of 1x and 3x


def report_cost_records(results):
    from nvsbench.bench.records.results import find_records

    return find_records(results)


def config_rows(text: str) -> tuple[list[str], dict[str, list[str]]]:
    lines = text.splitlines()
    head = next(
        i for i, line in enumerate(lines) if line.startswith("| field") and "idle s" in line
    )
    header = [c.strip() for c in lines[head].strip("|").split("|")]
    rows = {}
    for line in lines[head + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[1]] = cells
    return header, rows


def test_the_cost_table_shows_flops_and_an_interval_on_the_cost_to_the_target(tmp_path):
    results = tmp_path / "results"
    for seed in range(4):
        cost_record(results, "nerf", "quick", seed, step_s=0.01)
        cost_record(results, "nerf", "slow", seed, step_s=0.02)
    path = results / "toy" / "nerf-quick-s0" / "result.json"
    rec = json.loads(path.read_text())
    rec["train"] = {"flops_per_step": 2.5e9}
    write_json_atomic(path, rec)
    header, rows = config_rows(section(results, tmp_path))
    flops, ci = header.index("GFLOP/step"), header.index("95% CI")
    assert rows["slow"][flops] == "–"  # records without the count
    # three of four 'quick' seeds lack it: a mean over some seeds would mislead, so none
    assert rows["quick"][flops] == "–"
    for name, units in (("quick", 250), ("slow", 500)):
        low, high = (float(v.replace(",", "")) for v in rows[name][ci].strip("[]").split(","))
        assert low < units < high and high - low < 0.1 * units


def test_flops_per_step_are_shown_in_giga(tmp_path):
    results = tmp_path / "results"
    cost_record(results, "nerf", "quick", 0, step_s=0.01)
    path = results / "toy" / "nerf-quick-s0" / "result.json"
    rec = json.loads(path.read_text())
    rec["train"] = {"flops_per_step": 2.5e9}
    write_json_atomic(path, rec)
    header, rows = config_rows(section(results, tmp_path))
    assert rows["quick"][header.index("GFLOP/step")] == "2.5"
