"""experiment=nerf_synthetic on a fake suite, the published numbers, and Kendall's τ."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from nvsbench.bench.records.results import find_records
from nvsbench.bench.stats import published
from nvsbench.scenes import suite

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
# Two suite scenes made by nvs-scene (different generated scenes, so their numbers differ).
FAKE = {"lego": "lego_truck", "ship": "lego_brick"}
TINY = ["scene.resolution=16", "scene.n_train=6", "scene.n_val=1", "scene.n_test=2"]
# Rounding of the papers' stated means: each is printed to 0.01 dB (0.001 SSIM) from per-scene
# values that are themselves rounded, and NSVF's Table 1 rounds its 31.739 up to 31.75.
MEAN_PSNR_TOL, MEAN_SSIM_TOL = 0.015, 0.0015


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=600
    )
    if check:
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def fake_suite(tmp_path_factory) -> Path:
    """Two scenes written by nvs-scene's entry (in this process: no interpreter start-up)."""
    from nvsbench.scenes.cli import run as nvs_scene

    root = tmp_path_factory.mktemp("nerf_synthetic")
    for name, generated in FAKE.items():
        with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
            cfg = compose(
                "scene_cli", overrides=[f"scene={generated}", *TINY, f"out={root / name}"]
            )
        nvs_scene(cfg)
    (root / "chair").mkdir()  # a folder without transforms_train.json is not a scene
    return root


@pytest.fixture(scope="module")
def suite_sweep(fake_suite, tmp_path_factory):
    """The experiment on the fake suite: 2 scenes x 2 fields x quadrature at a tiny budget."""
    out = tmp_path_factory.mktemp("sweep")
    proc = run(
        "nvsbench.bench.cell.run",
        "-m",
        "experiment=nerf_synthetic",
        f"suite_root={fake_suite}",
        "scene.downscale=1",  # the fake scenes are 16 px already
        "budget=smoke",
        "budget.steps=10",
        "field=plenoxels,dvgo",
        "threads=1",
        f"results_dir={out / 'results'}",
        f"cache_dir={out / 'cache'}",
        f"hydra.callbacks.report.out_dir={out}",
    )
    return out, proc


def test_discover_lists_found_and_missing_scenes(fake_suite):
    found, missing = suite.discover(fake_suite)
    assert found == ["lego", "ship"]
    assert missing == ["chair", "drums", "ficus", "hotdog", "materials", "mic"]


def test_sweep_runs_one_cell_per_found_scene_and_field(suite_sweep):
    out, proc = suite_sweep
    recs, problems = find_records(out / "results")
    assert not problems
    cells = sorted((r["scene"], r["field"]) for r in recs)
    assert cells == [
        ("lego", "dvgo"),
        ("lego", "plenoxels"),
        ("ship", "dvgo"),
        ("ship", "plenoxels"),
    ]
    assert all(r["status"] == "ok" for r in recs)
    # Deterministic per-scene folders; the suite's location is not part of a cell's identity.
    folders = (out / "results").iterdir()
    assert sorted(p.name for p in folders if p.is_dir() and not p.name.startswith(".")) == [
        "lego",
        "ship",
    ]
    assert (out / "results" / "nvs_command.json").is_file()  # beside them, what made them
    for r in recs:
        assert "path" not in r["config"]["scene"] and "suite_root" not in r["config"]
        assert r["dataset"]["root"] == r["scene"]


def test_missing_scenes_are_named_once_and_not_recorded(suite_sweep):
    out, proc = suite_sweep
    assert proc.stderr.count("skipping missing") == 1, proc.stderr
    line = next(s for s in proc.stderr.splitlines() if "skipping missing" in s)
    assert "chair, drums, ficus, hotdog, materials, mic" in line and "2 of 8" in line
    assert "FAILED" not in proc.stderr
    assert not (out / "results" / "chair").exists()


def test_report_puts_each_scene_beside_the_papers(suite_sweep):
    out, _ = suite_sweep
    text = (out / "nerf_synthetic.md").read_text()
    assert "## Ours beside the papers, per scene (NeRF-synthetic)" in text
    assert "### `lego`" in text and "### `ship`" in text
    assert "theirs: 800×800" in text and "budget smoke on cpu" in text
    lego = text.split("### `lego`")[1].split("###")[0]
    row = next(s for s in lego.splitlines() if s.startswith("| plenoxels"))
    assert "34.10" in row and "0.975" in row  # Plenoxels' published lego PSNR and SSIM
    assert "Kendall's τ" in text and "Mean τ over scenes: quadrature" in text


def test_same_cell_has_one_identity_wherever_the_suite_sits(tmp_path):
    from nvsbench.bench.cell.run import cell_dir, identity_config
    from nvsbench.bench.records.results import config_hash

    dirs = []
    for root in (tmp_path / "a", tmp_path / "elsewhere" / "b"):
        (root / "ship").mkdir(parents=True)
        (root / "ship" / suite.SCENE_MARKER).write_text("{}")
        with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
            cfg = compose(
                "bench",
                overrides=["experiment=nerf_synthetic", f"suite_root={root}", "suite_scene=ship"],
            )
        assert cfg.scene.path == f"{root}/ship" and cfg.scene.downscale == 8
        dirs.append(cell_dir(cfg, config_hash(identity_config(cfg, "cpu"))))
    assert dirs[0] == dirs[1] and dirs[0].parent.name == "ship"


