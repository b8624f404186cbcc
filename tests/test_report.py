"""nvs-report reads records only: tables, figures, strictness about failed or missing cells."""

from __future__ import annotations

from pathlib import Path

from records_helpers import PROTOCOL, record, write_record

from nvsbench.bench.report import writer as report


def make_record(
    root: Path,
    field: str,
    integrator: str,
    psnr: float | None,
    n_color: int = 16,
    error: str = "",
    seed: int = 0,
    curve: list | None = None,
    per_view: list[float] | None = None,
) -> None:
    config = {
        "field": {"name": field},
        "integrator": {"name": integrator, "n_color": n_color},
        "seed": seed,
    }
    cell = f"{field}-{integrator}-{n_color}" + (f"-s{seed}" if seed else "")
    status = "ok" if psnr is not None else "failed"
    rec = record(field, integrator, config, cell, seed=seed, status=status, protocol=PROTOCOL)
    if psnr is not None:
        rec["metrics"] = {"psnr": psnr, "ssim": 0.9}
        if per_view is not None:
            rec["metrics"]["per_view"] = [{"psnr": v, "ssim": 0.9} for v in per_view]
        rec["eval_counts"] = {"color_evals_per_ray": n_color, "density_evals_per_ray": n_color}
    else:
        rec["error"] = error
    if curve is not None:
        rec["curve"] = curve
    return write_record(root, rec)


def test_report_tables_and_strict_mode(tmp_path):
    results = tmp_path / "results"
    make_record(results, "nerf", "quadrature", 20.5)
    make_record(results, "nerf", "ours_trapezoid", 21.25)
    make_record(results, "plenoxels", "quadrature", 25.0)
    make_record(results, "plenoxels", "ours_trapezoid", None, error="TrainingDiverged: nan")
    out = tmp_path / "reports" / "toy.md"
    assert report.main([str(results), "-o", str(out)]) == 0
    text = out.read_text()
    assert "| nerf      | ours_trapezoid |  21.25 |" in text
    assert "4 cells (3 ok, 1 failed)" in text and "TrainingDiverged: nan" in text
    assert (out.parent / "toy_files" / "toy_psnr_vs_time.png").stat().st_size > 0
    assert "nvsbench-white-uint8-v1" in text
    # strict: the failed cell and a missing cell both fail the run
    assert report.main([str(results), "-o", str(out), "--strict"]) == 1
    (results / "toy" / "plenoxels-ours_trapezoid-16" / "result.json").unlink()
    assert report.main([str(results), "-o", str(out), "--strict", "--expect-cells", "3"]) == 0
    assert report.main([str(results), "-o", str(out), "--strict", "--expect-cells", "4"]) == 1


def test_a_swept_colour_budget_gets_its_own_column(tmp_path):
    results = tmp_path / "results"
    for n in (4, 16):
        make_record(results, "nerf", "quadrature", 15.0 + n / 4, n_color=n)
    out = tmp_path / "eq.md"
    assert report.main([str(results), "-o", str(out)]) == 0
    text = out.read_text()
    assert "n_color" in text and "PSNR, field × integrator" not in text
    assert text.index("|         4 |") < text.index("|        16 |")
    # the pivot: one row per field × integrator, one column per n_color
    assert "| field   | integrator   |   n_color=4 |   n_color=16 |" in text
    assert "| nerf    | quadrature   |       16.00 |        19.00 |" in text


def test_corrupt_record_is_listed_not_read(tmp_path):
    results = tmp_path / "results"
    make_record(results, "nerf", "quadrature", 20.0)
    bad = results / "toy" / "broken" / "result.json"
    bad.parent.mkdir(parents=True)
    bad.write_text('{"schema_version": 1, "status": "ok"')
    out = tmp_path / "r.md"
    assert report.main([str(results), "-o", str(out)]) == 0
    text = out.read_text()
    assert "1 cells (1 ok, 0 failed)" in text and "Invalid records (ignored)" in text
    assert report.main([str(results), "-o", str(out), "--strict"]) == 1


def test_several_seeds_get_a_seed_column_and_a_mean_table(tmp_path):
    results = tmp_path / "results"
    for seed, psnr in enumerate((20.0, 21.0, 23.0)):
        make_record(results, "nerf", "quadrature", psnr, seed=seed)
    make_record(results, "nerf", "ours_trapezoid", 19.0)
    out = tmp_path / "seeds.md"
    assert report.main([str(results), "-o", str(out)]) == 0
    text = out.read_text()
    assert "| seed |" in text.replace("  ", " ").replace("  ", " ")
    assert "Mean over seeds" in text
    # quadrature: mean 21.33, sample std 1.53; ours_trapezoid ran one seed (std undefined)
    row = next(
        line for line in text.splitlines() if line.startswith("| nerf") and "|       3 |" in line
    )
    assert "21.33" in row and "1.53" in row


