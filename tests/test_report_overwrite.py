"""Nothing committed is written over by default: nvs-report writes beside its results without
-o, and every command that writes a report refuses a git-tracked target without --overwrite."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from records_helpers import PROTOCOL, record, write_record

from nvsbench.bench.records import console
from nvsbench.bench.report import overwrite
from nvsbench.bench.report import writer as report

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _results(root: Path) -> Path:
    config = {"field": {"name": "nerf"}, "integrator": {"name": "quadrature"}, "seed": 0}
    rec = record("nerf", "quadrature", config, "nerf-quadrature", protocol=PROTOCOL)
    rec["metrics"] = {"psnr": 20.0, "ssim": 0.9}
    write_record(root, rec)
    return root


def _repo(root: Path, *tracked: str) -> Path:
    """A git repository at ``root`` whose ``tracked`` files are committed."""
    root.mkdir(parents=True, exist_ok=True)
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(root)]
    subprocess.run([*git, "init", "-q"], check=True)
    for name in tracked:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("committed\n")
    subprocess.run([*git, "add", *tracked], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "reports"], check=True)
    return root


def test_without_o_the_report_goes_beside_its_results(tmp_path, monkeypatch):
    results = _results(tmp_path / "results" / "quick")
    monkeypatch.chdir(tmp_path)
    assert report.main([str(results)]) == 0
    assert (results / "quick.md").read_text().startswith("# Benchmark report: quick")
    assert not (tmp_path / "reports").exists()


def test_an_empty_results_folder_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert report.main([str(tmp_path / "empty"), "-o", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no result records" in err
    assert not (tmp_path / "r.md").exists()


@needs_git
def test_untracked_and_outside_a_repository_nothing_is_tracked(tmp_path):
    repo = _repo(tmp_path / "repo", "reports/quick.md")
    (repo / "reports" / "new.md").write_text("x")
    assert overwrite.tracked(repo / "reports" / "quick.md")
    assert not overwrite.tracked(repo / "reports" / "new.md")
    assert not overwrite.tracked(repo / "reports" / "absent.md")
    (tmp_path / "loose.md").write_text("x")
    assert not overwrite.tracked(tmp_path / "loose.md")


@needs_git
def test_a_tracked_report_is_replaced_only_with_overwrite(tmp_path, capsys):
    repo = _repo(tmp_path / "repo", "reports/quick.md")
    results, out = _results(tmp_path / "results"), repo / "reports" / "quick.md"
    assert report.main([str(results), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err and "tracked by git" in err
    assert out.read_text() == "committed\n"
    assert report.main([str(results), "-o", str(out), "--overwrite"]) == 0
    assert out.read_text().startswith("# Benchmark report")


@needs_git
def test_tracked_figures_or_page_count_as_the_report(tmp_path):
    repo = _repo(tmp_path / "repo", "reports/q_files/a.png", "reports/q.html")
    results = _results(tmp_path / "results")
    assert report.main([str(results), "-o", str(repo / "reports" / "q.md")]) == 2
    (repo / "reports" / "q_files" / "a.png").unlink()
    subprocess.run(["git", "-C", str(repo), "rm", "-q", "--cached", "reports/q_files/a.png"])
    assert report.main([str(results), "-o", str(repo / "reports" / "q.md")]) == 0
    assert report.main([str(results), "-o", str(repo / "reports" / "q.md"), "--html"]) == 2


@needs_git
def test_export_refuses_a_tracked_reference_without_overwrite(tmp_path, capsys):
    repo = _repo(tmp_path / "repo", "reports/quick.records.json.gz")
    results, out = _results(tmp_path / "results"), repo / "reports" / "quick.records.json.gz"
    assert console.export_main([str(results), str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert console.export_main([str(results), str(out), "--overwrite"]) == 0


@needs_git
def test_the_sweep_callback_keeps_a_tracked_report_unless_told(tmp_path, capsys):
    from omegaconf import OmegaConf

    repo = _repo(tmp_path / "repo", "reports/quick.md")
    results = _results(tmp_path / "results")
    cfg = OmegaConf.create({"results_dir": str(results)})
    report.ReportCallback("quick", out_dir=str(repo / "reports")).on_multirun_end(cfg)
    assert (repo / "reports" / "quick.md").read_text() == "committed\n"
    assert (results / "quick.md").exists()
    said = capsys.readouterr().out
    assert "tracked by git" in said and "--overwrite" in said
    cb = report.ReportCallback("quick", out_dir=str(repo / "reports"), overwrite=True)
    cb.on_multirun_end(cfg)
    assert (repo / "reports" / "quick.md").read_text().startswith("# Benchmark report")


def test_the_main_job_regenerates_its_report_and_the_others_keep_theirs():
    from omegaconf import OmegaConf

    from nvsbench.configs import CONFIG_DIR

    for p in sorted(Path(CONFIG_DIR, "experiment").glob("*.yaml")):
        cb = (OmegaConf.load(p).get("hydra") or {}).get("callbacks", {}).get("report")
        if cb is None or cb.get("out_dir") != "reports":
            continue
        assert cb.get("overwrite") is (p.stem == "quick"), p.name


@needs_git
def test_nvs_perf_refuses_a_tracked_perf_table_without_overwrite(tmp_path, capsys):
    from nvsbench.bench.perf import cli as perf

    repo = _repo(tmp_path / "repo", "reports/perf.md")
    assert perf.main(["-o", str(repo / "reports")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err
    assert (repo / "reports" / "perf.md").read_text() == "committed\n"


@needs_git
def test_the_1d_study_refuses_a_tracked_report_before_it_runs(tmp_path):
    import sys

    repo = _repo(tmp_path / "repo", "reports/oned.md")
    for args, flag in (
        (["-m", "nvsbench.bench.oned.cli", "out=reports"], "add overwrite=true"),
        (
            ["-m", "nvsbench.bench.cell.run", "experiment=oned", "oned_out=reports"],
            "add oned_overwrite=true",
        ),
    ):
        p = subprocess.run(
            [sys.executable, *args], cwd=repo, capture_output=True, text=True, timeout=300
        )
        err = p.stderr.strip()
        assert p.returncode == 2 and len(err.splitlines()) == 1, (p.stdout[-300:], err)
        assert "tracked by git" in err and flag in err, err
        assert (repo / "reports" / "oned.md").read_text() == "committed\n"


def test_a_sweep_without_records_writes_no_report(tmp_path, capsys):
    from omegaconf import OmegaConf

    (tmp_path / "results").mkdir()
    cb = report.ReportCallback(name="empty", out_dir=str(tmp_path / "reports"))
    cb.on_multirun_end(OmegaConf.create({"results_dir": str(tmp_path / "results")}))
    err = capsys.readouterr().err
    assert "no result records" in err and "no report written" in err
    assert not (tmp_path / "reports").exists() and not list(tmp_path.rglob("*.md"))
