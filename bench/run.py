"""``nvs-bench``: one matrix cell (scene × field × integrator × budget × seed) end to end.

    nvs-bench scene=lego_truck field=plenoxels integrator=quadrature budget=quick seed=0
    nvs-bench -m experiment=quick          # a sweep declared in configs/experiment/

Generates (or reuses) the dataset, trains with the harness's loop, renders and scores the test
views, and writes one ``result.json`` with provenance into a deterministic folder under
``results_dir``. A cell whose valid, successful record exists with the same config hash is
skipped; a failing cell is recorded as failed and the sweep goes on.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from nvsbench.bench import catalog, claims, cost, sweep  # catalog: ${every:GROUP}
from nvsbench.bench import results as R
from nvsbench.bench.config_schema import ConfigError, check_bench
from nvsbench.bench.data import RayBatch, rays_from_images
from nvsbench.bench.entry import hydra_preflight
from nvsbench.bench.evaluate import checkpoint_steps, curve_pixels, evaluate_views, pixel_psnr
from nvsbench.bench.sweep import FAILED, SKIPPED, Outcome, first_line
from nvsbench.bench.train import TrainingDiverged, step_flops, train_field
from nvsbench.configs import CONFIG_DIR as CONFIG_ROOT
from nvsbench.scenes import suite  # suite hook: ${nerf_synthetic_scenes:ROOT}, location_free

suite.register_resolvers()
catalog.register_resolvers()

# Keys of the composed config that name *where* and *how often* things run, not *what* is
# measured: they are left out of the cell's identity (its config hash).
NON_IDENTITY_KEYS = (
    "results_dir",
    "cache_dir",
    "rerun",
    "threads",
    "n_jobs",
    "progress",
    "claim_timeout_s",
)
# How often the peak-memory monitor samples the resident set size.
MEMORY_SAMPLE_S = 0.05
CONFIG_DIR = str(CONFIG_ROOT)


def resolve_device(name: str) -> str:
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={name!r} requested but CUDA is not available; use device=cpu")
    return name


def resolve_threads(cfg: DictConfig) -> int:
    """Torch threads for this job: ``threads`` if set, else cores / parallel jobs (≥ 1).

    Oversubscribing the cores (every joblib worker using all of them) slows training several
    times over (docs/design.md §11).
    """
    if cfg.get("threads"):
        return int(cfg.threads)
    n_jobs = int(cfg.get("n_jobs") or 1)
    return max(1, (os.cpu_count() or 1) // max(n_jobs, 1))


def resolve_progress(value) -> bool:
    """``progress=auto`` shows the bar only on an interactive terminal."""
    if value == "auto":
        return sys.stderr.isatty()
    return bool(value)


def resolve_steps(cfg: DictConfig) -> int:
    """Training steps of this cell (see :func:`planned_steps`)."""
    return planned_steps(cfg)[0]


def planned_steps(cfg: DictConfig) -> tuple[int, dict | None]:
    """Training steps: ``budget.steps`` if set; for a wall-time budget (``budget.wall_s``) the
    steps calibrated from a reference record, returned with that record's summary
    (:func:`wall_time_steps`); else the field's schedule for this budget."""
    if cfg.budget.get("steps") is not None:
        return int(cfg.budget.steps), None
    if cfg.budget.get("wall_s") is not None:
        return wall_time_steps(cfg)
    per_field = cfg.field.get("steps") or {}
    if cfg.budget.name not in per_field:
        raise ValueError(
            f"field {cfg.field.name!r} has no step count for budget {cfg.budget.name!r}: add "
            f"'steps: {{{cfg.budget.name}: N}}' to configs/field/{cfg.field.name}.yaml or set "
            f"budget.steps=N"
        )
    return int(per_field[cfg.budget.name]), None


