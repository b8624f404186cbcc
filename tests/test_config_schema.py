"""The config schema (bench/config/schema.py): every shipped config passes, each misuse is one
``ConfigError`` naming the key, and the preflight of the Hydra apps (bench/config/entry.py) refuses
a misused command line in one line before any work. Compose only: nothing trains."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nvsbench.bench.cell.run import identity_config  # registers the suite resolvers
from nvsbench.bench.config import entry
from nvsbench.bench.config import schema as S
from nvsbench.bench.records.results import config_hash
from nvsbench.configs import CONFIG_DIR


def compose_bench(*overrides: str, hydra_node: bool = True):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("bench", overrides=list(overrides), return_hydra_config=hydra_node)


@pytest.fixture(scope="module")
def default_cfg():
    return compose_bench(hydra_node=False)


@pytest.fixture
def suite_root(tmp_path) -> Path:
    """A NeRF-synthetic root holding one scene folder (the marker file is all the sweep reads)."""
    (tmp_path / "suite" / "lego").mkdir(parents=True)
    (tmp_path / "suite" / "lego" / "transforms_train.json").write_text("{}")
    return tmp_path / "suite"


# --- every shipped config passes ---------------------------------------------------------------


@pytest.mark.parametrize("name", S.options("field"))
def test_every_field_config_passes(name):
    S.check_field(OmegaConf.load(CONFIG_DIR / "field" / f"{name}.yaml"))


@pytest.mark.parametrize("name", S.options("integrator"))
def test_every_integrator_config_passes(name):
    S.check_integrator(OmegaConf.load(CONFIG_DIR / "integrator" / f"{name}.yaml"))


@pytest.mark.parametrize("name", S.options("budget"))
def test_every_budget_config_passes(name):
    S.check_budget(OmegaConf.load(CONFIG_DIR / "budget" / f"{name}.yaml"))


@pytest.mark.parametrize("name", S.options("scene"))
def test_every_scene_config_passes(name, tmp_path):
    node = OmegaConf.load(CONFIG_DIR / "scene" / f"{name}.yaml")
    if node.kind == "blender":
        node.path = str(tmp_path)  # its one required value
    S.check_scene(node)


@pytest.mark.parametrize("name", S.options("volume1d"))
def test_every_volume1d_profile_passes(name):
    S.check_volume1d_name(name, "scene")


@pytest.mark.parametrize("experiment", S.options("experiment"))
def test_every_experiment_composition_passes(experiment, suite_root, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative output folders resolve against a writable cwd
    extra = [f"suite_root={suite_root}"] if experiment == "nerf_synthetic" else []
    S.check_bench(compose_bench(f"experiment={experiment}", *extra))


def test_default_and_component_compositions_pass(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    S.check_bench(compose_bench())
    S.check_bench(compose_bench("field=nerf", "integrator=ours_mis", "budget=smoke", "seed=3"))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        S.check_oned(compose("oned", return_hydra_config=True))
        S.check_scene_cli(compose("scene_cli", overrides=[f"out={tmp_path / 'new'}"]))


def test_checking_changes_neither_the_config_nor_its_hash(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for overrides in ([], ["experiment=smoke", "field=ngp", "integrator=hierarchical"]):
        cfg = compose_bench(*overrides, hydra_node=False)
        before = OmegaConf.to_container(cfg)
        h = config_hash(identity_config(cfg, "cpu"))
        S.check_bench(cfg)
        assert OmegaConf.to_container(cfg) == before
        assert config_hash(identity_config(cfg, "cpu")) == h


# --- misuses: one ConfigError naming the key -------------------------------------------------

MISUSES = [
    ("threads=0", "threads", "integer >= 1 or null"),
    ("threads=two", "threads", "integer >= 1 or null"),
    ("n_jobs=0", "n_jobs", ">= 1"),
    ("seed=1.5", "seed", "integer"),
    ("seed=-1", "seed", "integer"),
    ("seed=abc", "seed", "integer"),
    ("device=gpu", "device", "auto, cpu, cuda or cuda:N"),
    ("device=cuda:x", "device", "cuda:N"),
    ("curve.points=-1", "curve.points", ">= 0"),
    ("curve.split=dev", "curve.split", "train, val, test"),
    ("eval.chunk_rays=0", "eval.chunk_rays", ">= 1"),
    ("claim_timeout_s=0", "claim_timeout_s", "> 0"),
    ("progress=sometimes", "progress", "auto, true or false"),
    ("rerun=yes", "rerun", "true or false"),
    ("task=train", "task", "cell, oned"),
    ("budget.steps=-5", "budget.steps", ">= 1 or null"),
    ("budget.test_views=0", "budget.test_views", ">= 1"),
    ("scene.resolution=0", "scene.resolution", ">= 1"),
    ("scene.n_train=1.5", "scene.n_train", "integer"),
    ("scene.fov_deg=180", "scene.fov_deg", "< 180"),
    ("scene.name=lego_castle", "scene.name", "lego_truck"),
    ("scene.min_elevation_deg=89", "scene.min_elevation_deg", "max_elevation_deg"),
    ("integrator.n_color=0", "integrator.n_color", ">= 1"),
    ("field.optim.lr=-1", "field.optim.lr", "> 0"),
    ("field.optim.batch_rays=0", "field.optim.batch_rays", ">= 1"),
    ("field.steps.quick=-3", "field.steps.quick", ">= 1"),
    ("field.impl.resolution=0", "field.impl.resolution", ">= 1"),
    ("field.impl.sh_degree=two", "field.impl.sh_degree", "integer"),
    ("field.impl.upsample_at=[1.5]", "field.impl.upsample_at", "<= 1"),
    ("+field.impl.colour=1", "field.impl.colour", "allowed: resolution"),
    ("field.impl._target_=nvsbench.methods.fields.nope.Nope", "field.impl._target_", "import"),
    ("+budget.wall_s=10", "budget.reference", "required with wall_s"),
    ("+field.lr=1", "field.lr", "allowed in field: name, impl, optim, steps"),
    ("+sed=1", "sed", "allowed in the top level"),
    ("scene=blender", "scene.path", "required"),
    ("results_dir=${nope}", "results_dir", "interpolation fails"),
]


@pytest.mark.parametrize(("override", "key", "allowed"), MISUSES)
def test_a_misuse_is_one_error_naming_key_value_and_what_is_allowed(override, key, allowed):
    cfg = compose_bench(override)
    with pytest.raises(S.ConfigError) as info:
        S.check_bench(cfg, here=False)
    message = str(info.value)
    assert info.value.key == key and message.startswith(f"{key}="), message
    assert allowed in message and "\n" not in message


def test_unwritable_output_folders_are_refused(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for key in ("results_dir", "cache_dir"):
        with pytest.raises(S.ConfigError, match=f"^{key}=.*is not a folder"):
            S.check_bench(compose_bench(f"{key}={blocker / 'sub'}"))
        with pytest.raises(S.ConfigError, match=f"^{key}=.*exists and is not a folder"):
            S.check_bench(compose_bench(f"{key}={blocker}"))
    with pytest.raises(S.ConfigError, match="^out=.*is not a folder"):
        S.writable_dir("out", blocker / "x")
    with pytest.raises(S.ConfigError, match="^--out=.*is a folder"):
        S.writable_file("--out", tmp_path)
    S.writable_dir("out", tmp_path / "new" / "deeper")  # creatable: fine
    S.writable_file("--out", tmp_path / "new" / "report.md")


def test_read_only_parent_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        import os

        if os.access(ro, os.W_OK):
            pytest.skip("this user writes into read-only folders (root)")
        with pytest.raises(S.ConfigError, match="is not writable"):
            S.writable_dir("results_dir", ro / "results")
    finally:
        ro.chmod(0o755)


def test_cuda_asked_for_where_there_is_none_is_refused_only_for_local_jobs():
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(S.ConfigError, match="^device=cuda: CUDA is not available"):
        S.check_device("cuda")
    S.check_device("cuda:1", here=False)  # a remote launcher's machine may have it


def test_oned_misuses():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cases = [
            ("seeds=0", "seeds"),
            ("n_values=[4,-1]", "n_values"),
            ("scenes=[fog,nope]", "scenes[1]"),
            ("estimators.quadrature.integrator=nope", "estimators.quadrature.integrator"),
            ("+estimators.ours_mis.kwargs.unifrom_fraction=0.5", "estimators.ours_mis.kwargs"),
            ("floor_study.compare=[nope]", "floor_study.compare"),
            ("estimators.ours_mis_half.kwargs.uniform_fraction=2", "estimators.ours_mis_half"),
        ]
        for override, key in cases:
            cfg = compose("oned", overrides=[override])
            with pytest.raises(S.ConfigError) as info:
                S.check_oned(cfg)
            assert info.value.key.startswith(key), (override, str(info.value))


def test_volume1d_profile_misuses():
    good = OmegaConf.load(CONFIG_DIR / "volume1d" / "wall.yaml")
    for key, value, match in (
        ("t", [2.0, 1.0, 3.0, 4.0, 5.0, 6.0], "strictly increasing"),
        ("sigma", [0.0, -1.0, 1.0, 1.0, 0.0, 0.0], ">= 0"),
        ("rgb", [[0.5, 0.5]] * 6, r"\[r, g, b\]"),
        ("sigma", [0.0, 1.0], "needs 6 entries"),
    ):
        node = good.copy()
        node[key] = value
        with pytest.raises(S.ConfigError, match=f"^p.{key}=.*{match}"):
            S.check_volume1d(node, "p")


# --- the preflight, in process -----------------------------------------------------------------


def preflight_error(capsys, argv, prog="nvs-bench", name="bench", check=S.check_bench) -> str:
    with pytest.raises(SystemExit) as info:
        entry.hydra_preflight(prog, name, check, argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["seed==1"], "override 'seed==1': cannot be parsed"),
        (["foo"], "override 'foo': cannot be parsed"),
        (["field=nope"], "field=nope: no such option; choose one of dvgo"),
        (["sed=1"], "sed=1: no such key (did you mean seed?)"),
        (["scene.resolutoin=3"], "did you mean scene.resolution?"),
        (["+seed=1"], "+seed=1: seed already exists; drop the +"),
        (["field=nerf,dvgo"], "a sweep of field; add -m"),
        (["~nope"], "~nope: no such key to delete"),
        (["hydra/launcher=nope"], "hydra/launcher=nope: no such option; choose one of basic"),
        (["-m", "integrator.n_color=16,0"], "integrator.n_color=0: must be an integer >= 1"),
        (["-m", "field=nerf,ours_grid", "seed=-2"], "seed=-2"),
        (["--nope"], "unrecognized arguments: --nope"),
        (["hydra.run.dir=${nope}"], "hydra.run.dir=${nope}: interpolation fails"),
        (["experiment=smoke", "results_dir=${nope}"], "results_dir=${nope}: interpolation fails"),
        (["-m", "experiment=quick", "hydra.callbacks.report.out_dir=/dev/null/r"], "out_dir="),
    ],
)
def test_preflight_refuses_in_one_line(capsys, tmp_path, monkeypatch, argv, expected):
    monkeypatch.chdir(tmp_path)
    err = preflight_error(capsys, argv)
    assert err.startswith("nvs-bench: ") and expected in err, err


def test_preflight_passes_a_valid_run_and_sweep_and_leaves_help_to_hydra(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    entry.hydra_preflight("nvs-bench", "bench", S.check_bench, ["field=nerf", "seed=2"])
    entry.hydra_preflight("nvs-bench", "bench", S.check_bench, ["-m", "experiment=rvs_nerf"])
    entry.hydra_preflight("nvs-bench", "bench", S.check_bench, ["--cfg", "job", "threads=0"])


def test_sweep_cells_are_the_first_cell_and_each_value_once(tmp_path):
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.types import RunMode

    overrides = ["experiment=rvs_grids", "seed=0,1"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        hydra = GlobalHydra.instance().hydra
        parser = OverridesParser.create(config_loader=hydra.config_loader)
        cfg = hydra.compose_config("bench", overrides, run_mode=RunMode.MULTIRUN)
        cells = entry.sweep_cells(cfg, overrides, parser)
    first = ["field=ours_grid", "integrator=quadrature", "experiment=rvs_grids", "seed=0"]
    assert cells[0] == first
    # 2 fields x 3 integrators x 2 seeds = 12 cells; checked: 1 + 1 + 2 + 1 = 5
    assert len(cells) == 5 and len({tuple(c) for c in cells}) == 5
    swept = {o for c in cells for o in c}
    assert {"field=plenoxels", "integrator=ours_mis", "integrator=ours_unbiased", "seed=1"} <= swept


def test_a_cell_wrong_only_in_combination_fails_in_its_job_before_its_dataset(tmp_path):
    """The preflight checks each swept value once, so min 60 (with max 85) and max 50 (with
    min 5) pass; the cell (60, 50) is refused by its own job: a failed cell, no dataset."""
    from nvsbench.bench.cell import run
    from nvsbench.bench.records import sweep

    cfg = compose_bench(
        "scene.min_elevation_deg=60",
        "scene.max_elevation_deg=50",
        f"results_dir={tmp_path / 'results'}",
        f"cache_dir={tmp_path / 'cache'}",
        hydra_node=False,
    )
    outcome = run.run(cfg)
    sweep.STATE.failed.remove(outcome)
    assert outcome.status == sweep.FAILED
    assert outcome.error.startswith("config error: scene.min_elevation_deg=60: must be <=")
    assert not (tmp_path / "cache").exists() and not (tmp_path / "results").exists()
