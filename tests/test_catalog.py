"""What a sweep of "every" field / integrator covers (bench/config/catalog.py), written once."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from nvsbench.bench.cell.run import identity_config
from nvsbench.bench.config import catalog
from nvsbench.bench.perf import cli as perf
from nvsbench.bench.records import results as R
from nvsbench.configs import CONFIG_DIR

# The sweeps of every field x every integrator (standard and nerf_synthetic: every field, one
# integrator).
EVERY_SWEEPS = ("quick", "smoke", "matrix")


def config_names(group: str, root: Path = CONFIG_DIR) -> list[str]:
    return sorted(p.stem for p in (root / group).glob("*.yaml"))


def expand(experiment: str, config_dir: Path = CONFIG_DIR, *extra: str) -> list[dict[str, str]]:
    """The cells of ``-m experiment=NAME [extra ...]``, as Hydra's basic sweeper expands its
    params: one ``{key: value}`` per cell."""
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        cfg = compose("bench", [f"experiment={experiment}", *extra], return_hydra_config=True)
        params = [f"{k}={v}" for k, v in cfg.hydra.sweeper.params.items()]
        parser = OverridesParser.create(config_loader=GlobalHydra.instance().config_loader())
        (jobs,) = BasicSweeper.split_arguments(parser.parse_overrides(params), None)
    return [dict(o.split("=", 1) for o in job) for job in jobs]


def pairs(cells: list[dict[str, str]]) -> set[tuple[str, str]]:
    return {(c["field"], c["integrator"]) for c in cells}


def test_every_is_each_config_less_the_rule():
    for group in ("field", "integrator"):
        every = catalog.every(group)
        assert every == sorted(every) and len(every) == len(set(every))
        left = [n for n in config_names(group) if n not in every]
        assert every + left and sorted(every + left) == config_names(group)
        assert all(catalog.left_out(group, n) for n in left), left
        assert not any(n.endswith("_paper") for n in every)
    # The main methods and every integrator are in; the seed study's variants are not.
    assert {"nerf", "nerf_sh", "nsvf", "dvgo", "plenoxels", "ngp", "ours_grid"} <= set(
        catalog.every("field")
    )
    assert catalog.every("integrator") == config_names("integrator")
    assert "ours_grid15" not in catalog.every("field")


def test_the_rule_names_configs_that_exist_and_the_seed_study_runs():
    # A renamed or removed variant would leave a stale name in the rule.
    fields = config_names("field")
    named = catalog.NOT_IN_EVERY["field"]
    assert set(named) <= set(fields), set(named) - set(fields)
    # The variants left out of every sweep are the ones experiment=seed_table runs.
    seed_fields = {c["field"] for c in expand("seed_table")}
    assert set(named) <= seed_fields


def test_unknown_group_is_refused_with_its_name():
    with pytest.raises(catalog.CatalogError, match="no config to sweep in config group 'fields'"):
        catalog.every("fields")


@pytest.mark.parametrize("experiment", EVERY_SWEEPS)
def test_every_sweep_runs_every_field_with_every_integrator(experiment):
    cells = expand(experiment)
    want = {(f, i) for f in catalog.every("field") for i in catalog.every("integrator")}
    assert pairs(cells) == want
    assert len(cells) == len({tuple(sorted(c.items())) for c in cells})  # no cell twice


@pytest.mark.parametrize("experiment", ("standard", "nerf_synthetic"))
def test_every_field_sweeps_with_quadrature_and_gaussians_with_splat(experiment, tmp_path):
    extra = []
    if experiment == "nerf_synthetic":  # its scenes are those found under suite_root
        for scene in ("lego", "ship"):
            (tmp_path / scene).mkdir()
            (tmp_path / scene / "transforms_train.json").write_text("{}")
        extra = [f"suite_root={tmp_path}"]
    cells = expand(experiment, CONFIG_DIR, *extra)
    assert {c["field"] for c in cells} == set(catalog.every("field"))
    assert {c["integrator"] for c in cells} == {"quadrature", "splat"}
    # the cells that run: each field with its compatible, swept pair (bench/config/catalog.py)
    load = lambda g, n: OmegaConf.load(CONFIG_DIR / g / f"{n}.yaml")  # noqa: E731
    run = {
        (c["field"], c["integrator"])
        for c in cells
        if catalog.pair_mismatch(load("field", c["field"]), load("integrator", c["integrator"]))
        is None
        and catalog.sweep_exclusion(load("field", c["field"]), load("integrator", c["integrator"]))
        is None
    }
    want = {(f, "quadrature") for f in catalog.every("field") if f != "gaussians"}
    assert run == want | {("gaussians", "splat")}


def test_nvs_perf_defaults_are_the_sweeps_lists():
    assert perf.ALL_FIELDS.split(",") == catalog.every("field")
    assert perf.ALL_INTEGRATORS.split(",") == catalog.every("integrator")
    assert "ours_mis" in perf.ALL_INTEGRATORS.split(",")


def test_a_config_added_with_the_kit_joins_every_sweep_with_no_list_edited(tmp_path):
    # A copy of the package's configs with one new field and one new integrator, each also with
    # a paper-scale variant, as docs/adding_a_method.md adds them.
    root = tmp_path / "configs"
    shutil.copytree(CONFIG_DIR, root, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    for group, src, new in (
        ("field", "plenoxels", "kit_field"),
        ("integrator", "quadrature", "kit_int"),
    ):
        text = (root / group / f"{src}.yaml").read_text()
        assert f"name: {src}\n" in text
        for name in (new, f"{new}_paper"):
            (root / group / f"{name}.yaml").write_text(
                text.replace(f"name: {src}\n", f"name: {name}\n")
            )
    for experiment in EVERY_SWEEPS:
        before, after = expand(experiment), expand(experiment, root)
        fields = {c["field"] for c in before} | {"kit_field"}
        integrators = {c["integrator"] for c in before} | {"kit_int"}
        assert pairs(after) == {(f, i) for f in fields for i in integrators}, experiment
        # The old cells are still there, each with everything else as it was.
        assert all(c in after for c in before), experiment
    # The new cell composes and has an identity of its own.
    with initialize_config_dir(config_dir=str(root), version_base="1.3"):
        new = compose("bench", ["experiment=smoke", "field=kit_field", "integrator=kit_int"])
        old = compose("bench", ["experiment=smoke", "field=plenoxels", "integrator=quadrature"])
    assert (new.field.name, new.integrator.name) == ("kit_field", "kit_int")
    hashes = {R.config_hash(identity_config(c, "cpu")) for c in (new, old)}
    assert len(hashes) == 2


def test_nvs_perf_leaves_out_rasterisers_and_what_sweeps_of_every_method_leave_out():
    assert perf.untimed_pair("gaussians", "splat", every=False) is None  # a view a step
    assert "sweep_with" in perf.untimed_pair("gaussians", "quadrature", every=True)
    assert perf.untimed_pair("gaussians", "quadrature", every=False) is None  # named: timed
    assert perf.untimed_pair("plenoxels", "ours_unbiased", every=True) is None