def test_perf_table_numbers_read_without_exponents():
    import pandas as pd

    from nvsbench.bench.perf.cli import perf_table

    df = pd.DataFrame(
        {
            "field": ["nerf"],
            "train_rays_per_s": [7234.5],
            "render_ms_128": [1530.25],
            "params": [89540],
            "frac_of_matmul_peak": [0.000145],
        }
    )
    table = perf_table(df)
    assert "e+" not in table and "e-" not in table
    assert "7,234" in table and "1,530.2" in table and "89,540" in table and "0.0001" in table


def test_provenance_names_the_commit_and_whether_the_code_was_committed(tmp_path):
    results = tmp_path / "results"
    make_record(results, "nerf", "quadrature", 20.0)
    out = tmp_path / "p.md"
    report.main([str(results), "-o", str(out)])
    text = out.read_text()
    assert "commit 000000000000 (committed code, no local changes)" in text
    assert "uncommitted" not in text.replace("no local changes", "")
    assert "datasets (scene, sha256 of its files): toy ?" in text  # the record names none


def test_provenance_names_the_cpu_kernels_the_records_ran_on(tmp_path):
    """The vector width of torch's CPU kernels changes the last bits of some results, so a
    report says which the records ran on (records from before it was recorded name none)."""
    import json

    import torch

    from nvsbench.bench.records.results import machine_info

    assert machine_info("cpu")["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    # what can explain a bit difference: NumPy's SIMD dispatch and the CPU's vector extensions
    simd, ext = machine_info("cpu")["numpy_simd"], machine_info("cpu")["cpu_vector_extensions"]
    assert simd is None or (simd["baseline"] and isinstance(simd["dispatched"], list))
    assert ext is None or all(isinstance(f, str) for f in ext)
    results = tmp_path / "results"
    for i, (field, cap) in enumerate([("nerf", "AVX2"), ("dvgo", "AVX512"), ("ngp", None)]):
        path = make_record(results, field, "quadrature", 20.0 + i)
        rec = json.loads(path.read_text())
        rec.setdefault("machine", {})["cpu_capability"] = cap
        path.write_text(json.dumps(rec))
    out = tmp_path / "p.md"
    report.main([str(results), "-o", str(out)])
    assert "; torch CPU kernels: AVX2, AVX512\n" in out.read_text()
    # and the setting that chose them, where the records name it
    # (bench.cell.resources.pin_cpu_kernels)
    for mode, path in zip(
        ("fast", "reproducible"), sorted(results.rglob("result.json")), strict=False
    ):
        rec = json.loads(path.read_text())
        rec["machine"]["cpu_kernels"] = mode
        path.write_text(json.dumps(rec))
    report.main([str(results), "-o", str(out)])
    assert "; torch CPU kernels: AVX2, AVX512 (cpu_kernels=fast, reproducible)\n" in out.read_text()


def test_provenance_names_each_scenes_dataset_files(tmp_path):
    """Records state the sha256 over their dataset's files; a report on records from two
    generations of one scene lists both."""
    import json

    results = tmp_path / "results"
    for i, (field, sha) in enumerate([("nerf", "ab" * 32), ("dvgo", "cd" * 32)]):
        path = make_record(results, field, "quadrature", 20.0 + i)
        rec = json.loads(path.read_text())
        rec["dataset"] = {"files_sha256": sha}
        path.write_text(json.dumps(rec))
    out = tmp_path / "p.md"
    report.main([str(results), "-o", str(out)])
    assert "datasets (scene, sha256 of its files): toy abababababab, toy cdcdcdcdcdcd" in (
        out.read_text()
    )


def test_seed_claims_hold_reverse_or_stay_unresolved(tmp_path):
    """The seed says nerf_square > nerf and fourier15 > nerf_square (by its published means):
    records where the first is clearly true, the second clearly false, and 31 vs 15 grid
    points a tie must read holds / reversed / not resolved, each on its own row."""
    results = tmp_path / "results"
    views = [0.3 * ((7 * i) % 5) for i in range(12)]  # view-to-view spread, shared by cells

    def cell(field, offset, jitter=0.0):
        pv = [20.0 + offset + v + jitter * (-1) ** i for i, v in enumerate(views)]
        make_record(results, field, "quadrature", sum(pv) / len(pv), per_view=pv)

    cell("nerf", 0.0)
    cell("nerf_square", 1.0)  # the seed's claim holds
    cell("fourier15", -2.0)  # the seed says fourier15 > nerf_square: reversed here
    cell("ours_grid15", 0.0)
    cell("ours_grid31", 0.0, jitter=0.5)  # a tie with noise: not resolved
    out = tmp_path / "seed.md"
    report.write_report(results, out)
    rows = {
        (cols[3], cols[4]): cols[-1]
        for line in out.read_text().splitlines()
        if line.startswith("| toy ")
        and len(cols := [c.strip() for c in line.split("|")[1:-1]]) == 9
    }
    assert rows[("nerf_square", "nerf")] == "holds"
    assert rows[("fourier15", "nerf_square")] == "reversed"
    assert rows[("ours_grid31", "ours_grid15")] == "not resolved"