def test_missing_suite_root_is_a_one_line_error(tmp_path):
    proc = run(
        "nvsbench.bench.cell.run",
        "-m",
        "experiment=nerf_synthetic",
        "suite_root=/nonexistent/nerf_synthetic",
        f"results_dir={tmp_path}",
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such folder" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.parametrize(
    "make_root, message",
    [
        (lambda tmp: None, "suite_root is not set"),
        (lambda tmp: tmp, "none of chair, drums, ficus, hotdog, lego, materials, mic, ship"),
    ],
)
def test_unset_or_empty_suite_root_exits_with_one_line(make_root, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        suite.sweep_scenes(make_root(tmp_path))
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err and err.strip().count("\n") == 0, err


def test_one_cell_of_a_scene_not_in_the_suite_is_a_one_line_error(fake_suite, capsys):
    with pytest.raises(SystemExit) as e:
        suite.scene_path(fake_suite, "drums")
    err = capsys.readouterr().err
    assert e.value.code == 2 and "suite_scene=drums" in err and "found: lego, ship" in err
    assert suite.scene_path(fake_suite, "ship") == str(fake_suite / "ship")
    assert suite.scene_path(None, "ship") is None  # the config resolves without a suite_root


def test_kendall_tau_matches_a_hand_computed_example():
    # Pairs: (a,b) (a,c) (a,d) (b,d) (c,d) concordant, (b,c) discordant: tau = (5 - 1) / 6.
    ours = {"a": 30.0, "b": 29.0, "c": 28.0, "d": 27.0}
    papers = {"a": 33.0, "b": 31.0, "c": 32.0, "d": 30.0, "e": 35.0}  # e: not ours, ignored
    tau, n = published.kendall_tau(ours, papers)
    assert n == 4 and tau == pytest.approx(4 / 6)
    assert published.discordant_pairs(ours, papers) == ["b > c"]
    assert published.kendall_tau({"a": 1.0}, papers)[1] == 1
    reversed_ = {f: -v for f, v in papers.items()}
    assert published.kendall_tau(reversed_, papers)[0] == pytest.approx(-1.0)


def test_rank_agreement_and_its_mean_over_scenes():
    papers = published.load_papers()
    # lego, papers: dvgo 34.64 > plenoxels 34.10 > nerf 32.54; ours the same order -> tau 1.
    # ship, papers: plenoxels 29.62 > dvgo 29.13 > nerf 28.65; ours nerf > dvgo > plenoxels -> -1.
    ok = pd.DataFrame(
        [
            ("lego", "quadrature", "dvgo", 25.0, 0.9),
            ("lego", "quadrature", "plenoxels", 24.0, 0.9),
            ("lego", "quadrature", "nerf", 23.0, 0.9),
            ("ship", "quadrature", "plenoxels", 20.0, 0.8),
            ("ship", "quadrature", "dvgo", 21.0, 0.8),
            ("ship", "quadrature", "nerf", 22.0, 0.8),
        ],
        columns=["scene", "integrator", "field", "psnr", "ssim"],
    )
    agree = published.rank_agreement(ok, papers).set_index("scene")
    assert agree.loc["lego", "tau"] == pytest.approx(1.0)
    assert agree.loc["ship", "tau"] == pytest.approx(-1.0)
    assert agree.loc["lego", "disagreements"] == "none"
    assert agree.loc["ship", "fields"] == 3
    assert published.mean_tau(agree.reset_index()) == {"quadrature": (pytest.approx(0.0), 2)}


def test_every_paper_file_cites_its_table_and_its_scenes_average_to_its_mean():
    papers = published.load_papers()
    assert list(papers) == ["nerf", "nerf_sh", "nsvf", "dvgo", "plenoxels", "ngp", "gaussians"]
    for field, p in papers.items():
        assert (CONFIGS / "field" / f"{field}.yaml").exists(), field
        assert set(p["scenes"]) == set(suite.NERF_SYNTHETIC_SCENES), field
        psnr = [m["psnr"] for m in p["scenes"].values()]
        assert sum(psnr) / len(psnr) == pytest.approx(p["mean"]["psnr"], abs=MEAN_PSNR_TOL), field
        ssim = [m["ssim"] for m in p["scenes"].values()]
        if p["mean"]["ssim"] is None:
            assert all(s is None for s in ssim), field
        else:
            assert sum(ssim) / len(ssim) == pytest.approx(p["mean"]["ssim"], abs=MEAN_SSIM_TOL)


def test_report_reads_the_published_means_and_the_seed_study_from_configs():
    from nvsbench.bench.report.tables import PAPERS_PUBLISHED, SEED_PUBLISHED

    assert ("dvgo", "DVGO (Sun et al. 2022)", 31.95, 0.957) in PAPERS_PUBLISHED
    assert ("ngp", "Instant-NGP (Müller et al. 2022)", 33.18, None) in PAPERS_PUBLISHED
    assert SEED_PUBLISHED["nerf_square"] == ("+ square activation", 27.82)
    assert len(SEED_PUBLISHED) == 5


def test_a_paper_file_without_its_table_is_refused(tmp_path):
    (tmp_path / "x.yaml").write_text("field: x\nlabel: X\nscenes: {lego: {psnr: 30}}\n")
    with pytest.raises(published.PublishedError, match="missing key"):
        published.load_papers(tmp_path)


def test_no_suite_scene_means_no_section():
    df = pd.DataFrame(
        [{"scene": "lego_truck", "field": "nerf", "integrator": "quadrature", "status": "ok"}]
    )
    assert published.published_section(df, []) == []
