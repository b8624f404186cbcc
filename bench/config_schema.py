"""The schema of every config the console scripts read, checked before any work starts.

Each config group (``configs/scene``, ``field``, ``integrator``, ``budget``, ``volume1d``, the
top-level keys of ``bench.yaml``, ``oned.yaml`` and ``scene_cli.yaml``) declares its keys here
as :class:`Rule` s; a ``_target_`` node (a field's or an integrator's ``impl``) is checked
against the constructor it names: an unknown key lists the parameters, a missing one without a
default is named, and a value's type must match the parameter's annotation or default.

A misuse raises :class:`ConfigError`, whose text is one line: the key, the value and what is
allowed, e.g. ``threads=0: must be an integer >= 1 or null (cores / n_jobs)``. The checks only
read the config (and the file system, for output folders): they never add a key, so a valid
cell's config hash is what it was. ``nvsbench.bench.entry`` runs them from the command line.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from nvsbench.configs import CONFIG_DIR

# Keys Hydra's instantiate reads itself; they are not constructor parameters.
HYDRA_KEYS = ("_target_", "_recursive_", "_convert_", "_partial_", "_args_")
# Constructor arguments the runner passes itself (``instantiate(cfg.field.impl, aabb=...)``).
INJECTED = ("aabb",)
DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")
SEED_MAX = 2**32 - 1  # numpy's np.random.seed range
MISSING_VALUE = "???"


class ConfigError(ValueError):
    """A misused config value: ``key=value: what is allowed`` (one line)."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key}={show(value)}: {allowed}")


