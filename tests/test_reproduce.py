"""``nvs-report compare`` / ``export``: reference records and the reproduction check.

Tiny synthetic records (two fields × two integrators, per-view PSNRs) so that every outcome is
known in advance: identical reruns, a rerun shifted inside the tolerance, one where a paired
verdict flips, cells only on one side, unusable input.
"""

from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

from records_helpers import record, write_record

from nvsbench.bench.records import reproduce
from nvsbench.bench.records.results import (
    config_hash,
    find_records,
)
from nvsbench.bench.report import writer as report

BIN = Path(sys.executable).parent
# Per-view PSNRs of four configurations: every pair differs by > 1 dB on every view, so each
# paired verdict is "better" or "worse" with a tight interval.
BASE = {
    ("nerf", "quadrature"): [20.0, 21.0, 19.5, 20.5, 22.0, 20.2],
    ("nerf", "ours_trapezoid"): [22.0, 23.1, 21.4, 22.6, 24.0, 22.1],
    ("plenoxels", "quadrature"): [25.0, 26.2, 24.4, 25.5, 27.1, 25.3],
    ("plenoxels", "ours_trapezoid"): [23.0, 24.0, 22.5, 23.4, 25.2, 23.0],
}
FILES = {f"train/r_{i}.png": f"{i:016x}" for i in range(5)}


def make_record(
    root: Path,
    field: str,
    integrator: str,
    per_view: list[float] | None,
    seed: int = 0,
    device: str = "cpu",
    threads: int = 2,
    capability: str = "AVX2",
    files: dict | None = None,
) -> Path:
    config = {
        "field": {"name": field},
        "integrator": {"name": integrator, "n_color": 16},
        "scene": {"name": "toy"},
        "seed": seed,
        "device": device,
    }
    files = FILES if files is None else files
    rec = record(
        field,
        integrator,
        config,
        f"{field}-{integrator}-smoke-s{seed}-{config_hash(config)[:10]}",
        seed=seed,
        status="ok" if per_view is not None else "failed",
        machine={"device": device, "torch_threads": threads, "cpu_capability": capability},
        dataset={"files_sha256": config_hash(files), "files": files},
        renders={"r_0.png": "ab" * 32},
        traceback="Traceback ...",
        cost={"samples": [[0.0, 1.0, 1.0]], "ref_units": 3.0},
    )
    if per_view is not None:
        mean = sum(per_view) / len(per_view)
        rec["metrics"] = {
            "psnr": mean,
            "ssim": 0.9,
            "per_view": [{"psnr": v, "ssim": 0.9} for v in per_view],
        }
    else:
        rec["error"] = "TrainingDiverged: nan"
    return write_record(root, rec)


def results(root: Path, shift: dict | None = None, skip=(), **kw) -> Path:
    """The four cells, each configuration's per-view PSNRs shifted by ``shift[(f, i)]`` dB."""
    for (f, i), pv in BASE.items():
        if (f, i) in skip:
            continue
        d = (shift or {}).get((f, i), 0.0)
        make_record(root, f, i, [v + d for v in pv], **kw)
    return root


