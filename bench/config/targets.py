"""``_target_`` config nodes checked against the constructor they name: an unknown key lists
the parameters, a missing one without a default is named, and a value's type must match the
parameter's annotation (or its default's type). A ``**kwargs`` is followed to the base class.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import re
from collections.abc import Callable, Iterable
from typing import Any

from nvsbench.bench.config.rules import (
    MISSING_VALUE,
    ConfigError,
    Rule,
    int_list,
    integer,
    is_int,
    is_list,
    is_num,
    node_items,
    num_list,
    number,
)

# Keys Hydra's instantiate reads itself; they are not constructor parameters.
HYDRA_KEYS = ("_target_", "_recursive_", "_convert_", "_partial_", "_args_")
# Constructor arguments the runner passes itself (``instantiate(cfg.field.impl, aabb=...)``).
INJECTED = ("aabb",)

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
    "int": ("an integer", is_int),
    "float": ("a number", is_num),
    "str": ("a string", lambda v: isinstance(v, str)),
    "Sequence": ("a list", is_list),
    "list": ("a list", is_list),
    "tuple": ("a list", is_list),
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
    values = dict(node_items(node))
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
