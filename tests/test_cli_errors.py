"""Every console script refuses a misused command line with one stderr line naming the key and
the fix, a non-zero exit and no traceback, before any work (no dataset, no output written)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A working folder with a file where a folder is expected and a non-empty folder."""
    root = tmp_path_factory.mktemp("cli")
    (root / "a_file").write_text("")
    (root / "full").mkdir()
    (root / "full" / "x").write_text("")
    (root / "results").mkdir()
    return root


def refused(work: Path, script: str, *args: str, expect: str) -> str:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    proc = subprocess.run(
        [str(BIN / script), *args], cwd=work, capture_output=True, text=True, env=env, timeout=300
    )
    err = proc.stderr.strip()
    assert proc.returncode != 0, proc.stdout[-2000:] + err[-2000:]
    assert 1 <= len(err.splitlines()) <= 2, err
    assert "Traceback" not in err and "HYDRA_FULL_ERROR" not in err, err
    assert err.startswith(f"{script}: ") and expect in err, err
    assert not (work / ".cache").exists(), "a dataset cache was created"
    return err


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["threads=0"], "threads=0: must be an integer >= 1 or null (cores / n_jobs)"),
        (["cpu_kernels=wide"], "cpu_kernels=wide: choose one of"),
        (["field=nope"], "field=nope: no such option; choose one of dvgo"),
        (["seed==1"], "override 'seed==1': cannot be parsed"),
        (["sed=1"], "sed=1: no such key (did you mean seed?)"),
        (["results_dir=a_file/results"], "results_dir=a_file/results: cannot be created"),
        # a sweep whose every cell is wrong never reaches its first cell
        (["-m", "integrator=quadrature,ours_mis", "curve.points=-1"], "curve.points=-1"),
    ],
)
def test_nvs_bench(work, args, expect):
    refused(work, "nvs-bench", *args, expect=expect)
    assert not list((work / "results").iterdir())


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        ([], "out=???: required"),
        (["out=full"], "out=full: folder is not empty; pass overwrite=true"),
    ],
)
def test_nvs_scene(work, args, expect):
    refused(work, "nvs-scene", *args, expect=expect)
    assert not (work / "o").exists()


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["out=o", "seeds=0"], "seeds=0: must be an integer >= 1"),
        (["out=a_file/o"], "out=a_file/o: cannot be created"),
    ],
)
def test_nvs_oned(work, args, expect):
    refused(work, "nvs-oned", *args, expect=expect)
    assert not (work / "o").exists()


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["nope"], "results_dir=nope: not a folder of results"),
        (["results", "-o", "a_file/r.md"], "--out=a_file/r.md: cannot be written"),
        (["results", "--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_nvs_report(work, args, expect):
    refused(work, "nvs-report", *args, expect=expect)


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--fields", "nerf,nope"], "--fields=nope: choose one of dvgo"),
        (["--set", "sed=1"], "sed=1: no such key"),
    ],
)
def test_nvs_perf(work, args, expect):
    refused(work, "nvs-perf", *args, expect=expect)
    assert not (work / "reports").exists()


# The other misuses of the argparse scripts, in process (same code path, no interpreter start).


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["results", "--expect-cells", "-1"], "--expect-cells=-1: must be an integer >= 0"),
        (["results", "--at-time", "0,5"], "--at-time=0,5: give positive seconds"),
        (["results", "--section", "nope.md"], "--section=nope.md: no such file"),
        (["results", "-o", "results"], "--out=results: is a folder; give a file path"),
    ],
)
def test_nvs_report_in_process(work, capsys, monkeypatch, args, expect):
    from nvsbench.bench.report import writer as report

    monkeypatch.chdir(work)
    assert report.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("nvs-report: ") and expect in err, err


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--threads", "0"], "--threads=0: must be an integer >= 1"),
        (["--steps", "0"], "--steps=0: must be an integer >= 1"),
        (["--device", "gpu"], "--device=gpu: choose auto, cpu, cuda or cuda:N"),
        (["--integrators", "quadrature", "--baseline", "ours_mis"], "--baseline=ours_mis"),
        (["-o", "a_file/x"], "--out=a_file/x: cannot be created"),
        (["--cache-dir", "a_file"], "--cache-dir=a_file: exists and is not a folder"),
        (
            ["--integrators", "quadrature", "--set", "integrator.impl.n_samples=0"],
            "integrator.impl.n_samples=0: must be",
        ),
        (["--set", "seed==1"], "override 'seed==1': cannot be parsed"),
        (
            ["--fields", "nerf", "--integrators", "quadrature", "--warmup-budget", "nope"],
            "--warmup-budget=nope: field nerf has no steps.nope",
        ),
    ],
)
def test_nvs_perf_in_process(work, capsys, monkeypatch, args, expect):
    from nvsbench.bench.perf import cli as perf

    monkeypatch.chdir(work)
    assert perf.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("nvs-perf: ") and expect in err, err
    assert not (work / "reports").exists() and not (work / ".cache").exists()
