"""The matrix runner end to end: records, resume, failures, determinism, launchers."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nvsbench.bench.cell.evaluate import recompute_metrics
from nvsbench.bench.records.results import InvalidRecord, find_records, read_record

# A tiny scene and cheap cells: these tests check the runner, not quality.
TINY = [
    "scene=lego_brick",
    "scene.resolution=16",
    "scene.n_train=6",
    "scene.n_val=1",
    "scene.n_test=2",
    "budget=smoke",
    "budget.steps=15",
]
FIELD = "field=plenoxels"
_CACHE: dict[str, Path] = {}


@pytest.fixture(scope="module", autouse=True)
def shared_dataset_cache(tmp_path_factory):
    """One dataset cache for the module: every cell uses the same tiny scene."""
    _CACHE["dir"] = tmp_path_factory.mktemp("datasets")
    yield
    _CACHE.clear()


def nvs_bench(
    tmp: Path,
    *overrides: str,
    multirun: bool = False,
    rc: int = 0,
    scene: list[str] = TINY,
    cache: Path | None = None,
) -> subprocess.CompletedProcess:
    """Run ``nvs-bench`` on the tiny scene (datasets in ``cache``, default the module's) and
    check its exit status is ``rc``."""
    cmd = [sys.executable, "-m", "nvsbench.bench.cell.run"]
    if multirun:
        cmd.append("-m")
    cache = cache or _CACHE.get("dir", tmp / "cache")
    cmd += [*scene, f"results_dir={tmp / 'results'}", f"cache_dir={cache}", *overrides]
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == rc, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def records(tmp: Path) -> list[dict]:
    recs, problems = find_records(tmp / "results")
    assert not problems, problems
    return recs


@pytest.fixture(scope="module")
def sweep_run(shared_dataset_cache, tmp_path_factory):
    """A 2-cell multirun (two integrators) and a pair it leaves out (plenoxels × splat), shared by
    several tests: its folder, its process, and whether it rendered the module's dataset."""
    tmp = tmp_path_factory.mktemp("sweep")
    renders = not any(_CACHE["dir"].iterdir())
    proc = nvs_bench(tmp, FIELD, "integrator=quadrature,ours_trapezoid,splat", multirun=True)
    return tmp, proc, renders


@pytest.fixture(scope="module")
def sweep_dir(sweep_run) -> Path:
    return sweep_run[0]


def test_multirun_writes_one_record_per_cell(sweep_dir):
    recs = records(sweep_dir)
    assert sorted(r["integrator"] for r in recs) == ["ours_trapezoid", "quadrature"]
    for r in recs:
        assert r["status"] == "ok"
        assert 0.0 < r["metrics"]["psnr"] < 100.0 and 0.0 < r["metrics"]["ssim"] <= 1.0
        assert r["timing"]["train_s"] > 0 and r["timing"]["render_s_per_image"] > 0
        assert r["n_params"] > 0 and r["memory"]["peak_rss_mb"] > 0
        assert r["git"]["commit"] is None or len(r["git"]["commit"]) == 40
        assert r["versions"]["torch"] and r["protocol"]["name"]
        assert r["eval_counts"]["color_evals_per_ray"] > 0
        assert set(r["renders"]) >= {"render_000.png", "gt_000.png"}


def test_record_has_its_anytime_curve_at_the_planned_checkpoints(sweep_dir):
    from nvsbench.bench.cell.evaluate import checkpoint_steps

    for r in records(sweep_dir):
        curve = r["curve"]
        assert [p["step"] for p in curve] == checkpoint_steps(15, 12)  # budget.steps=15
        times = [p["train_s"] for p in curve]
        assert all(0 < a < b for a, b in zip(times, times[1:], strict=False))
        assert times[-1] <= r["timing"]["train_s"] and r["timing"]["curve_eval_s"] > 0
        assert all(0 < p["psnr"] < 100 for p in curve)
        assert r["curve_set"] == {"split": "val", "views": 1, "pixels": 256}  # 16x16, 1 view


def test_record_carries_cpu_time_load_and_the_reference_cost(sweep_dir):
    from nvsbench.bench.stats import cost

    for r in records(sweep_dir):
        t, c = r["timing"], r["cost"]
        assert 0 < t["cpu_s"] and t["cpu_per_wall"] == pytest.approx(t["cpu_s"] / t["train_s"])
        assert t["probe_s"] > 0 and "load_start" in t and "load_end" in t
        assert (
            c["reference"] == cost.REFERENCE_NAME and c["threads"] == r["machine"]["torch_threads"]
        )
        assert len(c["calibration"]) == cost.CALIBRATION_SAMPLES
        # a sample at each checkpoint and at the end, on the training clock
        assert len(c["samples"]) >= len(r["curve"]) + 1
        assert c["samples"][-1][0] == pytest.approx(t["train_s"])
        # the normalisation is recomputable from the raw samples, on the clock the record names
        # (CPU time: workers sleep, nvs-bench's default OpenMP wait policy)
        assert c["omp_wait_policy"] == r["machine"]["omp_wait_policy"] == "PASSIVE"
        again = cost.cell_cost(
            [p["train_s"] for p in r["curve"]] + [t["train_s"]],
            c["samples"],
            c["calibration"],
            c["threads"],
            [p["cpu_s"] for p in r["curve"]] + [t["cpu_s"]],
            passive=True,
        )
        assert again.clock == c["clock"] == cost.CLOCK_CPU
        assert again.ref_units[-1] == pytest.approx(c["ref_units"])
        assert again.idle_s[-1] == pytest.approx(c["idle_s"])
        assert [p["ref_units"] for p in r["curve"]] == pytest.approx(again.ref_units[:-1])
        units = [p["ref_units"] for p in r["curve"]]
        assert all(0 < a < b for a, b in zip(units, units[1:], strict=False))
        assert all("cpu_s" in p and "load" in p and p["idle_s"] > 0 for p in r["curve"])
        assert isinstance(r["train"]["flops_per_step"], int) and r["train"]["flops_per_step"] >= 0


def test_record_names_the_dataset_files_it_trained_on(sweep_dir):
    from nvsbench.bench.records.results import files_digest

    metas = list(_CACHE["dir"].glob("*/nvs_meta.json"))
    assert len(metas) == 1
    want = files_digest(json.loads(metas[0].read_text()))
    assert want and len(want) == 64
    assert all(r["dataset"]["files_sha256"] == want for r in records(sweep_dir))


def test_record_names_its_cpu_kernels_and_each_dataset_file(sweep_dir):
    """cpu_kernels=reproducible (the default) runs torch's AVX2 kernels on a CPU with AVX-512,
    and the record says so; the per-file digests let a reproduction check name changed files."""
    import torch

    from nvsbench.bench.records.results import FILE_DIGEST_CHARS

    meta = json.loads(next(_CACHE["dir"].glob("*/nvs_meta.json")).read_text())
    wide = torch.cpu._is_avx512_supported() and torch.cpu._is_avx2_supported()
    for r in records(sweep_dir):
        assert r["machine"]["cpu_kernels"] == "reproducible"
        if wide and not os.environ.get("ATEN_CPU_CAPABILITY"):
            assert r["machine"]["cpu_capability"] == "AVX2"
        assert "cpu_kernels" not in r["config"]  # recorded, not part of the cell's identity
        files = r["dataset"]["files"]
        assert files == {k: v[:FILE_DIGEST_CHARS] for k, v in meta["files"].items()}


def test_a_sweep_is_quiet_and_counts_the_pairs_it_leaves_out_in_one_line(sweep_run):
    """No third-party INFO log (PyOpenGL loads as the scene renders), no Hydra launch line, no
    line per skipped pair: each cell's line, the summary, and the pairs in one line and a file."""
    tmp, proc, renders = sweep_run
    assert renders  # the scene was rendered in this run
    out = proc.stdout + proc.stderr
    assert "[INFO]" not in out and "OpenGL" not in out and "[HYDRA]" not in out, out
    assert "skip (" not in out, out
    lines = out.splitlines()
    cells = [line for line in lines if re.match(r"\[nvs-bench\] plenoxels-\w+-smoke-s0-", line)]
    assert len(cells) == 2 and all(": PSNR " in line for line in cells), out
    (pairs,) = [line for line in lines if "left out" in line]
    assert "1 pair left out (incompatible: 1), listed in " in pairs and "verbose=true" in pairs
    listed = Path(pairs.split("listed in ")[1].split(" (")[0])
    assert listed.is_relative_to(tmp / "results") and listed.name == "skipped_pairs.txt"
    (row,) = listed.read_text().splitlines()
    assert row.startswith("lego_brick/plenoxels-splat-smoke-s0: incompatible: integrator 'splat'")
    assert len(lines) == 4, out  # two cells, the summary and its pairs line


def test_verbose_shows_launch_lines_third_party_info_and_each_skipped_pair(tmp_path):
    # a dataset cache of its own: the scene renders, so PyOpenGL loads in this run
    proc = nvs_bench(
        tmp_path, FIELD, "integrator=quadrature,splat", "-v", multirun=True, cache=tmp_path / "c"
    )
    assert "[HYDRA] Launching 2 jobs locally" in proc.stdout
    assert re.search(r"\[HYDRA\] \t#1 : .*integrator=splat", proc.stdout)
    if importlib.util.find_spec("OpenGL_accelerate") is None:
        assert "[OpenGL.acceleratesupport][INFO] - No OpenGL_accelerate module" in proc.stdout
    skip = "[nvs-bench] skip (incompatible): lego_brick/plenoxels-splat-smoke-s0: integrator"
    assert skip in proc.stdout
    assert "1 pair left out (incompatible: 1)" in proc.stdout


def test_one_cell_of_an_incompatible_pair_says_why(tmp_path):
    proc = nvs_bench(tmp_path, FIELD, "integrator=splat")
    assert proc.stdout.startswith(
        "[nvs-bench] skip (incompatible): lego_brick/plenoxels-splat-smoke-s0: integrator 'splat' "
        "needs SplatGaussians; field 'plenoxels' (Plenoxels) lacks it"
    )
    assert not (tmp_path / "results" / "lego_brick").exists()


def test_the_summary_counts_pairs_left_out_by_reason():
    from nvsbench.bench.records.sweep import SKIPPED, Outcome, skipped_pairs_text, summary_lines

    outcomes = [
        Outcome("s/a-x", "ok"),
        Outcome("s/a-y", SKIPPED, reason="incompatible: y needs P; a lacks it"),
        Outcome("s/b-y", SKIPPED, reason="incompatible: y needs P; b lacks it"),
        Outcome("s/c-x", SKIPPED, reason="not in this sweep: c is swept only with y"),
        Outcome("s/a-z", SKIPPED, reason="done"),
    ]
    lines = summary_lines(outcomes, [], Path("R/skipped_pairs.txt"))
    assert lines == [
        "[nvs-bench] summary: 1 ok, 0 failed, 4 skipped",
        "[nvs-bench]   3 pairs left out (incompatible: 2, not in this sweep: 1), listed in "
        "R/skipped_pairs.txt (verbose=true prints each)",
    ]
    assert skipped_pairs_text(outcomes).splitlines() == [
        "s/a-y: incompatible: y needs P; a lacks it",
        "s/b-y: incompatible: y needs P; b lacks it",
        "s/c-x: not in this sweep: c is swept only with y",
    ]
    assert summary_lines(outcomes[:1] + outcomes[-1:], []) == [
        "[nvs-bench] summary: 1 ok, 0 failed, 1 skipped"
    ]


def test_second_identical_multirun_skips_every_cell(sweep_dir):
    before = {r["_dir"]: r["finished_at"] for r in records(sweep_dir)}
    proc = nvs_bench(sweep_dir, FIELD, "integrator=quadrature,ours_trapezoid", multirun=True)
    assert proc.stdout.count("skip (done)") == 2
    after = {r["_dir"]: r["finished_at"] for r in records(sweep_dir)}
    assert after == before


def test_a_cell_done_at_another_thread_count_is_skipped_with_a_note(sweep_dir):
    """threads are not in the config hash, but they move numbers: the skip says so."""
    then = records(sweep_dir)[0]["machine"]["torch_threads"]
    now = 1 if then != 1 else 2
    proc = nvs_bench(sweep_dir, FIELD, "integrator=quadrature", f"threads={now}")
    assert "skip (done): " in proc.stdout
    assert f"(its record ran at {then} threads, this run {now}: rerun=true" in proc.stdout
    same = nvs_bench(sweep_dir, FIELD, "integrator=quadrature", f"threads={then}")
    assert "skip (done): " in same.stdout and "threads, this run" not in same.stdout


def test_metrics_recomputed_from_saved_pngs_equal_the_record(sweep_dir):
    for r in records(sweep_dir):
        again = recompute_metrics(Path(r["_dir"]) / "renders")
        assert again["psnr"] == pytest.approx(r["metrics"]["psnr"], abs=1e-9)
        assert again["ssim"] == pytest.approx(r["metrics"]["ssim"], abs=1e-9)


def test_same_cell_same_seed_gives_identical_metrics(sweep_dir, tmp_path):
    nvs_bench(tmp_path, FIELD, "integrator=quadrature")
    (a,) = [r for r in records(sweep_dir) if r["integrator"] == "quadrature"]
    (b,) = records(tmp_path)
    assert a["config_hash"] == b["config_hash"]
    assert a["metrics"]["psnr"] == b["metrics"]["psnr"]
    assert a["metrics"]["ssim"] == b["metrics"]["ssim"]
    assert a["renders"] == b["renders"]  # byte-identical PNGs


# An infinite learning rate poisons the parameters at the first step: the loss diverges.
# (Plenoxels sets its own per-tensor learning rates: poison the density's.)
ONE_DIVERGES = "field.impl.lr_density=inf,2.0"


def assert_summary(proc, ok: int, failed: int, skipped: int = 0) -> None:
    """The sweep's closing summary: counts, then one line per failed cell with its error."""
    head = f"summary: {ok} ok, {failed} failed, {skipped} skipped"
    out = proc.stderr if failed else proc.stdout
    assert head in out, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = out[out.index(head) :].splitlines()[1:]
    assert sum("FAILED" in line and "diverged" in line for line in lines) == failed


def test_failing_cell_is_recorded_and_the_sweep_goes_on(tmp_path):
    proc = nvs_bench(tmp_path, FIELD, "integrator=quadrature", ONE_DIVERGES, multirun=True, rc=1)
    assert_summary(proc, ok=1, failed=1)
    recs = {
        r["config"]["field"]["impl"]["lr_density"] == float("inf"): r for r in records(tmp_path)
    }
    assert recs[True]["status"] == "failed"
    assert "diverged" in recs[True]["error"] and recs[True]["failed_step"] == 1
    assert recs[False]["status"] == "ok"


def test_truncated_record_is_detected_and_the_cell_rerun(tmp_path):
    nvs_bench(tmp_path, FIELD, "integrator=quadrature")
    (rec,) = records(tmp_path)
    path = Path(rec["_dir"]) / "result.json"
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(InvalidRecord, match="not valid JSON"):
        read_record(path)
    proc = nvs_bench(tmp_path, FIELD, "integrator=quadrature")
    assert "invalid record, rerunning" in proc.stderr
    (again,) = records(tmp_path)
    assert again["status"] == "ok" and again["metrics"]["psnr"] == rec["metrics"]["psnr"]
    # the corrupt file was kept aside, not deleted
    assert list((Path(rec["_dir"]) / "history").glob("result-*.json"))


def test_tampered_record_is_not_read_as_a_result(tmp_path):
    nvs_bench(tmp_path, FIELD, "integrator=quadrature")
    (rec,) = records(tmp_path)
    path = Path(rec["_dir"]) / "result.json"
    data = json.loads(path.read_text())
    data["config"]["seed"] = 123  # config no longer matches its hash
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidRecord, match="config_hash"):
        read_record(path)


