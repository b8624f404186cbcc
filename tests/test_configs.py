"""Every config in configs/ composes, and every component config instantiates and runs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf, open_dict

from nvsbench.bench.cell.run import resolve_steps
from nvsbench.methods.camera import Camera
from nvsbench.methods.fields.base import SplatGaussians, has_capability
from nvsbench.methods.integrators.base import Integrator, RenderOut
from nvsbench.methods.rays import Rays

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
AABB = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]


def names(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIGS / group).glob("*.yaml"))


def compose_bench(*overrides: str, hydra_node: bool = False):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose("bench", overrides=list(overrides), return_hydra_config=hydra_node)


@pytest.mark.parametrize("field", names("field"))
def test_field_config_instantiates_and_evaluates(field):
    cfg = compose_bench(f"field={field}")
    assert cfg.field.name, f"configs/field/{field}.yaml needs a name"
    for key in ("lr", "batch_rays"):
        assert key in cfg.field.optim, f"configs/field/{field}.yaml: optim.{key} missing"
    for budget in names("budget"):
        b = compose_bench(f"field={field}", f"budget={budget}")
        if b.budget.get("wall_s") is not None:  # steps scaled from a reference budget's record
            assert b.budget.reference in cfg.field.steps
            continue
        assert resolve_steps(b) >= 1
    module = instantiate(cfg.field.impl, aabb=AABB)
    if has_capability(module, SplatGaussians):  # a set of Gaussians for the splat integrator
        g = module.splats(torch.tensor([0.0, 0.0, 3.0]))
        assert g.means.shape[0] == g.opacities.shape[0] == g.colors.shape[0] > 0
        assert bool(((g.colors >= 0) & (g.colors <= 1)).all())
    if not module.point_queries:
        return
    x = torch.rand(50, 3) * 2 - 1
    d = torch.nn.functional.normalize(torch.randn(50, 3), dim=-1)
    sigma, rgb = module(x, d)
    assert sigma.shape == (50,) and rgb.shape == (50, 3)
    assert bool((sigma >= 0).all()) and bool(((rgb >= 0) & (rgb <= 1)).all())


@pytest.mark.parametrize("integrator", names("integrator"))
def test_integrator_config_instantiates_and_renders(integrator):
    cfg = compose_bench(f"integrator={integrator}", "field=plenoxels")
    integ = instantiate(cfg.integrator.impl)
    assert isinstance(integ, Integrator)
    assert "n_color" in cfg.integrator, "integrator configs state their colour budget n_color"
    if integ.renders_images:  # draws whole images of a set of Gaussians
        field = instantiate(compose_bench("field=gaussians").field.impl, aabb=AABB)
        pose = torch.eye(4)
        pose[2, 3] = 3.0
        out = integ.render_image(field, Camera(pose, 8.0, 8, 6), train=False)
        assert isinstance(out, RenderOut) and out.rgb.shape == (48, 3)
        return
    field = instantiate(cfg.field.impl, aabb=AABB)
    o = torch.tensor([[0.0, 0.0, 3.0]]).repeat(4, 1)
    d = torch.nn.functional.normalize(torch.randn(4, 3) * 0.1 + torch.tensor([0, 0, -1.0]), dim=-1)
    out = integ.render(field, Rays(o, d), torch.full((4,), 2.0), torch.full((4,), 4.0), train=False)
    assert isinstance(out, RenderOut) and out.rgb.shape == (4, 3)


@pytest.mark.parametrize("scene", names("scene"))
def test_scene_config_composes(scene):
    cfg = compose_bench(f"scene={scene}")
    assert cfg.scene.name and cfg.scene.kind in ("generated", "blender")


@pytest.mark.parametrize("experiment", names("experiment"))
def test_experiment_config_composes(experiment):
    cfg = compose_bench(f"experiment={experiment}", hydra_node=True)
    sweep = cfg.hydra.sweeper.params
    with open_dict(cfg):
        del cfg["hydra"]  # its ${now:} / ${hydra:} interpolations resolve only inside a run
    OmegaConf.to_container(cfg, resolve=True)
    if experiment != "oned":
        assert sweep, f"experiment {experiment} declares no sweep"
        swept = [g for g in ("field", "integrator") if g in sweep]
        assert swept, f"experiment {experiment} sweeps neither fields nor integrators"
        for group in swept:
            for choice in str(sweep[group]).split(","):
                assert choice in names(group), f"{experiment}: unknown {group} {choice!r}"


def test_sweep_rule_and_torch_backend_stay_out_of_the_cell_identity():
    """Which sweeps run a pair (sweep_with, restrict_pairs) and splat's torch route (its
    rasteriser before the key existed) are not what a cell measures: the identity (and hash) is
    the one they had before those keys existed; another backend, the default numba one
    included (it rounds differently), is part of it."""
    from nvsbench.bench.cell.run import identity_config

    cfg = compose_bench(
        "experiment=quick", "field=gaussians", "integrator=splat", "integrator.backend=torch"
    )
    assert cfg.restrict_pairs is True and list(cfg.field.sweep_with) == ["splat"]
    ident = identity_config(cfg, "cpu")
    assert "restrict_pairs" not in ident and "sweep_with" not in ident["field"]
    assert "backend" not in ident["integrator"] and "backend" not in ident["integrator"]["impl"]
    for backend in ("gsplat", "numba"):
        other = identity_config(
            compose_bench("field=gaussians", "integrator=splat", f"integrator.backend={backend}"),
            "cpu",
        )
        assert other["integrator"]["backend"] == other["integrator"]["impl"]["backend"] == backend
    default = compose_bench("field=gaussians", "integrator=splat")
    assert default.integrator.backend == "numba"


def test_expected_digest_stays_out_of_the_cell_identity():
    """The dataset digest a scene config expects (configs/scene/lego_truck.yaml) checks the data,
    it does not choose it: the identity's scene block is the one the committed reference records
    were made with, so every existing cell keeps its config hash."""
    import gzip
    import json

    from nvsbench.bench.cell.run import identity_config
    from nvsbench.bench.records.results import config_hash

    cfg = compose_bench("scene=lego_truck")
    assert cfg.scene.expected_digest
    ident = identity_config(cfg, "cpu")
    assert "expected_digest" not in ident["scene"]
    with open_dict(cfg):
        del cfg.scene["expected_digest"]
    assert config_hash(identity_config(cfg, "cpu")) == config_hash(ident)
    ref = json.loads(
        gzip.decompress((CONFIGS.parent / "reports" / "quick.records.json.gz").read_bytes())
    )
    truck = [
        r["config"]["scene"] for r in ref["records"] if r["config"]["scene"]["name"] == "lego_truck"
    ]
    assert truck and all(scene == ident["scene"] for scene in truck)