def wall_time_steps(cfg: DictConfig) -> tuple[int, dict]:
    """Steps that make this cell train for about ``budget.wall_s`` idle seconds, and their
    source.

    Equal wall time with each method's whole schedule (learning-rate decay, upsampling,
    pruning: all fractions of the step count) needs the step count up front, so it is scaled
    from the same cell's measured run at the reference budget. The reference is the ok record
    under ``budget.calibrate_from`` whose scene, field, integrator, seed and device equal this
    cell's and whose budget is ``budget.reference``. Its cost in reference units
    (:mod:`nvsbench.bench.cost`) does not move with the load it ran under, so: target units =
    wall_s / idle reference seconds (the median over that folder's records at the same thread
    count, one constant for every cell), steps = round(ref_steps · target / ref_units). A
    reference record from before the cost model has only wall seconds: steps = round(ref_steps
    · wall_s / ref_train_s), with a warning that they carry the load of that run. The cell's
    own train_s and cost are recorded as measured, so any drift shows.
    """
    b = cfg.budget
    root = Path(str(b.get("calibrate_from") or ""))
    ref_budget = str(b.get("reference") or "")
    if not root.parts or not ref_budget:
        raise ValueError(
            "budget.wall_s needs budget.calibrate_from (a results dir of the "
            "equal-steps sweep) and budget.reference (its budget name)"
        )
    want = suite.location_free(OmegaConf.to_container(cfg, resolve=True))  # suite hook
    want["field"].pop("steps", None)
    device = resolve_device(cfg.device)
    records, _ = R.find_records(root / str(cfg.scene.name)) if root.exists() else ([], [])
    for rec in records:
        c = rec["config"]
        if (
            rec["status"] == R.STATUS_OK
            and c["budget"]["name"] == ref_budget
            and c["field"] == want["field"]
            and c["integrator"] == want["integrator"]
            and c["scene"] == want["scene"]
            and c["seed"] == want["seed"]
            and c["device"] == device
        ):
            ref_steps, ref_s = int(rec["train"]["steps_done"]), float(rec["timing"]["train_s"])
            source = {"record": rec["cell"], "steps": ref_steps, "train_s": ref_s}
            units = (rec.get("cost") or {}).get("ref_units")
            if not units or rec["cost"].get("reference") != cost.REFERENCE_NAME:
                print(
                    f"[nvs-bench] warning: budget.wall_s: reference record {rec['cell']} has no "
                    f"cost in {cost.REFERENCE_NAME} units (older record); scaling steps from "
                    "its wall seconds, which carry the load it ran under",
                    file=sys.stderr,
                )
                return max(1, round(ref_steps * float(b.wall_s) / ref_s)), source
            idle = idle_reference_seconds(records, device, rec["cost"]["threads"])
            target = float(b.wall_s) / idle
            steps = cost.equal_cost_steps(ref_steps, float(units), target)
            return steps, {
                **source,
                "ref_units": float(units),
                "target_units": target,
                "idle_reference_s": idle,
            }
    raise ValueError(
        f"budget.wall_s: no ok record of {cfg.field.name} x {cfg.integrator.name} "
        f"(n_color={cfg.integrator.get('n_color')}, seed={cfg.seed}, {device}) at budget "
        f"{ref_budget!r} under {root}/{cfg.scene.name}: run that sweep first (its "
        f"results_dir must be budget.calibrate_from) or set budget.steps=N"
    )


def idle_reference_seconds(records: list[R.Record], device: str, threads: int) -> float:
    """Seconds per reference unit on an idle machine, one constant for a calibration folder:
    the median of its ok records' ``cost.idle_reference_s`` on ``device`` at ``threads``."""
    idle = [
        r["cost"]["idle_reference_s"]
        for r in records
        if r["status"] == R.STATUS_OK
        and (r.get("cost") or {}).get("reference") == cost.REFERENCE_NAME
        and r["cost"].get("threads") == threads
        and r["config"].get("device") == device
    ]
    return float(np.median(idle))


def identity_config(cfg: DictConfig, device: str) -> dict:
    """What the cell measures: the resolved config less where/how-often keys, with the field's
    per-budget step table replaced by the steps this cell trains (so retuning another budget's
    steps does not invalidate this cell's record)."""
    conf = OmegaConf.to_container(cfg, resolve=True)
    for k in NON_IDENTITY_KEYS:
        conf.pop(k, None)
    conf["field"].pop("steps", None)
    if not conf.get("compile"):  # eager cells keep the hash they had before the key existed
        conf.pop("compile", None)
    try:
        conf["train_steps"] = resolve_steps(cfg)
    except ValueError:  # reported when the cell trains, as that cell's failure
        conf["train_steps"] = None
    conf["device"] = device
    return suite.location_free(conf)  # suite hook: records merge across machines


def cell_dir(cfg: DictConfig, chash: str) -> Path:
    name = f"{cfg.field.name}-{cfg.integrator.name}-{cfg.budget.name}-s{cfg.seed}-{chash[:10]}"
    return Path(cfg.results_dir) / str(cfg.scene.name) / name


class PeakMemory:
    """Peak resident memory of this process during a block (Linux /proc; ru_maxrss fallback)."""

    def __enter__(self):
        self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()
        return self

    def _watch(self):
        while not self._stop.wait(MEMORY_SAMPLE_S):
            self.peak = max(self.peak, self._rss())

    @staticmethod
    def _rss() -> int:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        except OSError:
            import resource

            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())
        self.cuda_peak = torch.cuda.max_memory_allocated() if torch.cuda.is_available() else None
        return False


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