def run_compare(*args: str) -> tuple[int, str, str]:
    """``nvs-report compare`` in-process: status, stdout, stderr."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = report.main(["compare", *args])
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def test_identical_rerun_every_cell_exact_every_verdict_holds(tmp_path):
    ref, new = results(tmp_path / "ref"), results(tmp_path / "new", threads=1, device="cuda")
    rc, out, err = run_compare(str(ref), str(new), "--full")
    assert rc == 0, out + err
    assert "4 cells: 4 exact, 0 inside noise, 0 outside" in out
    assert "4 of 4 verdicts rechecked, all hold" in out
    # matched by configuration: another device and thread count are the same cells, named
    assert "machine.torch_threads: reference 2; rerun 1" in out
    assert "machine.device: reference cpu; rerun cuda" in out
    assert out.count("threads 2→1") == 4  # per cell, how it ran differently
    assert "toy: same files" in out


def test_rerun_inside_noise_is_marked_and_passes(tmp_path):
    ref = results(tmp_path / "ref")
    new = results(tmp_path / "new", shift={("nerf", "quadrature"): 0.3})
    rc, out, _ = run_compare(str(ref), str(new), "--full")
    assert rc == 0
    assert "3 exact, 1 inside noise, 0 outside" in out
    row = next(line for line in out.splitlines() if "| nerf " in line and "quadrature" in line)
    assert "+0.300" in row and "inside noise" in row and "tolerance" in row
    # a tighter stated tolerance puts the same difference outside noise; verdicts still hold
    rc, out, _ = run_compare(str(ref), str(new), "--tolerance", "0.1", "--full")
    assert rc == 0 and "3 exact, 0 inside noise, 1 outside" in out and "OUTSIDE noise" in out


def test_a_flipped_verdict_exits_1_and_is_named(tmp_path):
    ref = results(tmp_path / "ref")
    # nerf x ours_trapezoid falls 3 dB: below nerf x quadrature (reversed) and further below
    # plenoxels x ours_trapezoid (holds)
    new = results(tmp_path / "new", shift={("nerf", "ours_trapezoid"): -3.0})
    rc, out, err = run_compare(str(ref), str(new), "--full")
    assert rc == 1
    assert "1 do not hold" in err
    assert "toy smoke nerf: ours_trapezoid vs quadrature better -> worse" in err
    row = next(line for line in out.splitlines() if "REVERSED" in line)
    assert "ours_trapezoid" in row and "quadrature" in row and "nerf" in row
    assert "1 outside" in out


def test_verdict_to_no_difference_counts_as_changed(tmp_path):
    ref = results(tmp_path / "ref")
    # plenoxels x ours_trapezoid rises to plenoxels x quadrature's views exactly: Δ = 0
    pv_q = BASE[("plenoxels", "quadrature")]
    new = tmp_path / "new"
    results(new, skip=[("plenoxels", "ours_trapezoid")])
    make_record(new, "plenoxels", "ours_trapezoid", pv_q)
    rc, out, err = run_compare(str(ref), str(new), "--full")
    assert rc == 1 and "CHANGED" in out
    assert "plenoxels: ours_trapezoid vs quadrature worse -> no significant difference" in err


def test_cells_on_one_side_only_are_listed(tmp_path):
    ref = results(tmp_path / "ref")
    make_record(ref, "plenoxels", "quadrature", BASE[("plenoxels", "quadrature")], seed=5)
    new = results(tmp_path / "new", skip=[("nerf", "ours_trapezoid")])
    make_record(new, "ngp", "quadrature", [1.0] * 6)
    (new / "toy" / "broken").mkdir()
    (new / "toy" / "broken" / "result.json").write_text('{"status": "ok"')
    rc, out, _ = run_compare(str(ref), str(new), "--full")
    assert rc == reproduce.EXIT_PARTIAL, out  # part of the reference was not rerun
    assert "Invalid records in the rerun (ignored): 1" in out and "broken" in out
    assert "Only in the reference (not rerun): 2" in out
    assert "- toy/nerf-ours_trapezoid-smoke-s0-" in out and "plenoxels-quadrature-smoke-s5" in out
    assert "Only in the rerun (not in the reference): 1" in out and "toy/ngp-quadrature" in out
    # the pairs of the missing cell cannot be checked: listed, not failed
    assert "not in rerun" in out and "2 not in the rerun" in out


def test_a_failed_cell_on_one_side_is_listed(tmp_path):
    ref = results(tmp_path / "ref")
    new = results(tmp_path / "new", skip=[("nerf", "quadrature")])
    make_record(new, "nerf", "quadrature", None)
    rc, out, _ = run_compare(str(ref), str(new))
    assert "reference ok, rerun failed" in out and rc == reproduce.EXIT_PARTIAL


def test_seed_spread_is_the_noise_where_the_reference_ran_several_seeds(tmp_path):
    ref, new = tmp_path / "ref", tmp_path / "new"
    pv = BASE[("nerf", "quadrature")]
    for seed, d, rerun in ((0, 0.0, 0.3), (1, 0.2, 0.2 + 0.5), (2, 0.4, 0.4)):  # std 0.2
        make_record(ref, "nerf", "quadrature", [v + d for v in pv], seed)
        make_record(new, "nerf", "quadrature", [v + rerun for v in pv], seed)
    c = reproduce.check(reproduce.load_side(ref), reproduce.load_side(new))
    status = {x.seed: x.status for x in c.cells}
    assert status == {0: reproduce.INSIDE, 1: reproduce.OUTSIDE, 2: reproduce.EXACT}
    assert {(x.noise_from, round(x.noise_psnr, 9)) for x in c.cells} == {("2σ of 3 seeds", 0.4)}


def test_reference_file_is_compact_deterministic_and_compares_like_its_records(tmp_path):
    ref = results(tmp_path / "ref")
    out_a, out_b = tmp_path / "a.records.json.gz", tmp_path / "b" / "quick.records.json.gz"
    records, _ = find_records(ref)
    reproduce.write_reference(records, out_a, report="quick.md")
    reproduce.write_reference(list(reversed(records)), out_b, report="quick.md")
    assert out_a.read_bytes() == out_b.read_bytes()  # order, mtime, name: none enters the bytes
    doc = json.loads(gzip.decompress(out_a.read_bytes()))
    assert doc["format"] == reproduce.REFERENCE_FORMAT and len(doc["records"]) == 4
    r = doc["records"][0]
    assert "renders" not in r and "traceback" not in r and "_dir" not in r
    assert "samples" not in r["cost"] and r["cost"]["ref_units"] == 3.0
    assert "files" not in r["dataset"] and doc["datasets"][r["dataset"]["files_sha256"]] == FILES
    assert len(r["metrics"]["per_view"]) == 6
    # the file on either side, against a results folder or another reference file
    new = results(tmp_path / "new", shift={("nerf", "ours_trapezoid"): -3.0})
    assert run_compare(str(out_a), str(ref))[0] == 0
    assert run_compare(str(ref), str(out_a))[0] == 0
    assert run_compare(str(out_a), str(new))[0] == 1
    assert run_compare(str(out_a), str(out_b))[0] == 0


def test_export_writes_the_reference_and_a_report_leaves_it_alone(tmp_path):
    """The reference beside a committed report is written by `nvs-report export` only: the
    README's main job rewrites reports/quick.md, and its check must still find the committed
    reference."""
    ref = results(tmp_path / "ref")
    md = tmp_path / "reports" / "toy.md"
    beside = reproduce.reference_path(md)
    assert beside == tmp_path / "reports" / "toy.records.json.gz"
    assert report.main(["export", str(ref), str(beside)]) == 0
    before = beside.read_bytes()
    new = results(tmp_path / "new", shift={("nerf", "quadrature"): 0.2})
    assert report.main([str(new), "-o", str(md)]) == 0
    assert beside.read_bytes() == before
    assert json.loads(gzip.decompress(before))["report"] == "toy.md"


def test_differing_dataset_files_are_named(tmp_path):
    ref = results(tmp_path / "ref")
    other = dict(FILES, **{"train/r_3.png": "f" * 16, "test/r_0.png": "e" * 16})
    new = results(tmp_path / "new", files=other)
    rc, out, _ = run_compare(str(ref), str(new))
    assert rc == 0
    line = next(x for x in out.splitlines() if x.startswith("- toy: files differ"))
    assert "2 of 6 files: test/r_0.png, train/r_3.png" in line
    # a side without per-file digests (records from before they were kept): digests only
    side = reproduce.load_side(new)
    side.datasets = {}
    lines = reproduce.dataset_lines(reproduce.load_side(ref), side)
    assert "which files, unknown" in lines[0]


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run(
        [str(BIN / "nvs-report"), *args], cwd=cwd, capture_output=True, text=True, env=env
    )


def test_unusable_input_exits_2_in_one_line(tmp_path):
    ref = results(tmp_path / "ref")
    (tmp_path / "junk.json.gz").write_bytes(b"\x1f\x8bnot gzip at all")
    (tmp_path / "other.json").write_text('{"format": "something else"}')
    (tmp_path / "empty").mkdir()
    unrelated = tmp_path / "unrelated"
    make_record(unrelated, "dvgo", "quadrature", [1.0] * 6)
    cases = [
        (["compare", str(ref), str(tmp_path / "missing")], "no such file or folder"),
        (["compare", str(tmp_path / "junk.json.gz"), str(ref)], "not a reference records file"),
        (["compare", str(tmp_path / "other.json"), str(ref)], "not a reference records file"),
        (["compare", str(ref), str(tmp_path / "empty")], "no valid result record"),
        (["compare", str(ref), str(unrelated)], "no cell of"),
        (["compare", str(ref)], "error: the following arguments are required"),
        (["compare", str(ref), str(ref), "--tolerance", "x"], "--tolerance=x"),
        (["export", str(tmp_path / "missing"), "o.records.json.gz"], "not a folder of results"),
        (["export", str(ref), "o.txt"], "name it NAME.records.json.gz"),
        (["export", str(tmp_path / "empty"), "o.records.json.gz"], "no valid result record"),
    ]
    for args, expect in cases:
        p = cli(*args, cwd=tmp_path)
        err = p.stderr.strip()
        assert p.returncode == 2, (args, p.stdout[-500:], err)
        assert 1 <= len(err.splitlines()) <= 2 and "Traceback" not in err, err
        assert err.startswith("nvs-report") and expect in err, (args, err)


# --- cpu_kernels: the vector width torch's CPU kernels run at ---


def in_fresh_process(code: str, **env: str) -> str:
    """Run ``code`` in a new interpreter (torch fixes its kernel width once per process)."""
    e = {k: v for k, v in os.environ.items() if k != "ATEN_CPU_CAPABILITY"}
    e.update(env)
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=120
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout.strip().splitlines()[-1]


PIN = "from nvsbench.bench.cell.resources import pin_cpu_kernels as pin; import torch; "


def test_cpu_kernels_pin_takes_effect_before_the_first_dispatch():
    native = in_fresh_process("import torch; print(torch.backends.cpu.get_cpu_capability())")
    wide = in_fresh_process(PIN + "print(torch.cpu._is_avx512_supported())") == "True"
    assert in_fresh_process(PIN + "print(pin('fast'))") == native
    got = in_fresh_process(
        PIN + "pin('reproducible'); print(torch.backends.cpu.get_cpu_capability())"
    )
    assert got == ("AVX2" if wide else native)
    # the environment wins in either mode
    for mode in ("fast", "reproducible"):
        assert in_fresh_process(PIN + f"print(pin('{mode}'))", ATEN_CPU_CAPABILITY="default") == (
            "DEFAULT"
        )
    # a process that already ran a kernel cannot be pinned; one pinned cannot go back to fast
    late = PIN + "torch.ones(8).exp()\ntry:\n pin('reproducible'); print('pinned')\n"
    late += "except ValueError as e: print(e)"
    msg = in_fresh_process(late)
    assert msg == "pinned" if not wide else "already run at AVX512" in msg
    back = PIN + "pin('reproducible')\ntry:\n pin('fast'); print('fast')\n"
    back += "except ValueError as e: print(e)"
    msg = in_fresh_process(back)
    assert msg == "fast" if not wide else "run the fast cells in a process of their own" in msg


def test_a_partial_rerun_says_how_much_it_rechecked_on_one_screen(tmp_path):
    """One cell of four rerun: the verdicts it cannot recheck are counted, not passed, and the
    exit status is its own; the full tables only with --full or in the -o file."""
    ref = results(tmp_path / "ref")
    new = results(
        tmp_path / "new",
        skip=[
            ("nerf", "ours_trapezoid"),
            ("plenoxels", "quadrature"),
            ("plenoxels", "ours_trapezoid"),
        ],
    )
    rc, out, err = run_compare(str(ref), str(new), "-o", str(tmp_path / "full.md"))
    assert rc == reproduce.EXIT_PARTIAL == 3, out + err
    assert "0 of 4 verdicts rechecked, all hold (exit 3: part of the reference" in err
    assert "- cells: 1 of the reference's 4 rerun and ok on both sides: 1 exact" in out
    assert "- not rerun: 3 cells of the reference" in out
    assert (
        "- verdicts: 0 of the reference's 4 rechecked: 0 hold, 0 changed, 0 reversed; "
        "4 not rechecked" in out
    )
    assert "| nerf " not in out and "not in rerun" not in out  # no table rows by default
    full = (tmp_path / "full.md").read_text()
    assert "not in rerun" in full and "Only in the reference (not rerun): 3" in full
    # a rerun of every cell: every verdict rechecked, exit 0
    rc, _, _ = run_compare(str(ref), str(results(tmp_path / "all")))
    assert rc == 0


def test_the_summary_is_one_screen_on_a_large_reference(tmp_path):
    """Many cells and verdicts: the default output stays about a screen long; the rows that
    do not hold are named, at most MAX_NAMED of them, the rest counted."""
    ref, new = tmp_path / "ref", tmp_path / "new"
    for k in range(30):  # 30 fields, each with both integrators, one seed
        for (_, i), pv in list(BASE.items())[:2]:
            pv = [v + 0.1 * k for v in pv]
            make_record(ref, f"f{k:02d}", i, pv)
            make_record(new, f"f{k:02d}", i, [v - 5.0 if i == "ours_trapezoid" else v for v in pv])
    rc, out, _ = run_compare(str(ref), str(new))
    assert rc == 1
    assert len(out.splitlines()) <= 40, out
    assert f"- and {30 - reproduce.MAX_NAMED} more cells (--full)" in out
    assert "more verdicts (--full)" in out
    assert len(run_compare(str(ref), str(new), "--full")[1].splitlines()) > 120


def test_a_cell_outside_on_ssim_alone_says_ssim(tmp_path):
    from nvsbench.bench.records.reference import load_side
    from nvsbench.bench.records.results import write_json_atomic

    ref, new = results(tmp_path / "ref"), results(tmp_path / "new")
    rec = next(r for r in find_records(new)[0] if r["field"] == "nerf")
    path = Path(rec.pop("_dir")) / "result.json"
    rec["metrics"]["ssim"] = 0.95  # the reference's 0.9 + 0.05, beyond the 0.01 tolerance
    write_json_atomic(path, rec)
    c = reproduce.check(load_side(ref), load_side(new))
    (line,) = [ln for ln in c.lines if ln.startswith("- toy nerf ×")]
    assert "ΔSSIM +0.0500 (noise ±0.0100)" in line and "ΔPSNR" not in line, line