def show(value: Any) -> str:
    """A value as it would be written on the command line (null, true, [1, 2], ???)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, ListConfig)):
        return "[" + ",".join(show(v) for v in value) + "]"
    if isinstance(value, (dict, DictConfig)):
        return "{" + ",".join(f"{k}:{show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, str) and value == "":
        return "''"
    return str(value)


def options(group: str) -> list[str]:
    """The config options of a group folder (``configs/<group>/*.yaml``)."""
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


# ---------------------------------------------------------------------------------------------
# Rules


@dataclass(frozen=True)
class Rule:
    """One key's rule: ``test(value)`` is true for an allowed value, ``allowed`` says which
    values those are; ``required=False`` lets the key be absent."""

    allowed: str
    test: Callable[[Any], bool]
    required: bool = True

    def check(self, key: str, value: Any) -> None:
        if not self.test(value):
            raise ConfigError(key, value, self.allowed)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_list(v) -> bool:
    return isinstance(v, (list, tuple, ListConfig))


def _note(text: str, note: str) -> str:
    return f"{text} ({note})" if note else text


def integer(lo=None, hi=None, *, null=False, required=True, note="") -> Rule:
    words = "an integer"
    if lo is not None and hi is not None:
        words += f" in [{lo}, {hi}]"
    elif lo is not None:
        words += f" >= {lo}"
    if null:
        words += " or null"

    def test(v):
        if v is None:
            return null
        return _is_int(v) and (lo is None or v >= lo) and (hi is None or v <= hi)

    return Rule(_note("must be " + words, note), test, required)


def number(*, gt=None, ge=None, lt=None, le=None, null=False, required=True, note="") -> Rule:
    bounds = [f"> {gt}" if gt is not None else "", f">= {ge}" if ge is not None else ""]
    bounds += [f"< {lt}" if lt is not None else "", f"<= {le}" if le is not None else ""]
    words = "a number " + " and ".join(b for b in bounds if b)
    if null:
        words += " or null"

    def test(v):
        if v is None:
            return null
        if not _is_num(v):
            return False
        return (
            (gt is None or v > gt)
            and (ge is None or v >= ge)
            and (lt is None or v < lt)
            and (le is None or v <= le)
        )

    return Rule(_note("must be " + words.strip(), note), test, required)


def boolean(*, required=True, note="") -> Rule:
    return Rule(_note("must be true or false", note), lambda v: isinstance(v, bool), required)


def text(*, null=False, required=True, note="") -> Rule:
    words = "a non-empty string" + (" or null" if null else "")

    def test(v):
        return (v is None and null) or (isinstance(v, str) and v.strip() != "")

    return Rule(_note("must be " + words, note), test, required)


def choice(*values, required=True, note="") -> Rule:
    return Rule(
        _note("choose one of " + ", ".join(map(show, values)), note),
        lambda v: any(v == c and type(v) is type(c) for c in values),
        required,
    )


def int_list(lo=None, *, nonempty=True, required=True, note="") -> Rule:
    each = integer(lo)

    def test(v):
        return _is_list(v) and (len(v) > 0 or not nonempty) and all(each.test(x) for x in v)

    words = "a list of integers" + (f" >= {lo}" if lo is not None else "")
    return Rule(
        _note("must be " + ("a non-empty " + words[2:] if nonempty else words), note),
        test,
        required,
    )


def num_list(*, ge=None, le=None, nonempty=True, required=True, note="") -> Rule:
    each = number(ge=ge, le=le)

    def test(v):
        return _is_list(v) and (len(v) > 0 or not nonempty) and all(each.test(x) for x in v)

    bounds = " and ".join(
        b for b in (f">= {ge}" if ge is not None else "", f"<= {le}" if le is not None else "") if b
    )
    words = "a list of numbers" + (f" {bounds}" if bounds else "")
    return Rule(_note("must be " + words, note), test, required)


def mapping(*, required=True, null=False, note="") -> Rule:
    return Rule(
        _note("must be a mapping {key: value}" + (" or null" if null else ""), note),
        lambda v: isinstance(v, (Mapping, DictConfig)) or (v is None and null),
        required,
    )


def device_rule(note="") -> Rule:
    return Rule(
        _note("choose auto, cpu, cuda or cuda:N", note),
        lambda v: isinstance(v, str) and DEVICE_PATTERN.fullmatch(v) is not None,
    )


# ---------------------------------------------------------------------------------------------
# Walking a config node


def _items(node) -> Iterable[tuple[str, Any]]:
    """(key, value) of a config node, unresolved interpolations resolved on access; a mandatory
    ``???`` value comes back as :data:`MISSING_VALUE`."""
    if isinstance(node, DictConfig):
        for k in node.keys():
            if OmegaConf.is_missing(node, k):
                yield str(k), MISSING_VALUE
            else:
                yield str(k), node[k]
    else:
        yield from ((str(k), v) for k, v in node.items())


def check_keys(node, schema: Mapping[str, Rule], prefix: str = "", *, extra: bool = False) -> dict:
    """Check ``node``'s keys by ``schema``: each present key by its rule, a required key that is
    absent or ``???`` as missing, an unknown key (unless ``extra``) with the allowed ones named.
    Returns the node's values as a plain dict."""
    values = dict(_items(node))
    where = f"{prefix}." if prefix else ""
    for key, rule in schema.items():
        if key not in values or values[key] == MISSING_VALUE:
            if rule.required:
                raise ConfigError(
                    where + key,
                    values.get(key, MISSING_VALUE),
                    "required: " + rule.allowed.removeprefix("must be "),
                )
            continue
        rule.check(where + key, values[key])
    if not extra:
        for key, value in values.items():
            if key not in schema:
                raise ConfigError(
                    where + key,
                    value,
                    f"unknown key; allowed in {prefix or 'the top level'}: " + ", ".join(schema),
                )
    return values


# ---------------------------------------------------------------------------------------------
# Output paths


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def writable_dir(key: str, value) -> Path:
    """A folder that exists and is writable, or can be created (its first existing ancestor is
    a writable folder)."""
    path = Path(os.path.expanduser(str(value)))
    if path.exists():
        if not path.is_dir():
            raise ConfigError(key, value, "exists and is not a folder; give a folder path")
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(key, value, "folder is not writable; choose a writable folder")
        return path
    anc = _first_existing(path.absolute().parent)
    if not anc.is_dir():
        raise ConfigError(key, value, f"cannot be created: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(key, value, f"cannot be created: {anc} is not writable")
    return path


def writable_file(key: str, value) -> Path:
    """A file path that can be written: not a folder, and its folder writable or creatable."""
    path = Path(os.path.expanduser(str(value)))
    if path.is_dir():
        raise ConfigError(key, value, "is a folder; give a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(key, value, "file is not writable")
    parent = path.absolute().parent
    anc = _first_existing(parent)
    if not anc.is_dir():
        raise ConfigError(key, value, f"cannot be written: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(key, value, f"cannot be written: {anc} is not writable")
    return path


def check_device(value, key: str = "device", *, here: bool = True) -> None:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N``; with ``here``, CUDA must be on this machine."""
    device_rule().check(key, value)
    if here and value.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(key, value, "CUDA is not available here; use device=cpu or auto")
        index = int(value.split(":")[1]) if ":" in value else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(key, value, f"this machine has {torch.cuda.device_count()} GPU(s)")


# ---------------------------------------------------------------------------------------------
# _target_ nodes: keys against the constructor's signature


@functools.cache
def _locate(target: str):
    module, _, name = target.rpartition(".")
    if not module:
        raise ImportError(target)
    obj = importlib.import_module(module)
    return getattr(obj, name)


# Ranges of constructor parameters shared by several fields / integrators (their types come from
# the signature; these say what makes sense).
IMPL_RANGES: dict[str, Rule] = {
    **{
        k: integer(1)
        for k in (
            "n_samples",
            "n_density",
            "resolution",
            "coarse_resolution",
            "base_resolution",
            "max_resolution",
            "occupancy_resolution",
            "hidden",
            "width",
            "color_width",
            "n_layers",
            "n_features",
            "n_levels",
            "feature_dim",
            "embed_dim",
            "supersample",
        )
    },
    **{
        k: integer(0)
        for k in (
            "n_refine",
            "min_coarse",
            "pos_frequencies",
            "dir_frequencies",
            "color_pos_frequencies",
            "feature_frequencies",
            "sh_degree",
            "view_degree",
            "mlp_layers",
            "color_layers",
            "density_layers",
        )
    },
    **{k: number(ge=0, le=1) for k in ("coarse_fraction", "coarse_frac", "uniform_fraction")},
    **{
        k: num_list(ge=0, le=1, nonempty=False)
        for k in (
            "upsample_at",
            "fine_upsample_at",
            "prune_at",
            "subdivide_at",
        )
    },
    **{k: int_list(1, nonempty=False) for k in ("upsample_to", "fine_resolutions")},
}


TYPE_RULES: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "bool": ("true or false", lambda v: isinstance(v, bool)),
    "int": ("an integer", _is_int),
    "float": ("a number", _is_num),
    "str": ("a string", lambda v: isinstance(v, str)),
    "Sequence": ("a list", _is_list),
    "list": ("a list", _is_list),
    "tuple": ("a list", _is_list),
}


def _type_rule(param: inspect.Parameter) -> Rule | None:
    """What a parameter's annotation (or, without one, its default) says its values are; None
    when it names a type the config cannot spell (a tensor) or has neither."""
    ann = param.annotation
    if ann is param.empty:
        ann = ""
    ann = ann if isinstance(ann, str) else getattr(ann, "__name__", "")
    if ann:
        ann = re.sub(r"\[[^\[\]]*\]", "", re.sub(r"\[[^\[\]]*\]", "", ann))  # drop [...]
        names = [a.strip() for a in re.split(r"[|,]", ann.replace("Optional", "None|"))]
        names = [n for n in names if n]
    else:
        d = param.default
        base = {bool: "bool", int: "int", float: "float", str: "str"}.get(type(d), "")
        names = [base or ("list" if isinstance(d, (list, tuple)) else "")]
    nullable = "None" in names or param.default is None
    kinds = [n for n in names if n != "None"]
    if not kinds or any(n not in TYPE_RULES for n in kinds):
        return None
    words = list(dict.fromkeys(TYPE_RULES[n][0] for n in kinds))
    tests = [TYPE_RULES[n][1] for n in kinds]
    words += ["null"] if nullable else []
    return Rule(
        "must be " + " or ".join(words),
        lambda v: (v is None and nullable) or any(t(v) for t in tests),
    )


@functools.cache
def constructor_parameters(cls) -> tuple[dict[str, inspect.Parameter], bool, tuple[str, ...]]:
    """The keyword parameters ``cls(...)`` takes, whether it takes any other keyword, and the
    parameters it needs (no default). A ``**kwargs`` of an ``__init__`` is taken to go to the
    base class's ``__init__`` (``super().__init__(..., **kwargs)``), whose parameters are added
    (as optional: the subclass may pass them itself)."""
    kinds = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    if not inspect.isclass(cls):
        sig = inspect.signature(cls)
        params = {n: p for n, p in sig.parameters.items() if p.kind not in kinds}
        needed = tuple(n for n, p in params.items() if p.default is p.empty)
        return params, any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()), needed
    own = inspect.signature(cls).parameters
    needed = tuple(n for n, p in own.items() if p.kind not in kinds and p.default is p.empty)
    params: dict[str, inspect.Parameter] = {}
    for klass in inspect.getmro(cls):
        if klass is object:
            break
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        sig = inspect.signature(init)
        var_kw = False
        for i, (n, p) in enumerate(sig.parameters.items()):
            if i == 0 or p.kind is p.VAR_POSITIONAL:
                continue  # self
            if p.kind is p.VAR_KEYWORD:
                var_kw = True
            else:
                params.setdefault(n, p)
        if not var_kw:
            return params, False, needed
    return params, True, needed


def check_target(node, prefix: str, *, injected: Iterable[str] = INJECTED) -> None:
    """A ``_target_`` node: the target importable, every key a parameter of it (the allowed ones
    listed otherwise), every parameter without a default given, values of the right type."""
    values = dict(_items(node))
    target = values.get("_target_")
    if not isinstance(target, str) or not target:
        raise ConfigError(f"{prefix}._target_", target, "required: the class to instantiate")
    try:
        params, var_kw, needed = constructor_parameters(_locate(target))
    except (ImportError, AttributeError, ValueError, TypeError) as e:
        raise ConfigError(
            f"{prefix}._target_",
            target,
            f"cannot be imported ({type(e).__name__}); give module.Class",
        ) from None
    name = target.rpartition(".")[2]
    allowed = [n for n in params if n not in injected]
    for key, value in values.items():
        if key in HYDRA_KEYS:
            continue
        full = f"{prefix}.{key}"
        if value == MISSING_VALUE:
            raise ConfigError(full, value, f"required by {name}: set {full}=VALUE")
        if key not in params:
            if var_kw:
                continue
            raise ConfigError(
                full, value, f"not a parameter of {name}; allowed: " + ", ".join(allowed)
            )
        rule = _type_rule(params[key])
        if rule is not None:
            rule = Rule(f"{rule.allowed} ({name}.{key})", rule.test)
            rule.check(full, value)
        if key in IMPL_RANGES:
            IMPL_RANGES[key].check(full, value)
    for key in needed:
        if key in injected or key in values:
            continue
        raise ConfigError(f"{prefix}.{key}", MISSING_VALUE, f"required by {name}: set it")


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
    for budget, steps in _items(v.get("steps") or {}):
        STEP_COUNT.check(f"{prefix}.steps.{budget}", steps)
    check_target(v["impl"], f"{prefix}.impl")


INTEGRATOR = {
    "name": text(),
    "n_color": integer(1, note="colour evaluations per ray"),
    "impl": mapping(note="the integrator's _target_ and constructor keys"),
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
    "calibrate_from": text(null=True, required=False, note="results dir of that sweep"),
}


# What an equal-wall-time budget (wall_s set) needs besides (bench.run.wall_time_steps).
WALL_TIME_NEEDS = {
    "reference": "the budget name whose records calibrate the steps (e.g. quick)",
    "calibrate_from": "the results dir of that equal-steps sweep",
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
            _is_list(v)
            and all(
                _is_list(c) and len(c) == 3 and all(_is_num(x) and 0 <= x <= 1 for x in c)
                for c in v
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
    "claim_timeout_s": number(gt=0),
    "progress": Rule("choose auto, true or false", lambda v: v == "auto" or isinstance(v, bool)),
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
}
EVAL = {"chunk_rays": integer(1)}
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
    "compare": Rule("must be a list of estimator names", _is_list),
    "n_values": int_list(1),
    "seeds": integer(1),
}
ONED = {
    "out": text(note="the output folder"),
    "scenes": Rule(
        "must be a non-empty list of configs/volume1d names", lambda v: _is_list(v) and len(v) > 0
    ),
    "n_values": int_list(1, note="colour evaluations per ray"),
    "seeds": integer(1),
    "base_seed": integer(0, SEED_MAX),
    "figure_n": integer(1),
    "table_n": int_list(1),
    "estimators": mapping(),
    "floor_study": mapping(null=True, required=False),
}


def check_oned(cfg: DictConfig, *, here: bool = True) -> None:
    """A composed ``nvs-oned`` config (the 1D study)."""
    c = resolved(cfg)
    v = check_keys(c, ONED)
    for i, name in enumerate(v["scenes"]):
        check_volume1d_name(name, f"scenes[{i}]")
    estimators = dict(_items(v["estimators"]))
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
        node.update(dict(_items(s.get("kwargs") or {})))
        check_target(node, f"{prefix}.kwargs", injected=())
    fs = v.get("floor_study")
    if fs is not None:
        f = check_keys(fs, FLOOR_STUDY, "floor_study")
        check_volume1d_name(f["scene"], "floor_study.scene")
        for key, names in (("estimator", [f["estimator"]]), ("compare", f["compare"])):
            for name in names:
                choice(*estimators, note="the keys of estimators").check(f"floor_study.{key}", name)
    writable_dir("out", v["out"])
