"""The schema of every config the console scripts read, checked before any work starts.

Each config group (``configs/scene``, ``field``, ``integrator``, ``budget``, ``volume1d``, the
top-level keys of ``bench.yaml``, ``oned.yaml`` and ``scene_cli.yaml``) declares its keys here
as :class:`Rule` s; a ``_target_`` node (a field's or an integrator's ``impl``) is checked
against the constructor it names: an unknown key lists the parameters, a missing one without a
default is named, and a value's type must match the parameter's annotation or default.

A misuse raises :class:`ConfigError`, whose text is one line: the key, the value and what is
allowed, e.g. ``threads=0: must be an integer >= 1 or null (cores / n_jobs)``. The checks only
read the config (and the file system, for output folders): they never add a key, so a valid
cell's config hash is what it was. ``nvsbench.bench.config.entry`` runs them from the command line.
The rules' building blocks are in ``rules``, the constructor checks in ``targets``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from nvsbench.bench.config.rules import (
    SEED_MAX,
    ConfigError,
    Rule,
    boolean,
    check_device,
    check_keys,
    choice,
    device_rule,
    int_list,
    integer,
    is_list,
    is_num,
    mapping,
    node_items,
    num_list,
    number,
    options,
    show,
    text,
    writable_dir,
    writable_file,
)
from nvsbench.bench.config.targets import (
    check_target,
)
from nvsbench.configs import CONFIG_DIR

# The checks, and the rules callers apply to single values (nvs-report, nvs-perf).
__all__ = [
    "ConfigError",
    "cfg_without_hydra",
    "check_bench",
    "check_budget",
    "check_cell_groups",
    "check_device",
    "check_field",
    "check_hydra_outputs",
    "check_integrator",
    "check_oned",
    "check_scene",
    "check_scene_cli",
    "check_volume1d",
    "check_volume1d_name",
    "choice",
    "first_line",
    "integer",
    "options",
    "resolved",
    "show",
    "writable_dir",
    "writable_file",
]


# ---------------------------------------------------------------------------------------------
# The config groups

SCENE_COMMON = {
    "name": text(),
    "kind": choice("generated", "blender"),
    "path": text(null=True, required=False, note="a Blender-format dataset folder"),
    "downscale": integer(1, required=False, note="integer area-average downscale factor"),
}
SCENE_GENERATED = {
    **SCENE_COMMON,
    "resolution": integer(1, required=False, note="square images, pixels"),
    "n_train": integer(1, required=False),
    "n_val": integer(0, required=False),
    "n_test": integer(1, required=False),
    "radius": number(gt=0, required=False, note="camera distance from the origin"),
    "fov_deg": number(gt=0, lt=180, required=False),
    "test_elevation_deg": number(ge=-90, le=90, required=False),
    "min_elevation_deg": number(ge=-90, le=90, required=False),
    "max_elevation_deg": number(ge=-90, le=90, required=False),
    "supersample": integer(1, required=False),
    "seed": integer(0, SEED_MAX, required=False),
    "expected_digest": mapping(
        required=False, null=True, note="dataset config hash -> the files_sha256 its generation has"
    ),
}
SCENE_BLENDER = {**SCENE_COMMON, "suite": text(null=True, required=False)}


def check_scene(node, prefix: str = "scene") -> None:
    kind = node.get("kind") if hasattr(node, "get") else None
    SCENE_COMMON["kind"].check(f"{prefix}.kind", kind)
    if kind == "generated":
        v = check_keys(node, SCENE_GENERATED, prefix)
        from nvsbench.scenes.bricks import SCENES

        choice(*sorted(SCENES), note="generated scenes").check(f"{prefix}.name", v["name"])
        lo, hi = v.get("min_elevation_deg", 5.0), v.get("max_elevation_deg", 85.0)
        if lo > hi:
            raise ConfigError(
                f"{prefix}.min_elevation_deg",
                lo,
                f"must be <= {prefix}.max_elevation_deg ({show(hi)})",
            )
        return
    v = check_keys(node, SCENE_BLENDER, prefix)
    path = v.get("path")
    if path is None:
        if v.get("suite"):
            raise ConfigError(
                "suite_root",
                None,
                "required: pass suite_root=DIR, the folder holding chair/ drums/ ...",
            )
        raise ConfigError(
            f"{prefix}.path",
            path,
            "required for scene kind blender: scene.path=DIR, the folder holding "
            "transforms_train.json",
        )
    # Whether the folder holds a dataset is the loader's to say, when the cell runs: a failed
    # cell with a record, which a rerun replaces once the data is there.


FIELD = {
    "name": text(),
    "impl": mapping(note="the field's _target_ and constructor keys"),
    "optim": mapping(),
    "steps": mapping(required=False, null=True, note="{budget name: training steps}"),
    "sweep_with": Rule(
        "must be a list of integrator names (the ones sweeps of every method pair it with)",
        lambda v: is_list(v) and len(v) > 0 and all(isinstance(n, str) and n for n in v),
        required=False,
    ),
}
OPTIM = {
    "lr": number(gt=0),
    "lr_final": number(gt=0, null=True, required=False, note="null: constant learning rate"),
    "batch_rays": integer(1),
}
STEP_COUNT = integer(1, null=True, note="training steps at that budget")


def check_field(node, prefix: str = "field") -> None:
    v = check_keys(node, FIELD, prefix)
    check_keys(v["optim"], OPTIM, f"{prefix}.optim")
    for budget, steps in node_items(v.get("steps") or {}):
        STEP_COUNT.check(f"{prefix}.steps.{budget}", steps)
    check_target(v["impl"], f"{prefix}.impl")


INTEGRATOR = {
    "name": text(),
    "n_color": integer(
        1, null=True, note="colour evaluations per ray; null: no fixed budget (a rasteriser)"
    ),
    "impl": mapping(note="the integrator's _target_ and constructor keys"),
    "backend": choice("numba", "torch", "gsplat", required=False, note="splat's rasteriser"),
}


def check_integrator(node, prefix: str = "integrator") -> None:
    v = check_keys(node, INTEGRATOR, prefix)
    check_target(v["impl"], f"{prefix}.impl", injected=())


BUDGET = {
    "name": text(),
    "steps": integer(1, null=True, note="null: the field's steps for this budget"),
    "time_limit_s": number(gt=0, null=True),
    "batch_rays": integer(1, null=True, note="null: the field's optim.batch_rays"),
    "test_views": integer(1, null=True, note="null: all test views"),
    "wall_s": number(gt=0, null=True, required=False, note="equal wall time"),
    "reference": text(null=True, required=False, note="the budget wall_s is calibrated from"),
    "calibrate_from": text(
        null=True, required=False, note="results dir of that sweep, or its reference records"
    ),
    "idle_reference_ms": number(
        gt=0, null=True, required=False, note="reference's idle wall ms (nvs-perf --reference)"
    ),
    "idle_reference_threads": integer(
        1, null=True, required=False, note="the torch threads idle_reference_ms is for"
    ),
}


# What an equal-wall-time budget (wall_s set) needs besides (bench.cell.budget.wall_time_steps).
WALL_TIME_NEEDS = {
    "reference": "the budget name whose records calibrate the steps (e.g. quick)",
    "calibrate_from": "the results dir of that equal-steps sweep, or its .records.json.gz",
}


def check_budget(node, prefix: str = "budget") -> None:
    v = check_keys(node, BUDGET, prefix)
    if v.get("wall_s") is not None:
        for key, what in WALL_TIME_NEEDS.items():
            if not v.get(key):
                raise ConfigError(f"{prefix}.{key}", v.get(key), f"required with wall_s: {what}")


VOLUME1D = {
    "name": text(),
    "t": num_list(note="knot positions, strictly increasing, at least 2"),
    "sigma": num_list(ge=0, note="density at each knot"),
    "rgb": Rule(
        "must be a list of [r, g, b] in [0, 1], one per knot",
        lambda v: (
            is_list(v)
            and all(
                is_list(c) and len(c) == 3 and all(is_num(x) and 0 <= x <= 1 for x in c) for c in v
            )
        ),
    ),
}


def check_volume1d(node, prefix: str) -> None:
    v = check_keys(node, VOLUME1D, prefix)
    t = list(v["t"])
    if len(t) < 2 or any(b <= a for a, b in zip(t[:-1], t[1:], strict=True)):
        raise ConfigError(f"{prefix}.t", t, "must be at least 2 strictly increasing numbers")
    for key in ("sigma", "rgb"):
        if len(v[key]) != len(t):
            raise ConfigError(f"{prefix}.{key}", v[key], f"needs {len(t)} entries, one per knot")


def check_volume1d_name(name, key: str) -> None:
    choice(*options("volume1d"), note="configs/volume1d/").check(key, name)
    check_volume1d(OmegaConf.load(CONFIG_DIR / "volume1d" / f"{name}.yaml"), f"volume1d/{name}")


# ---------------------------------------------------------------------------------------------
# The three top-level configs

BENCH = {
    "task": choice("cell", "oned"),
    "seed": integer(0, SEED_MAX),
    "device": device_rule(),
    "results_dir": text(note="a writable folder"),
    "cache_dir": text(note="a writable folder"),
    "rerun": boolean(),
    "threads": integer(1, null=True, note="cores / n_jobs"),
    "n_jobs": integer(1, note="parallel launcher workers; sets the thread split"),
    "compile": boolean(),
    "restrict_pairs": boolean(note="true: fields run only with their sweep_with integrators"),
    "cpu_kernels": choice("reproducible", "fast"),
    "claim_timeout_s": number(gt=0),
    "progress": Rule("choose auto, true or false", lambda v: v == "auto" or isinstance(v, bool)),
    "verbose": boolean(note="true: launch lines, INFO logs, each skipped pair"),
    "eval": mapping(),
    "curve": mapping(),
    "scene": mapping(),
    "field": mapping(),
    "integrator": mapping(),
    "budget": mapping(),
    # Keys the experiments add (configs/experiment/).
    "suite_root": text(null=True, required=False, note="the NeRF-synthetic folder"),
    "suite_scene": text(required=False),
    "oned_out": text(required=False, note="the 1D study's output folder"),
    "oned_overwrite": boolean(required=False, note="true: write over a tracked 1D report"),
}
EVAL = {
    "chunk_rays": integer(1),
    "also_with": Rule(
        "must be a list of integrator config names (the trained field rendered again by each)",
        lambda v: is_list(v) and all(isinstance(n, str) and n in options("integrator") for n in v),
        required=False,
    ),
}
CURVE = {
    "points": integer(0, note="checkpoints of the anytime curve; 0: no curve"),
    "split": choice("train", "val", "test"),
    "views": integer(1),
    "pixels": integer(1),
}


def resolved(cfg: DictConfig) -> DictConfig:
    """The job's config (no ``hydra`` node) with every interpolation resolved: an interpolation
    that fails is a :class:`ConfigError` naming its key."""
    from omegaconf.errors import OmegaConfBaseException

    job = cfg_without_hydra(cfg)
    try:
        return OmegaConf.create(OmegaConf.to_container(job, resolve=True))
    except OmegaConfBaseException as e:
        key = str(getattr(e, "full_key", None) or "config")
        raw: Any = OmegaConf.to_container(job, resolve=False)
        for part in key.split("."):
            raw = raw.get(part) if isinstance(raw, dict) else None
        reason = first_line(getattr(e, "msg", None) or e)
        raise ConfigError(key, raw, f"interpolation fails ({reason}); fix the ${{...}}") from None


def first_line(message) -> str:
    lines = str(message).strip().splitlines()
    return lines[0].strip() if lines else ""


def cfg_without_hydra(cfg: DictConfig) -> DictConfig:
    """``cfg`` less its ``hydra`` node (interpolations into it kept unresolved)."""
    if "hydra" not in cfg:
        return cfg
    out = cfg.copy()
    from omegaconf import open_dict

    with open_dict(out):
        out.pop("hydra")
    return out


def check_bench(cfg: DictConfig, *, here: bool = True) -> None:
    """A composed ``nvs-bench`` config (one cell). ``here``: the cell runs on this machine, so a
    CUDA device must be available here."""
    c = resolved(cfg)
    v = check_keys(c, BENCH)
    check_device(v["device"], here=here)
    check_keys(v["eval"], EVAL, "eval")
    check_keys(v["curve"], CURVE, "curve")
    if v["task"] == "oned":
        writable_dir("oned_out", v.get("oned_out", "reports"))
        if here:
            check_oned_overwrite(
                "oned_out", v.get("oned_out", "reports"), bool(v.get("oned_overwrite"))
            )
        return
    check_cell_groups(v)
    writable_dir("results_dir", v["results_dir"])
    writable_dir("cache_dir", v["cache_dir"])
    check_hydra_outputs(cfg)


def check_hydra_outputs(cfg: DictConfig) -> None:
    """Where Hydra and the sweep's callbacks write (``hydra.run.dir``, ``hydra.sweep.dir``, a
    callback's ``out_dir``: the report), when ``cfg`` carries its ``hydra`` node (composed on
    the command line; a job's config has none)."""
    from omegaconf.errors import OmegaConfBaseException

    if "hydra" not in cfg:
        return
    keys = ["hydra.run.dir", "hydra.sweep.dir"]
    callbacks = OmegaConf.select(cfg, "hydra.callbacks") or {}
    keys += [f"hydra.callbacks.{n}.out_dir" for n, cb in callbacks.items() if "out_dir" in cb]
    for key in keys:
        try:
            value = OmegaConf.select(cfg, key)
        except OmegaConfBaseException as e:
            parent, _, leaf = key.rpartition(".")
            raw = OmegaConf.to_container(OmegaConf.select(cfg, parent), resolve=False).get(leaf)
            reason = first_line(getattr(e, "msg", None) or e)
            raise ConfigError(
                key, raw, f"interpolation fails ({reason}); fix the ${{...}}"
            ) from None
        if value is not None:
            writable_dir(key, value)


