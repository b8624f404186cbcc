"""The command behind a results folder, ``nvs-report reproduce`` and ``nvs-report index``.

A real sweep (one plenoxels cell on the cached 32 px brick) records its command; its export
carries it; ``reproduce`` reruns it into a fresh folder and finds every cell exact. The index
is computed from reference records built here, so its verdicts and costs are known in advance.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import json
import subprocess
import sys
from pathlib import Path

from test_reproduce import BASE, results

from nvsbench.bench.records import command as C
from nvsbench.bench.records import rerun
from nvsbench.bench.records.reference import load_side, reference_doc, write_reference
from nvsbench.bench.records.reproduce import EXIT_PARTIAL, check
from nvsbench.bench.records.results import find_records
from nvsbench.bench.report import index as I
from nvsbench.bench.report import writer as report


def run_main(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = report.main(list(args))
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def test_the_command_keeps_what_computes_and_drops_where_files_go():
    ov = [
        "experiment=quick",
        "field=dvgo,nerf",
        "results_dir=/x/results",
        "cache_dir=/x/cache",
        "hydra.callbacks.report.out_dir=/x",
        "hydra.callbacks.report.overwrite=true",
        "hydra.sweep.dir=/x/multirun",
        "budget.steps=10",
    ]
    assert C.computing(ov) == ["experiment=quick", "field=dvgo,nerf", "budget.steps=10"]
    assert C.command_line(["a=b c"]) == "nvs-bench -m 'a=b c'"
    entry = {
        "overrides": ["experiment=quick", "field=dvgo,nerf"],
        "command": "x",
        "experiment": "quick",
    }
    got = C.rerun_overrides(entry, Path("/r/results"), Path("/r"), ["field=nerf"])
    # the sample's field replaces the sweep's; the places are the fresh folder's
    assert got == [
        "experiment=quick",
        "field=nerf",
        "results_dir=/r/results",
        "hydra.callbacks.report.out_dir=/r",
    ]
    # a sweep without an experiment has no report to place
    bare = C.rerun_overrides({"overrides": ["field=nerf"]}, Path("/r/results"), Path("/r"), [])
    assert bare == ["field=nerf", "results_dir=/r/results"]


def test_commands_are_kept_once_each_and_travel_with_the_reference(tmp_path):
    ref = results(tmp_path / "ref")
    a = {"command": "nvs-bench -m experiment=x scene=a", "overrides": ["experiment=x"]}
    b = {"command": "nvs-bench -m experiment=x scene=b", "overrides": ["experiment=x"]}
    for e in (a, b, a):
        C.record_command(ref, e)
    assert [c["command"] for c in C.read_commands(ref)] == [b["command"], a["command"]]
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / C.COMMAND_NAME).write_text("{not json")
    assert C.read_commands(tmp_path / "junk") == []
    records, _ = find_records(ref)
    # no command: the document (and so the bytes) of a reference made before commands
    assert "commands" not in reference_doc(records, "r.md")
    out = write_reference(records, tmp_path / "r.records.json.gz", "r.md", C.read_commands(ref))
    doc = json.loads(gzip.decompress(out.read_bytes()))
    assert [c["command"] for c in doc["commands"]] == [b["command"], a["command"]]
    assert [c["command"] for c in load_side(out).commands] == [b["command"], a["command"]]
    assert [c["command"] for c in load_side(ref).commands] == [b["command"], a["command"]]


def test_the_report_header_names_the_command_threads_and_dataset(tmp_path):
    ref = results(tmp_path / "ref")
    C.record_command(
        ref,
        {"command": "nvs-bench -m experiment=toy", "overrides": ["experiment=toy"], "threads": 2},
    )
    out, _, _ = report.write_report(ref, tmp_path / "toy.md", title="toy", question="Which?")
    text = out.read_text()
    assert "**Question.** Which?" in text
    assert (
        "Command: `nvs-bench -m experiment=toy` (2 torch thread(s), pinned by the experiment's "
        "config)" in text
    )
    assert "`nvs-report reproduce toy`" in text
    # the toy scene has no scene config: its digest is named, and that nothing is expected
    assert "Dataset generation: `toy` " in text and "configs/scene names no digest" in text


def test_a_sample_is_not_partial_but_fails_on_a_cell_outside_noise(tmp_path):
    ref = load_side(results(tmp_path / "ref"))
    near = load_side(results(tmp_path / "near", skip=list(BASE)[1:]))
    far = load_side(results(tmp_path / "far", skip=list(BASE)[1:], shift={list(BASE)[0]: 3.0}))
    c = check(ref, near)
    assert c.exit_status == EXIT_PARTIAL
    assert rerun.sample_status(c, sample=True) == 0
    assert rerun.sample_status(c, sample=False) == EXIT_PARTIAL
    assert rerun.sample_status(check(ref, far), sample=True) == 1


def test_reproduce_refuses_misuse_in_one_line(tmp_path):
    (tmp_path / "reports").mkdir()
    ref = results(tmp_path / "ref")
    records, _ = find_records(ref)
    write_reference(records, tmp_path / "reports" / "old.records.json.gz", "old.md")
    held = tmp_path / "held"
    results(held)
    cases = [
        (["nope"], "no reports/nope.records.json.gz; reports with reference records: old"),
        (["old", "field"], "give nvs-bench overrides KEY=VALUE"),
        (["old", "--out", str(held)], "holds records already"),
        (["old"], "names no command"),
    ]
    import os

    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for args, expect in cases:
            rc, out, err = run_main("reproduce", *args)
            assert rc == 2, (args, out, err)
            assert expect in err and len(err.strip().splitlines()) <= 2, (args, err)
    finally:
        os.chdir(cwd)


def test_a_sweep_records_its_command_and_reproduce_reruns_it_exactly(tmp_path, lego_brick_32):
    """End to end: a real one-cell multirun, its export, and ``reproduce`` into a fresh
    folder (every cell exact: same seed, same data, same code)."""
    first = tmp_path / "first"
    args = [
        "scene=blender",
        f"scene.path={lego_brick_32.root}",
        "field=plenoxels",
        "integrator=quadrature",
        "budget=smoke",
        "budget.steps=20",
        "budget.test_views=1",
        "threads=1",
    ]
    run = [sys.executable, "-m", "nvsbench.bench.cell.run", "-m", *args]
    p = subprocess.run([*run, f"results_dir={first}"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Callback" not in p.stderr, p.stderr[-2000:]  # every Hydra hook of ours exists
    (kept,) = C.read_commands(first)
    assert kept["overrides"] == args and kept["threads"] == 1
    assert kept["command"] == "nvs-bench -m " + " ".join(args)
    reports = tmp_path / "reports"
    rc, _, err = run_main("export", str(first), str(reports / "brick.records.json.gz"))
    assert rc == 0, err
    rc, out, err = run_main("reproduce", "brick", "--reports", str(reports), "--dry-run")
    assert rc == 0 and f"nvs-bench -m {' '.join(args)} results_dir=results/reproduce/" in out
    fresh = tmp_path / "fresh"
    p = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from nvsbench.bench.report.writer import main; sys.exit(main())",
            "reproduce",
            "brick",
            "--reports",
            str(reports),
            "--out",
            str(fresh),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-2000:])
    assert "1 exact, 0 inside noise, 0 outside" in p.stdout
    assert (fresh / "compare.md").is_file() and find_records(fresh / "results")[0]


def _published(reports: Path, name: str, root: Path, shift=None) -> None:
    records, _ = find_records(results(root, shift=shift))
    (reports / f"{name}.md").write_text(f"# Benchmark report: {name}\n")
    write_reference(
        records,
        reports / f"{name}.records.json.gz",
        f"{name}.md",
        [{"command": f"nvs-bench -m experiment={name}", "overrides": [f"experiment={name}"]}],
    )


def test_the_index_is_computed_from_configs_and_records(tmp_path, monkeypatch):
    reports = tmp_path / "reports"
    reports.mkdir()
    _published(reports, "quick", tmp_path / "q")
    (reports / "standard.md").write_text(
        "# Benchmark report: standard\n\n- datasets (scene, sha256 of its files): "
        "lego_truck a871b23a7763\n"
    )
    (reports / "oned.md").write_text("# 1D integrator study\n")
    lines = I.index_lines(reports)
    text = "\n".join(lines)
    # the table: cells, CPU hours from the records, threads, digest, links
    row = next(ln for ln in lines if ln.startswith("| quick |"))
    assert "| 4 | 0.00 | 0.00 | 2 | toy " in row and "[records](quick.records.json.gz)" in row
    # the headline verdict computed from the records: plenoxels x quadrature is best by > 1 dB
    assert "best PSNR **plenoxels × quadrature**" in text and "ahead beyond noise" in text
    assert "`nvs-report reproduce quick`" in text and "`nvs-bench -m experiment=quick`" in text
    # the question is the experiment config's
    assert "Which field × integrator gives the best test PSNR" in text
    # a report without records is listed as such, with the digests it names
    assert "- **standard**" in text and "lego_truck a871b23a7763" in text
    assert "- [oned.md](oned.md): 1D integrator study" in text
    # experiments without a committed report are not listed
    assert "| matrix |" not in text and "**matrix**" not in text
    rc, _, err = run_main("index", "--reports", str(reports), "--check")
    assert rc == 1 and "run nvs-report index" in err
    rc, out, _ = run_main("index", "--reports", str(reports))
    assert rc == 0 and (reports / "index.html").is_file()
    assert (reports / "index.md").read_text() == text
    rc, out, _ = run_main("index", "--reports", str(reports), "--check")
    assert rc == 0 and "up to date" in out
    rc, _, err = run_main("index", "--reports", str(tmp_path / "missing"))
    assert rc == 2 and "--reports" in err


def test_the_committed_index_is_what_the_committed_records_give():
    root = Path(__file__).resolve().parents[1] / "reports"
    assert "\n".join(I.index_lines(root)) == (root / "index.md").read_text(), (
        "reports/index.md is stale: run nvs-report index"
    )


def test_the_header_samples_the_fastest_cell_and_experiment_takes_its_reports_options(tmp_path):
    ref = results(tmp_path / "ref")
    records, _ = find_records(ref)
    fast = next(r for r in records if (r["field"], r["integrator"]) == ("plenoxels", "quadrature"))
    fast["timing"]["train_s"] = 0.5
    from nvsbench.bench.records.results import write_json_atomic

    write_json_atomic(Path(fast.pop("_dir")) / "result.json", fast)
    C.record_command(ref, {"command": "nvs-bench -m x=1", "overrides": ["x=1"]})
    out = tmp_path / "r.md"
    rc, _, err = run_main(str(ref), "-o", str(out), "--experiment", "gaussians")
    assert rc == 0, err
    text = out.read_text()
    assert text.startswith("# Benchmark report: gaussians")  # the experiment's report name
    assert "**Question.** 3D Gaussians trained by the rasteriser" in text
    assert "`nvs-report reproduce gaussians field=plenoxels integrator=quadrature`" in text
    rc, _, err = run_main(str(ref), "-o", str(out), "--experiment", "nope")
    assert rc == 2 and "--experiment=nope" in err and "quick" in err
