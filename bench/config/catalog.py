"""What "every field" and "every integrator" mean: the configs of a group, less a rule written once.

    hydra.sweeper.params:
      field: ${every:field}            # dvgo,nerf,nerf_sh,ngp,nsvf,ours_grid,plenoxels
      integrator: ${every:integrator}

A config added to ``configs/field/`` or ``configs/integrator/`` (``docs/adding_a_method.md``)
is in every sweep that says ``${every:GROUP}`` and in ``nvs-perf``'s defaults with no list
edited. Left out are the names :data:`NOT_IN_EVERY` matches: paper-scale variants (``*_paper``,
far too large for a sweep of every method) and the seed study's variants of nerf and ours_grid
(``experiment=seed_table`` runs them beside those two). Experiments that study a chosen subset
(equal_cost, rvs_grids, seed_table, ...) keep their explicit lists.

Not every field pairs with every integrator: :func:`pair_mismatch` names what an integrator
needs and a field lacks (``Integrator.missing_capabilities``, from the field's class, before
anything is built), ``nvs-bench`` skips such a cell with that reason, and
:func:`compatible_pairs` is the sweep's cells that run (what ``.ci/run`` expects).

A compatible pair may still be left out of sweeps of every method for its cost: a field config
may name the integrators it is swept with (``sweep_with``, e.g. ``gaussians``: ``[splat]``,
because volume-rendering thousands of Gaussians at every sample costs minutes a cell). A
cell composed with ``restrict_pairs: true`` (the experiments that sweep every field set it)
is then skipped with that reason (:func:`sweep_exclusion`); named on the command line, or in
an experiment that lists its pairs (``experiment=gaussians``), the pair runs.

The names come from Hydra's config loader when a Hydra app is composing (the listing the override
grammar's ``glob(*)`` sweeps, so ``nvs-bench --config-dir DIR`` adds ``DIR/field/*.yaml``), else
from the package's own ``configs/`` folder; either way sorted, as ``glob`` sorts them. A cell's
choice is a plain override (``field=nerf``), so no cell's config, and no config hash, depends
on how its sweep was written.
"""

from __future__ import annotations

from fnmatch import fnmatchcase

from hydra.core.global_hydra import GlobalHydra
from hydra.utils import get_class, instantiate
from omegaconf import OmegaConf

from nvsbench.configs import CONFIG_DIR

# Resolver name used in configs/experiment/*.yaml: ${every:field}, ${every:integrator}.
RESOLVER = "every"
# Config names no ${every:GROUP} sweep runs, as fnmatch patterns: "*" applies to every group.
NOT_IN_EVERY: dict[str, tuple[str, ...]] = {
    "*": ("*_paper",),  # paper-scale variants
    "field": ("nerf_square", "fourier_square", "fourier15", "ours_grid15", "ours_grid31"),
}


class CatalogError(ValueError):
    """A config group with no config to sweep."""


def group_options(group: str) -> list[str]:
    """Every config name of ``group``, sorted: from the running Hydra app's config loader (its
    whole search path) when one is initialized, else from the package's ``configs/GROUP/``."""
    gh = GlobalHydra.instance()
    if gh.is_initialized():
        return sorted(gh.config_loader().get_group_options(group))
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def left_out(group: str, name: str) -> bool:
    """Whether :data:`NOT_IN_EVERY` keeps config ``name`` of ``group`` out of ``every(group)``."""
    patterns = NOT_IN_EVERY["*"] + NOT_IN_EVERY.get(group, ())
    return any(fnmatchcase(name, p) for p in patterns)


def every(group: str) -> list[str]:
    """The configs of ``group`` a sweep of "every" one runs, sorted.

    >>> every("integrator")[:2]
    ['hierarchical', 'ours_hierarchical']
    """
    names = [n for n in group_options(str(group)) if not left_out(str(group), n)]
    if not names:
        raise CatalogError(f"${{{RESOLVER}:{group}}}: no config to sweep in config group {group!r}")
    return names


def sweep(group: str) -> str:
    """``every(group)`` as a Hydra choice sweep, ``a,b,c`` (the ``${every:GROUP}`` resolver)."""
    return ",".join(every(group))


def pair_mismatch(field_cfg, integrator_cfg) -> str | None:
    """Why the field and integrator configs (the ``field`` / ``integrator`` nodes) cannot pair,
    or None: the capabilities the integrator needs and the field's class lacks."""
    field_cls = get_class(str(field_cfg.impl._target_))
    integrator = instantiate(integrator_cfg.impl)
    missing = integrator.missing_capabilities(field_cls)
    if not missing:
        return None
    return (
        f"integrator {integrator_cfg.name!r} needs {', '.join(missing)}; "
        f"field {field_cfg.name!r} ({field_cls.__name__}) lacks it"
    )


def sweep_exclusion(field_cfg, integrator_cfg) -> str | None:
    """Why a sweep of every method leaves the pair out (the field config's ``sweep_with`` does
    not name the integrator), or None."""
    names = field_cfg.get("sweep_with")
    if names is None or str(integrator_cfg.name) in [str(n) for n in names]:
        return None
    return (
        f"field {field_cfg.name!r} is swept only with {', '.join(map(str, names))} "
        f"(its config's sweep_with); run field={field_cfg.name} integrator={integrator_cfg.name} "
        f"by name, or experiment=gaussians"
    )


def compatible_pairs(*, restricted: bool = True) -> list[tuple[str, str]]:
    """``(field, integrator)`` of ``every("field") × every("integrator")`` that pair, from the
    package's configs; ``restricted``: less the pairs :func:`sweep_exclusion` leaves out (what
    a sweep of every method runs)."""
    load = {
        g: {n: OmegaConf.load(CONFIG_DIR / g / f"{n}.yaml") for n in every(g)}
        for g in ("field", "integrator")
    }
    return [
        (f, i)
        for f, fc in load["field"].items()
        for i, ic in load["integrator"].items()
        if pair_mismatch(fc, ic) is None and not (restricted and sweep_exclusion(fc, ic))
    ]


def register_resolvers() -> None:
    """Register ``${every:GROUP}`` (idempotent)."""
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, sweep)


def expected_digest(scene: str, config_hash: str | None) -> str | None:
    """The dataset digest ``configs/scene/SCENE.yaml`` names for a dataset config hash (the
    record's ``dataset.checksum``), or None where the scene has no such config or names none."""
    p = CONFIG_DIR / "scene" / f"{scene}.yaml"
    if not p.is_file() or not config_hash:
        return None
    want = (OmegaConf.load(p).get("expected_digest") or {}).get(str(config_hash))
    return str(want).lower() if want else None


def experiment_report(name: str | None) -> dict:
    """The report node (``hydra.callbacks.report``) of ``configs/experiment/NAME.yaml``, its
    interpolations unresolved; empty where there is no such experiment or it writes no report."""
    p = CONFIG_DIR / "experiment" / f"{name}.yaml"
    if not name or not p.is_file():
        return {}
    node = OmegaConf.select(OmegaConf.load(p), "hydra.callbacks.report")
    return dict(OmegaConf.to_container(node, resolve=False)) if node is not None else {}