def check_cell_groups(cfg) -> None:
    """A cell's scene, field, integrator and budget (a resolved config or a plain dict)."""
    check_scene(cfg["scene"])
    check_field(cfg["field"])
    check_integrator(cfg["integrator"])
    check_budget(cfg["budget"])


def check_scene_cli(cfg: DictConfig, *, here: bool = True) -> None:
    """A composed ``nvs-scene`` config."""
    c = resolved(cfg)
    v = check_keys(
        c,
        {
            "scene": mapping(),
            "out": text(note="the output folder, out=DIR"),
            "overwrite": boolean(),
        },
    )
    if v["scene"].get("kind") == "blender":
        raise ConfigError(
            "scene.kind",
            v["scene"]["kind"],
            "nvs-scene renders generated scenes; choose scene="
            + "|".join(n for n in options("scene") if n != "blender"),
        )
    check_scene(v["scene"])
    out = writable_dir("out", v["out"])
    if out.is_dir() and any(out.iterdir()) and not v["overwrite"]:
        raise ConfigError(
            "out", v["out"], "folder is not empty; pass overwrite=true or a new folder"
        )


ESTIMATOR = {
    "integrator": text(note="configs/integrator/<name>.yaml"),
    "stochastic": boolean(),
    "density": mapping(required=False, null=True, note="{min, per_sample}"),
    "kwargs": mapping(required=False, null=True, note="constructor overrides"),
    "gap_correction": boolean(required=False),
}
DENSITY = {"min": integer(1, required=False), "per_sample": number(gt=0, required=False)}
FLOOR_STUDY = {
    "scene": text(note="configs/volume1d/<name>.yaml"),
    "estimator": text(note="one of estimators"),
    "floors": num_list(ge=0),
    "compare": Rule("must be a list of estimator names", is_list),
    "n_values": int_list(1),
    "seeds": integer(1),
}
ONED = {
    "out": text(note="the output folder"),
    "overwrite": boolean(required=False, note="true: write over a report that git tracks"),
    "scenes": Rule(
        "must be a non-empty list of configs/volume1d names", lambda v: is_list(v) and len(v) > 0
    ),
    "n_values": int_list(1, note="colour evaluations per ray"),
    "seeds": integer(1),
    "base_seed": integer(0, SEED_MAX),
    "figure_n": integer(1),
    "table_n": int_list(1),
    "estimators": mapping(),
    "floor_study": mapping(null=True, required=False),
}