class Steps:
    """Runs the runner's named steps and remembers which one is in progress, so that a failure
    is recorded with the step that raised (``failed_phase``)."""

    def __init__(self):
        self.phase = "setup"

    def __call__(self, phase: str, fn, *args):
        self.phase = phase
        return fn(*args)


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
            print(f"[nvs-bench] skip (done): {cell.out}")
            return old
    except R.InvalidRecord as e:
        print(f"[nvs-bench] invalid record, rerunning: {e}", file=sys.stderr)
    R.archive_record(cell.record_path)
    return None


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
        "machine": R.machine_info(cell.device),
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def load_data(cell: Cell) -> CellData:
    """Step *load data*: generate or reuse the dataset; training rays and the scored test views."""
    from nvsbench.scenes.generate import load_scene

    cfg = cell.cfg
    dataset = load_scene(cfg.scene, cfg.cache_dir)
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
    }
    curve_rays, curve_set = curve_data(cfg, dataset)
    return CellData(train_rays, test_rays, info["aabb"], info, curve_rays, curve_set)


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
    interleaved (bench.cost). Returns the record's ``train`` part, the loop's
    :class:`~nvsbench.bench.train.TrainResult`, the anytime curve (with each point's clocks and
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
        "batch_rays": batch_rays,
        "rays_per_s": tr.rays_per_s,
        "final_train_psnr": tr.final_psnr,
        "stopped_by_time": tr.stopped_by_time,
        "loss_curve": tr.losses[:: max(1, len(tr.losses) // 100)],
        "density_evals_per_ray": tr.density_evals_per_ray,
        "color_evals_per_ray": tr.color_evals_per_ray,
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
    cc = cost.cell_cost(times, tr.reference, tr.calibration, torch.get_num_threads())
    curve: list[R.CurvePoint] = [
        {"step": step, "train_s": train_s, "psnr": value, **clocks, "ref_units": u, "idle_s": i}
        for (step, train_s, value), clocks, u, i in zip(
            tr.curve, tr.curve_clocks, cc.ref_units, cc.idle_s, strict=False
        )
    ]
    cost_info: R.Cost = {
        "reference": cost.REFERENCE_NAME,
        "threads": torch.get_num_threads(),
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


def evaluate(cell: Cell, field_module, integrator, data: CellData) -> dict:
    """Step *evaluate*: render, save and score the test views (bench.evaluate's protocol)."""
    return evaluate_views(
        field_module,
        integrator,
        data.test_rays.to(cell.device),
        cell.out / "renders",
        chunk_rays=int(cell.cfg.eval.chunk_rays),
    )


def timed(timing: R.Timing, key: str, fn):
    """``fn`` wrapped so that its wall seconds land in ``timing[key]`` when it returns."""

    def call(*args):
        t0 = time.perf_counter()
        value = fn(*args)
        timing[key] = time.perf_counter() - t0
        return value

    return call


@contextmanager
def failure_wrapper(rec: R.Record):
    """The one failure wrapper around a cell's steps: an exception in any step is recorded as
    the cell's failure (type, message, step, traceback) and reported in one line; the sweep goes
    on. Yields the :class:`Steps` runner."""
    steps = Steps()
    try:
        yield steps
        rec["status"] = R.STATUS_OK
    except Exception as e:  # one failing cell must not stop the sweep
        rec["status"] = R.STATUS_FAILED
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["failed_phase"] = steps.phase
        rec["traceback"] = traceback.format_exc()
        if isinstance(e, TrainingDiverged):
            rec["failed_step"], rec["failed_loss"] = e.step, e.loss
        print(
            f"[nvs-bench] FAILED {rec['cell']} in {steps.phase}: {first_line(rec['error'])}\n"
            f"[nvs-bench]   traceback in {rec['cell']}/{R.RECORD_NAME}",
            file=sys.stderr,
        )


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


def run_cell(cfg: DictConfig) -> Outcome:
    """Run one cell (or skip it when its ok record exists or another worker holds its claim)
    and say how it ended."""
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
        from nvsbench.bench.oned import run_from_bench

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
    (before any cell runs; ``nvsbench.bench.entry``), 1 when the cell, or any cell of the sweep,
    failed."""
    hydra_preflight("nvs-bench", "bench", check_bench)
    hydra_main()
    sys.exit(sweep.exit_status())


if __name__ == "__main__":
    main()
