"""``nvs-bench``: one matrix cell (scene × field × integrator × budget × seed) end to end.

    nvs-bench scene=lego_truck field=plenoxels integrator=quadrature budget=quick seed=0
    nvs-bench -m experiment=quick          # a sweep declared in configs/experiment/

Generates (or reuses) the dataset, trains with the harness's loop, renders and scores the test
views, and writes one ``result.json`` with provenance into a deterministic folder under
``results_dir``. A cell whose valid, successful record exists with the same config hash is
skipped; a failing cell is recorded as failed and the sweep goes on.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from nvsbench.bench.cell.budget import planned_steps, resolve_steps
from nvsbench.bench.cell.data import RayBatch, rays_from_images
from nvsbench.bench.cell.evaluate import checkpoint_steps, curve_pixels, evaluate_views, pixel_psnr
from nvsbench.bench.cell.resources import (
    PeakMemory,
    pin_cpu_kernels,
    resolve_device,
    resolve_progress,
    resolve_threads,
)
from nvsbench.bench.cell.steps import failure_wrapper, timed
from nvsbench.bench.cell.threads import wait_policy, waits_passively
from nvsbench.bench.cell.train import step_flops, train_field
from nvsbench.bench.config import catalog, entry  # catalog: ${every:GROUP}
from nvsbench.bench.config.schema import ConfigError, check_bench
from nvsbench.bench.records import claims, sweep
from nvsbench.bench.records import results as R
from nvsbench.bench.records.sweep import FAILED, SKIPPED, Outcome, first_line
from nvsbench.bench.stats import cost
from nvsbench.bench.stats.geometry import PER_VIEW_KEYS, GeometryTruth, truth_from_dataset
from nvsbench.configs import CONFIG_DIR as CONFIG_ROOT
from nvsbench.scenes import suite  # suite hook: ${nerf_synthetic_scenes:ROOT}, location_free

suite.register_resolvers()
catalog.register_resolvers()
entry.register_resolvers()  # ${log_level:${verbose}} in configs/hydra/*_logging/bench.yaml

# Keys of the composed config that name *where* and *how often* things run, not *what* is
# measured: they are left out of the cell's identity (its config hash).
NON_IDENTITY_KEYS = (
    "results_dir",
    "cache_dir",
    "rerun",
    "threads",
    "cpu_kernels",  # recorded (machine.cpu_kernels, machine.cpu_capability); see pin_cpu_kernels
    "n_jobs",
    "progress",
    "claim_timeout_s",
    # which pairs a sweep runs, not what a cell measures (bench/config/catalog.py)
    "restrict_pairs",
    "verbose",  # what the console shows
)
CONFIG_DIR = str(CONFIG_ROOT)


def identity_parts(conf: dict) -> dict:
    """A resolved config (a plain dict, changed in place) less what does not decide what a
    cell measures; :func:`identity_config` and the equal-time calibration's match of a
    reference record (bench/cell/budget.py) both use it, so the two agree."""
    for k in NON_IDENTITY_KEYS:
        conf.pop(k, None)
    conf["field"].pop("steps", None)
    conf["field"].pop("sweep_with", None)  # which sweeps run the field, not what it measures
    # the digest a scene config expects checks the data, it does not choose it
    (conf.get("scene") or {}).pop("expected_digest", None)
    if conf["integrator"].get("backend") == "torch":  # splat's torch route: its earlier hash
        conf["integrator"].pop("backend")
        conf["integrator"]["impl"].pop("backend", None)
    if not conf.get("compile"):  # eager cells keep the hash they had before the key existed
        conf.pop("compile", None)
    return conf


def identity_config(cfg: DictConfig, device: str) -> dict:
    """What the cell measures: the resolved config less where/how-often keys, with the field's
    per-budget step table replaced by the steps this cell trains (so retuning another budget's
    steps does not invalidate this cell's record)."""
    conf = identity_parts(OmegaConf.to_container(cfg, resolve=True))
    try:
        conf["train_steps"] = resolve_steps(cfg)
    except ValueError:  # reported when the cell trains, as that cell's failure
        conf["train_steps"] = None
    conf["device"] = device
    return suite.location_free(conf)  # suite hook: records merge across machines


def cell_dir(cfg: DictConfig, chash: str) -> Path:
    name = f"{cfg.field.name}-{cfg.integrator.name}-{cfg.budget.name}-s{cfg.seed}-{chash[:10]}"
    return Path(cfg.results_dir) / str(cfg.scene.name) / name


@dataclass
class Cell:
    """Where a cell lives and what it is: the resolved identity of one matrix cell."""

    cfg: DictConfig
    device: str
    ident: dict  # identity_config(cfg, device)
    chash: str  # config_hash(ident)
    out: Path  # the cell's folder

    @property
    def record_path(self) -> Path:
        return self.out / R.RECORD_NAME


@dataclass
class CellData:
    """The rays a cell trains and is scored on, and what the record says about them."""

    train_rays: RayBatch
    test_rays: RayBatch  # the budget's first test_views test views
    aabb: list  # [2, 3]
    info: R.DatasetInfo
    curve_rays: RayBatch | None  # the fixed held-out pixels of the anytime curve
    curve_set: R.CurveSet | None
    geometry: GeometryTruth | None = None  # the test views' depth and the mesh


def resolve(cfg: DictConfig) -> Cell:
    """Step *resolve*: device, identity config, its hash and the cell's folder."""
    device = resolve_device(cfg.device)
    ident = identity_config(cfg, device)
    chash = R.config_hash(ident)
    return Cell(cfg, device, ident, chash, cell_dir(cfg, chash))


def skip_or_run(cell: Cell) -> R.Record | None:
    """Step *skip-or-run*: the existing ok record when the cell is done (and no rerun is asked),
    else None. An invalid record, a failed one or a forced rerun moves the old file to
    ``history/`` first, so a failed record never blocks a rerun and none is overwritten."""
    if not cell.record_path.exists():
        return None
    try:
        old = R.read_record(cell.record_path)
        if old["status"] == R.STATUS_OK and not cell.cfg.rerun:
            print(f"[nvs-bench] skip (done): {cell.out}{ran_elsewhere(old, cell.cfg)}")
            return old
    except R.InvalidRecord as e:
        print(f"[nvs-bench] invalid record, rerunning: {e}", file=sys.stderr)
    R.archive_record(cell.record_path)
    return None


def ran_elsewhere(old: R.Record, cfg: DictConfig) -> str:
    """A skipped cell's note when its record ran at another torch thread count than this run
    would (threads are not in the config hash, but they move numbers: docs/design.md §12)."""
    then = (old.get("machine") or {}).get("torch_threads")
    now = resolve_threads(cfg)
    if then is None or int(then) == now:
        return ""
    return f" (its record ran at {then} threads, this run {now}: rerun=true to redo it here)"


def record_header(cell: Cell) -> R.Record:
    """What the record says before the cell runs: identity and provenance."""
    cfg = cell.cfg
    return {
        "schema_version": R.SCHEMA_VERSION,
        "cell": cell.out.name,
        "scene": str(cfg.scene.name),
        "field": str(cfg.field.name),
        "integrator": str(cfg.integrator.name),
        "budget": str(cfg.budget.name),
        "seed": int(cfg.seed),
        "config": cell.ident,
        "config_hash": cell.chash,
        "git": R.git_info(),
        "versions": R.package_versions(),
        "machine": R.machine_info(cell.device, cfg.get("cpu_kernels")),
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def load_data(cell: Cell) -> CellData:
    """Step *load data*: generate or reuse the dataset; training rays and the scored test views."""
    from nvsbench.scenes.generate import digest_note, load_scene

    cfg = cell.cfg
    dataset = load_scene(cfg.scene, cfg.cache_dir)
    note = digest_note(cfg.scene, dataset.metadata)
    if note:
        print(f"[nvs-bench] {note}", file=sys.stderr)
    train_split, test_split = dataset.split("train"), dataset.split("test")
    n_test = cfg.budget.get("test_views")
    n_test = len(test_split.images) if n_test is None else int(n_test)
    train_rays = rays_from_images(
        train_split.images, train_split.poses, train_split.focal, dataset.aabb
    )
    test_rays = rays_from_images(
        test_split.images[:n_test], test_split.poses[:n_test], test_split.focal, dataset.aabb
    )
    info: R.DatasetInfo = {
        "root": Path(dataset.root).name,
        "n_train": int(train_split.images.shape[0]),
        "n_test": test_rays.image_shape[0],
        "resolution": [int(train_split.height), int(train_split.width)],
        "aabb": np.asarray(dataset.aabb).tolist(),
        "checksum": dataset.metadata.get("config_hash") if dataset.metadata else None,
        # The rendered files themselves: pyrender's software rasteriser can differ by a pixel
        # between CPUs for the same scene config, which moves results slightly.
        "files_sha256": R.files_digest(dataset.metadata),
        # per file, so that a reproduction check names the files that differ
        # (bench/records/reproduce.py)
        "files": R.short_file_digests(dataset.metadata),
        # where those files were made: what can explain another digest (scenes/machine.py)
        "generated_on": (dataset.metadata or {}).get("generated_on"),
    }
    curve_rays, curve_set = curve_data(cfg, dataset)
    truth = truth_from_dataset(dataset, test_rays.image_shape[0])
    return CellData(train_rays, test_rays, info["aabb"], info, curve_rays, curve_set, truth)


def curve_data(cfg: DictConfig, dataset) -> tuple[RayBatch | None, R.CurveSet | None]:
    """The anytime curve's pixels: ``curve.pixels`` fixed pixels of the first ``curve.views``
    views of the ``curve.split`` split (held out from training), or of the test split when the
    dataset has no such split. None when the curve is off (``curve.points=0``)."""
    c = cfg.curve
    if int(c.points) <= 0:
        return None, None
    split = str(c.split) if str(c.split) in dataset.available_splits else "test"
    views = dataset.split(split)
    k = min(int(c.views), len(views.images))
    rays = rays_from_images(views.images[:k], views.poses[:k], views.focal, dataset.aabb)
    pixels = curve_pixels(rays, int(c.pixels))
    return pixels, {"split": split, "views": k, "pixels": len(pixels)}


def build(cell: Cell, data: CellData):
    """Step *build*: seed, then instantiate the field and the integrator from their configs."""
    torch.manual_seed(int(cell.cfg.seed))
    np.random.seed(int(cell.cfg.seed))
    field_module = instantiate(cell.cfg.field.impl, aabb=data.aabb)
    integrator = instantiate(cell.cfg.integrator.impl)
    return field_module, integrator


def train(cell: Cell, field_module, integrator, data: CellData):
    """Step *train*: the harness's loop for the planned steps, with the reference workload
    interleaved (bench.stats.cost). Returns the record's ``train`` part, the loop's
    :class:`~nvsbench.bench.cell.train.TrainResult`, the anytime curve (with each point's clocks and
    cost) and the record's ``cost`` part."""
    cfg = cell.cfg
    steps, calibration = planned_steps(cfg)
    optim = cfg.field.optim
    batch_rays = int(cfg.budget.get("batch_rays") or optim.batch_rays)
    on_checkpoint = None
    if data.curve_rays is not None:
        curve_rays, chunk = data.curve_rays.to(cell.device), int(cfg.eval.chunk_rays)

        def on_checkpoint(snapshot) -> float:
            return pixel_psnr(snapshot, integrator, curve_rays, chunk)

    tr = train_field(
        field_module,
        integrator,
        data.train_rays,
        steps=steps,
        batch_rays=batch_rays,
        lr=float(optim.lr),
        lr_final=None if optim.get("lr_final") is None else float(optim.lr_final),
        seed=int(cfg.seed),
        device=cell.device,
        time_limit_s=cfg.budget.get("time_limit_s"),
        progress=resolve_progress(cfg.progress),
        checkpoints=checkpoint_steps(steps, int(cfg.curve.points)),
        on_checkpoint=on_checkpoint,
        compile=bool(cfg.get("compile", False)),
        probe=cost.ReferenceProbe(cell.device),
    )
    info: R.TrainInfo = {
        "steps": steps,
        "steps_done": tr.steps_done,
        "batch_rays": tr.rays_per_step,
        "rays_per_s": tr.rays_per_s,
        "final_train_psnr": tr.final_psnr,
        "stopped_by_time": tr.stopped_by_time,
        "loss_curve": tr.losses[:: max(1, len(tr.losses) // 100)],
        "density_evals_per_ray": tr.density_evals_per_ray,
        "color_evals_per_ray": tr.color_evals_per_ray,
        # fields that grow or prune (grids upsampled, Gaussians densified) end at another size
        "n_params_end": int(sum(p.numel() for p in field_module.parameters())),
        "flops_per_step": step_flops(
            field_module,
            integrator,
            data.train_rays,
            batch_rays=batch_rays,
            lr=float(optim.lr),
            seed=int(cfg.seed),
        ),
    }
    if calibration is not None:
        info["calibrated_from"] = calibration
    times = [t for _, t, _ in tr.curve] + [tr.train_s]
    cpu_times = [c["cpu_s"] for c in tr.curve_clocks] + [tr.cpu_s]
    cc = cost.cell_cost(
        times,
        tr.reference,
        tr.calibration,
        torch.get_num_threads(),
        cpu_times,
        passive=waits_passively(),
    )
    curve: list[R.CurvePoint] = [
        {"step": step, "train_s": train_s, "psnr": value, **clocks, "ref_units": u, "idle_s": i}
        for (step, train_s, value), clocks, u, i in zip(
            tr.curve, tr.curve_clocks, cc.ref_units, cc.idle_s, strict=False
        )
    ]
    cost_info: R.Cost = {
        "reference": cost.REFERENCE_NAME,
        "threads": torch.get_num_threads(),
        "clock": cc.clock,
        "omp_wait_policy": wait_policy()["omp_wait_policy"],
        "interval_s": cost.PROBE_INTERVAL_S,
        "samples": tr.reference,
        "calibration": tr.calibration,
        "idle_reference_s": cc.idle_reference_s,
        "median_reference_s": cc.median_reference_s,
        "ref_units": cc.ref_units[-1],
        "idle_s": cc.idle_s[-1],
    }
    return info, tr, curve, cost_info


def clock_timing(tr) -> R.Timing:
    """The record's training clocks: wall and CPU seconds, their ratio, the probe's seconds,
    the load average around training and torch.compile's seconds."""
    return {
        "train_s": tr.train_s,
        "cpu_s": tr.cpu_s,
        "cpu_per_wall": tr.cpu_s / max(tr.train_s, 1e-9),
        "probe_s": tr.probe_s,
        "load_start": tr.load_start,
        "load_end": tr.load_end,
        "compile_s": tr.compile_s,
    }


def evaluate(cell: Cell, field_module, integrator, data: CellData, folder="renders") -> dict:
    """Step *evaluate*: render, save (under ``folder``) and score the test views
    (bench.cell.evaluate's protocol)."""
    return evaluate_views(
        field_module,
        integrator,
        data.test_rays.to(cell.device),
        cell.out / folder,
        chunk_rays=int(cell.cfg.eval.chunk_rays),
        truth=data.geometry,
    )


def evaluate_also(cell: Cell, field_module, data: CellData) -> list[dict]:
    """Step *evaluate-also*: the trained field rendered again, by each integrator named in
    ``eval.also_with`` (configs/integrator/NAME.yaml) other than the cell's own, on the same test
    views (renders under ``renders_NAME/``): one trained model, several renderers. An integrator
    the field cannot pair with is listed with the reason."""
    out = []
    for name in cell.cfg.eval.get("also_with") or []:
        name = str(name)
        if name == str(cell.cfg.integrator.name):
            continue
        conf = OmegaConf.load(CONFIG_ROOT / "integrator" / f"{name}.yaml")  # checked by name
        integrator = instantiate(conf.impl)
        missing = integrator.missing_capabilities(field_module)
        if missing:
            out.append({"integrator": name, "skipped": f"needs {', '.join(missing)}"})
            continue
        ev = evaluate(cell, field_module, integrator, data, folder=f"renders_{name}")
        m = ev["metrics"]
        out.append(
            {
                "integrator": name,
                "psnr": m["psnr"],
                "ssim": m["ssim"],
                "per_view": m["per_view"],
                **{k: m.get(k) for k in PER_VIEW_KEYS},
                "render_s_per_image": ev["render_s_per_image"],
                "density_evals_per_ray": ev["density_evals_per_ray"],
                "color_evals_per_ray": ev["color_evals_per_ray"],
                "files": ev["files"],
            }
        )
    return out


def write(cell: Cell, rec: R.Record) -> None:
    """Step *write*: the record, atomically, and the cell's one-line summary."""
    rec["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    R.write_json_atomic(cell.record_path, rec)
    if rec["status"] == R.STATUS_OK:
        m, timing = rec["metrics"], rec["timing"]
        print(
            f"[nvs-bench] {cell.out.name}: PSNR {m['psnr']:.2f} SSIM {m['ssim']:.4f} "
            f"train {timing['train_s']:.1f}s render {1000 * timing['render_s_per_image']:.0f} "
            f"ms/img -> {cell.record_path}"
        )


def pair_left_out(cfg: DictConfig) -> str | None:
    """Why this cell's field × integrator pair does not run, as ``KIND: reason`` (a kind of
    ``sweep.PAIR_SKIPS``), or None (bench/config/catalog.py)."""
    mismatch = catalog.pair_mismatch(cfg.field, cfg.integrator)
    if mismatch is not None:
        return f"{sweep.INCOMPATIBLE}: {mismatch}"
    excluded = catalog.sweep_exclusion(cfg.field, cfg.integrator) if cfg.restrict_pairs else None
    return None if excluded is None else f"{sweep.NOT_IN_SWEEP}: {excluded}"


def run_cell(cfg: DictConfig) -> Outcome:
    """Run one cell (or skip it when its ok record exists or another worker holds its claim)
    and say how it ended."""
    left_out = pair_left_out(cfg)
    if left_out is not None:
        # a sweep counts these in one line of its summary (bench/records/sweep.py)
        if cfg.get("verbose") or not sweep.is_multirun():
            kind, _, why = left_out.partition(": ")
            print(f"[nvs-bench] skip ({kind}): {cell_label(cfg)}: {why}")
        return Outcome(cell_label(cfg), SKIPPED, reason=left_out)
    cell = resolve(cfg)
    ours, holder = claims.acquire(cell.out, float(cfg.claim_timeout_s))
    if ours is None:
        who = "a worker" if holder is None else holder.describe()
        print(f"[nvs-bench] skip (claimed by {who}): {cell.out}")
        return Outcome(cell.out.name, SKIPPED, reason=f"claimed by {who}")
    try:
        done = skip_or_run(cell)
        if done is not None:
            return Outcome(cell.out.name, SKIPPED, reason="done", record=str(cell.record_path))
        rec = run_steps(cell)
    finally:
        claims.release(cell.out, ours)
    error = first_line(rec.get("error", ""))
    return Outcome(cell.out.name, rec["status"], error=error, record=str(cell.record_path))


def run_steps(cell: Cell) -> R.Record:
    """The steps after skip-or-run, in the failure wrapper; writes and returns the record."""
    torch.set_num_threads(resolve_threads(cell.cfg))
    rec = record_header(cell)
    timing: R.Timing = {}
    t_total = time.perf_counter()
    with failure_wrapper(rec) as step:
        with PeakMemory() as mem:
            data = step("dataset", timed(timing, "dataset_s", load_data), cell)
            rec["dataset"] = data.info
            field_module, integrator = step("build", build, cell, data)
            rec["n_params"] = int(sum(p.numel() for p in field_module.parameters()))
            rec["train"], tr, curve, rec["cost"] = step(
                "train", train, cell, field_module, integrator, data
            )
            timing.update(clock_timing(tr))
            if data.curve_set is not None:
                rec["curve"], rec["curve_set"], timing["curve_eval_s"] = (
                    curve,
                    data.curve_set,
                    tr.checkpoint_s,
                )
            ev = step(
                "evaluate", timed(timing, "eval_s", evaluate), cell, field_module, integrator, data
            )
            timing["render_s_per_image"] = ev["render_s_per_image"]
            timing["geometry_s"] = ev["geometry_s"]  # of eval_s: the geometry figures' share
            if cell.cfg.eval.get("also_with"):
                rec["also_rendered"] = step(
                    "evaluate-also", evaluate_also, cell, field_module, data
                )
        rec["metrics"] = ev["metrics"]
        rec["eval_counts"] = {
            "density_evals_per_ray": ev["density_evals_per_ray"],
            "color_evals_per_ray": ev["color_evals_per_ray"],
        }
        rec["renders"] = ev["files"]
        rec["protocol"] = ev["protocol"]
        rec["memory"] = {
            "peak_rss_mb": mem.peak / 2**20,
            "cuda_peak_mb": None if mem.cuda_peak is None else mem.cuda_peak / 2**20,
        }
    timing["total_s"] = time.perf_counter() - t_total
    rec["timing"] = timing
    write(cell, rec)
    return rec


def run(cfg: DictConfig):
    task = cfg.get("task", "cell")
    if task == "cell":
        try:
            check_bench(cfg)  # a sweep's cell wrong only in combination: before its dataset
            pin_cpu_kernels(str(cfg.get("cpu_kernels", "reproducible")))  # before tensor work
            outcome = run_cell(cfg)
        except ConfigError as e:
            outcome = Outcome(cell_label(cfg), FAILED, error=f"config error: {e}")
            print(f"[nvs-bench] FAILED {outcome.cell}: {outcome.error}", file=sys.stderr)
        except Exception as e:  # the cell never got a folder (bad config): nothing to record
            outcome = Outcome(cell_label(cfg), FAILED, error=first_line(f"{type(e).__name__}: {e}"))
            print(f"[nvs-bench] FAILED {outcome.cell}: {outcome.error}", file=sys.stderr)
        sweep.report(outcome)
        return outcome
    if task == "oned":
        from nvsbench.bench.oned.cli import run_from_bench

        return run_from_bench(cfg)
    raise ValueError(f"unknown task={task!r}; choose 'cell' or 'oned'")


def cell_label(cfg: DictConfig) -> str:
    """A cell's name for messages, from its config alone (no hash: that may be what failed)."""
    try:
        return (
            f"{cfg.scene.name}/{cfg.field.name}-{cfg.integrator.name}-{cfg.budget.name}-s{cfg.seed}"
        )
    except Exception:  # an unresolvable config: the job's overrides name it
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            return " ".join(HydraConfig.get().overrides.task)
        return "cell"


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="bench")
def hydra_main(cfg: DictConfig):
    return run(cfg)


def main() -> None:
    """``nvs-bench``: exits 2 with one line when the command line or its config is misused
    (before any cell runs; ``nvsbench.bench.config.entry``), 1 when the cell, or any cell of the
    sweep, failed. ``-v`` is ``verbose=true``."""
    sys.argv[1:] = entry.verbose_flag(sys.argv[1:])
    entry.hydra_preflight("nvs-bench", "bench", check_bench)
    hydra_main()
    sys.exit(sweep.exit_status())


if __name__ == "__main__":
    main()