def check_oned_overwrite(key: str, out, overwrite: bool) -> None:
    """The 1D study's files in ``out`` (oned.md, its CSVs and figures) are written over only
    with ``overwrite`` when git tracks them (bench/report/overwrite.py)."""
    from nvsbench.bench.report.overwrite import check_overwrite

    folder = Path(str(out))
    if folder.is_dir():
        flag = "overwrite=true" if key == "out" else "oned_overwrite=true"
        check_overwrite(
            key, sorted(folder.glob("oned*")), overwrite, flag=flag, elsewhere=f"{key}=DIR"
        )


def check_oned(cfg: DictConfig, *, here: bool = True) -> None:
    """A composed ``nvs-oned`` config (the 1D study)."""
    c = resolved(cfg)
    v = check_keys(c, ONED)
    for i, name in enumerate(v["scenes"]):
        check_volume1d_name(name, f"scenes[{i}]")
    estimators = dict(node_items(v["estimators"]))
    if not estimators:
        raise ConfigError("estimators", {}, "required: at least one estimator")
    for est, spec in estimators.items():
        prefix = f"estimators.{est}"
        mapping().check(prefix, spec)
        s = check_keys(spec, ESTIMATOR, prefix)
        choice(*options("integrator"), note="configs/integrator/").check(
            f"{prefix}.integrator", s["integrator"]
        )
        if s.get("density") is not None:
            check_keys(s["density"], DENSITY, f"{prefix}.density")
        impl = OmegaConf.load(CONFIG_DIR / "integrator" / f"{s['integrator']}.yaml")
        node = OmegaConf.to_container(impl, resolve=True)["impl"]
        node.update({"n_density": 2} if s.get("density") is not None else {})
        node.update(dict(node_items(s.get("kwargs") or {})))
        check_target(node, f"{prefix}.kwargs", injected=())
    fs = v.get("floor_study")
    if fs is not None:
        f = check_keys(fs, FLOOR_STUDY, "floor_study")
        check_volume1d_name(f["scene"], "floor_study.scene")
        for key, names in (("estimator", [f["estimator"]]), ("compare", f["compare"])):
            for name in names:
                choice(*estimators, note="the keys of estimators").check(f"floor_study.{key}", name)
    writable_dir("out", v["out"])
    if here:
        check_oned_overwrite("out", v["out"], bool(v.get("overwrite")))