def test_rerun_true_keeps_the_old_record(tmp_path):
    nvs_bench(tmp_path, FIELD, "integrator=quadrature")
    nvs_bench(tmp_path, FIELD, "integrator=quadrature", "rerun=true")
    (rec,) = records(tmp_path)
    assert len(list((Path(rec["_dir"]) / "history").glob("result-*.json"))) == 1


def test_submitit_local_multirun_completes_and_reports_its_failed_cell(tmp_path):
    launcher = ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"]
    proc = nvs_bench(
        tmp_path, FIELD, "integrator=quadrature", ONE_DIVERGES, *launcher, multirun=True, rc=1
    )
    assert_summary(proc, ok=1, failed=1)
    recs = records(tmp_path)
    assert sorted(r["status"] for r in recs) == ["failed", "ok"]
    # every cell ok: exit 0 (the ok cell is skipped as done, the fixed one trains)
    proc = nvs_bench(
        tmp_path,
        FIELD,
        "integrator=quadrature",
        "field.impl.lr_density=2.0,3.0",
        *launcher,
        multirun=True,
    )
    assert_summary(proc, ok=1, failed=0, skipped=1)


def test_joblib_parallel_launcher_splits_threads_and_reports_its_failed_cell(tmp_path):
    proc = nvs_bench(
        tmp_path,
        FIELD,
        "integrator=quadrature",
        ONE_DIVERGES,
        "hydra/launcher=parallel",
        "n_jobs=2",
        multirun=True,
        rc=1,
    )
    assert_summary(proc, ok=1, failed=1)
    recs = records(tmp_path)
    assert len(recs) == 2
    assert all(r["machine"]["torch_threads"] == max(1, (os.cpu_count() or 1) // 2) for r in recs)


def equal_time_cell(
    calibrate_from: Path, out: Path, integrator: str, wall_s: float, *extra: str
) -> subprocess.CompletedProcess:
    """Run one budget=equal_time cell (one thread) calibrated from ``calibrate_from``'s smoke
    records."""
    tiny = [o for o in TINY if not o.startswith("budget")]
    cmd = [
        sys.executable,
        "-m",
        "nvsbench.bench.cell.run",
        *tiny,
        FIELD,
        f"integrator={integrator}",
        "budget=equal_time",
        "budget.reference=smoke",
        f"budget.wall_s={wall_s}",
        f"budget.calibrate_from={calibrate_from}",
        "budget.test_views=1",
        f"results_dir={out / 'results'}",
        f"cache_dir={_CACHE['dir']}",
        "threads=1",
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def busy_copy(
    rec: dict,
    root: Path,
    slow_down: float,
    keep_cost: bool = True,
    threads: int | None = None,
    passive: bool = False,
) -> None:
    """``rec`` as if its run had shared its core: every wall time (training and reference)
    stretched by ``slow_down``, CPU times unchanged (at ``threads``, with sleeping workers if
    ``passive``); or, without ``keep_cost``, as written before the cost model."""
    rec = json.loads(json.dumps({k: v for k, v in rec.items() if k != "_dir"}))
    rec["timing"]["train_s"] *= slow_down
    if keep_cost:
        c = rec["cost"]
        c["samples"] = [[t * slow_down, w * slow_down, *cpu] for t, w, *cpu in c["samples"]]
        c["calibration"] = [[w * slow_down, cpu] for w, cpu in c["calibration"]]
        c["threads"] = threads or c["threads"]
        # the record's costs as that run would have computed them from its own samples
        from nvsbench.bench.stats import cost

        cc = cost.cell_cost(
            [rec["timing"]["train_s"]],
            c["samples"],
            c["calibration"],
            c["threads"],
            [rec["timing"]["cpu_s"]],
            passive=passive,
        )
        c["ref_units"], c["idle_reference_s"] = cc.ref_units[-1], cc.idle_reference_s
        c["clock"] = cc.clock
    else:
        del rec["cost"]
    path = root / rec["scene"] / rec["cell"] / "result.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(rec))


def test_equal_wall_time_budget_scales_steps_from_the_reference_cost(tmp_path):
    from nvsbench.bench.stats import cost

    ref_dir = tmp_path / "ref"
    nvs_bench(ref_dir, FIELD, "integrator=quadrature", "threads=1")
    (ref,) = records(ref_dir)
    wall_s = 0.5
    c = ref["cost"]
    target = wall_s / 0.007  # budget=equal_time's idle_reference_ms: 7.0 at one thread
    expected = cost.equal_cost_steps(15, c["ref_units"], target)
    proc = equal_time_cell(ref_dir / "results", tmp_path / "wall", "quadrature", wall_s)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec,) = records(tmp_path / "wall")
    assert rec["status"] == "ok" and rec["budget"] == "equal_time"
    assert rec["train"]["steps"] == expected == rec["config"]["train_steps"]
    assert rec["train"]["calibrated_from"] == {
        "record": ref["cell"],
        "steps": 15,
        "train_s": ref["timing"]["train_s"],
        "ref_units": c["ref_units"],
        "target_units": pytest.approx(target),
        "idle_reference_s": 0.007,
    }
    # the same reference run on a busy machine (wall x 3, shared core) gives the same steps,
    # where scaling by its wall seconds would give a third of them
    busy = tmp_path / "busy" / "results"
    busy_copy(ref, busy, 3.0)
    proc = equal_time_cell(busy, tmp_path / "wall_busy", "quadrature", wall_s)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec_busy,) = records(tmp_path / "wall_busy")
    assert rec_busy["train"]["steps"] == expected
    assert rec_busy["train"]["calibrated_from"]["ref_units"] == pytest.approx(c["ref_units"])
    # a reference record from before the cost model: its wall seconds, with a warning
    old = tmp_path / "old" / "results"
    busy_copy(ref, old, 1.0, keep_cost=False)
    proc = equal_time_cell(old, tmp_path / "wall_old", "quadrature", wall_s)
    assert proc.returncode == 0 and "warning: budget.wall_s" in proc.stderr, proc.stderr[-3000:]
    (rec_old,) = records(tmp_path / "wall_old")
    assert rec_old["train"]["steps"] == max(1, round(15 * wall_s / ref["timing"]["train_s"]))
    # a reference at 2 threads whose workers spun: its CPU time per thread is no idle time, so
    # the idle constant must be given for 2 threads; the error names it, and with it the steps
    # follow
    two = tmp_path / "two" / "results"
    busy_copy(ref, two, 1.0, threads=2)
    proc = equal_time_cell(two, tmp_path / "wall_two", "quadrature", wall_s)
    assert proc.returncode == 1 and "idle_reference_threads=2" in proc.stderr, proc.stderr[-3000:]
    assert "OMP_WAIT_POLICY=PASSIVE" in proc.stderr
    # ... whose workers slept: the one-thread constant carries over, scaled by the reference's
    # CPU time at 2 threads over at 1 (measured as the cell starts), per thread
    slept = tmp_path / "slept" / "results"
    busy_copy(ref, slept, 1.0, threads=2, passive=True)
    proc = equal_time_cell(slept, tmp_path / "wall_slept", "quadrature", wall_s)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec_slept,) = records(tmp_path / "wall_slept")
    idle_two = rec_slept["train"]["calibrated_from"]["idle_reference_s"]
    assert 0.007 * 0.9 / 2 < idle_two < 0.007 * 2.5 / 2  # per thread; 2 threads cost some CPU
    given = ["budget.idle_reference_ms=5", "budget.idle_reference_threads=2"]
    proc = equal_time_cell(two, tmp_path / "wall_two_given", "quadrature", wall_s, *given)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec_two,) = records(tmp_path / "wall_two_given")
    units_two = rec_two["train"]["calibrated_from"]["ref_units"]
    assert rec_two["train"]["steps"] == cost.equal_cost_steps(15, units_two, wall_s / 0.005)
    # no constant given: the calibration records' median reference CPU time (one thread)
    proc = equal_time_cell(
        ref_dir / "results",
        tmp_path / "wall_null",
        "quadrature",
        wall_s,
        "budget.idle_reference_ms=null",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (rec_null,) = records(tmp_path / "wall_null")
    assert rec_null["train"]["steps"] == cost.equal_cost_steps(
        15, c["ref_units"], wall_s / c["idle_reference_s"]
    )
    # a cell with no reference record fails with the fix in its error; the sweep goes on
    proc = equal_time_cell(ref_dir / "results", tmp_path / "wall", "ours_unbiased", wall_s)
    assert proc.returncode == 1 and "run that sweep first" in proc.stderr, proc.stderr[-3000:]
    failed = [r for r in records(tmp_path / "wall") if r["integrator"] == "ours_unbiased"]
    assert failed[0]["status"] == "failed" and "run that sweep first" in failed[0]["error"]


def test_a_failing_single_cell_exits_1_with_one_error_line_and_a_fixed_rerun_succeeds(
    tmp_path, lego_brick_32
):
    data = tmp_path / "dataset"  # missing: the cell fails loading its data
    scene = ["scene=blender", f"scene.path={data}", "budget=smoke", "budget.steps=15"]
    proc = nvs_bench(tmp_path, FIELD, "integrator=quadrature", rc=1, scene=scene)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[nvs-bench]")]
    assert len(errors) <= 2 and "FAILED" in errors[0] and "in dataset" in errors[0], errors
    assert str(data) in errors[0] and "Traceback" not in proc.stderr
    (rec,) = records(tmp_path)
    assert rec["status"] == "failed" and "Traceback" in rec["traceback"]
    # the fix: the dataset appears at that path; the failed record does not block the rerun
    shutil.copytree(lego_brick_32.root, data)
    nvs_bench(tmp_path, FIELD, "integrator=quadrature", scene=scene)
    (rec,) = records(tmp_path)
    assert rec["status"] == "ok"
    assert len(list((Path(rec["_dir"]) / "history").glob("result-*.json"))) == 1


def test_git_info_records_a_commit_only_for_a_checkout_of_this_folder(tmp_path):
    from nvsbench.bench.records.results import git_info

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t"}
    env.update(GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@t")
    (tmp_path / "f").write_text("x")
    subprocess.run(["git", "-C", str(tmp_path), "add", "f"], check=True)
    subprocess.run(["git", "-C", str(tmp_path), "commit", "-qm", "m"], check=True, env=env)
    head = subprocess.run(
        ["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert git_info(tmp_path)["commit"] == head
    # a folder inside that repository (an installed package in a venv there) is not a checkout
    inner = tmp_path / "venv" / "site-packages" / "nvsbench"
    inner.mkdir(parents=True)
    assert git_info(inner) == {"commit": None, "dirty": None}


def test_equal_time_finds_its_reference_on_a_scene_that_names_its_digest(tmp_path):
    """The scene configs name the dataset digest they expect (``expected_digest``), which a
    record's config leaves out; the calibration must match the reference record all the same
    (it compares the same identity keys the record keeps)."""
    from records_helpers import record, write_record

    from nvsbench.bench.cell import budget as B
    from nvsbench.bench.cell.run import identity_config
    from nvsbench.bench.perf.cells import compose_cell

    base = ["scene=lego_truck", "threads=1"]
    ref_cfg = compose_cell("plenoxels", "quadrature", [*base, "budget=quick"])
    assert "expected_digest" in ref_cfg.scene  # the case at hand
    conf = identity_config(ref_cfg, "cpu")
    rec = record("plenoxels", "quadrature", conf, "plenoxels-quadrature-ref", scene="lego_truck")
    rec |= {"train": {"steps_done": 100}, "timing": {"train_s": 10.0}, "budget": "quick"}
    rec["metrics"] = {"psnr": 20.0, "ssim": 0.9}
    write_record(tmp_path, rec)
    cfg = compose_cell(
        "plenoxels",
        "quadrature",
        [*base, "budget=equal_time", f"budget.calibrate_from={tmp_path}", "budget.wall_s=5"],
    )
    steps, source = B.wall_time_steps(cfg)  # an older record (no cost): its wall seconds
    assert (steps, source["record"]) == (50, "plenoxels-quadrature-ref")


def test_equal_time_calibrates_from_a_reports_reference_records(tmp_path):
    """``budget.calibrate_from`` may name reference records (what a committed report keeps):
    the same steps as from the results folder they were exported from."""
    from records_helpers import record, write_record

    from nvsbench.bench.cell import budget as B
    from nvsbench.bench.cell.run import identity_config
    from nvsbench.bench.perf.cells import compose_cell
    from nvsbench.bench.records.reference import write_reference
    from nvsbench.bench.records.results import find_records

    base = ["scene=lego_truck", "threads=1"]
    conf = identity_config(compose_cell("plenoxels", "quadrature", [*base, "budget=quick"]), "cpu")
    rec = record("plenoxels", "quadrature", conf, "plenoxels-quadrature-ref", scene="lego_truck")
    rec |= {"train": {"steps_done": 100}, "timing": {"train_s": 10.0}, "budget": "quick"}
    rec["metrics"] = {"psnr": 20.0, "ssim": 0.9}
    write_record(tmp_path / "results", rec)
    ref = write_reference(find_records(tmp_path / "results")[0], tmp_path / "r.records.json.gz")
    got = []
    for source in (tmp_path / "results", ref):
        cfg = compose_cell(
            "plenoxels",
            "quadrature",
            [*base, "budget=equal_time", f"budget.calibrate_from={source}", "budget.wall_s=5"],
        )
        got.append(B.wall_time_steps(cfg)[0])
    assert got == [50, 50]
    bad = tmp_path / "bad.records.json.gz"
    bad.write_bytes(b"not records")
    cfg = compose_cell(
        "plenoxels", "quadrature", [*base, "budget=equal_time", f"budget.calibrate_from={bad}"]
    )
    with pytest.raises(ValueError, match="budget.calibrate_from: .*not a reference records"):
        B.wall_time_steps(cfg)
