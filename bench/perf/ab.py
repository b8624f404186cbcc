"""``nvs-perf --ab REV``: the working tree's training step against a git revision's, paired.

Every given field × integrator is one cell. For each, both sides run as worker processes
started together, each with its own code (the revision in a temporary ``git worktree``,
imported ahead of the installed package), the same cell, scene, seed and thread count. The
parent alternates them round by round (A then B, then B then A, ...) and times the reference
workload (bench.stats.cost) right before and after each side's round. A cell's verdict pairs the
rounds: the ratio working tree / REV of the step's wall seconds (geometric mean of the paired
rounds), with a 95 % bootstrap CI (``verdicts.compare`` on the logs), and "slower", "faster"
or "cannot tell" from it (:func:`ab_verdict`); the same ratio in reference units is printed
beside it. Wall seconds decide: on the rounds of issue 43 their interval was the narrower one
every time (the reference is a matmul, which load and the thread count move differently from
a training step), and the alternation already pairs each round with its neighbour's load.
The exit status is :data:`SLOWER_EXIT` when a cell is slower beyond its interval
(:func:`exit_code`), so a script can gate on it.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from nvsbench.bench.stats import cost
from nvsbench.bench.stats.verdicts import MIN_PAIRS, compare

# Reference samples before and after each side's round (their median sets the round's unit):
# one sample is a few ms against a round of seconds, and one scheduler slice can double it.
REF_SAMPLES = 5

# Rounds per cell when --repeats is not given: twice the pairs a verdict needs (MIN_PAIRS), so a
# round lost to a burst of load does not leave the default run without an answer.
AB_ROUNDS = 2 * MIN_PAIRS

# Exit statuses of ``nvs-perf --ab``: 0 no cell slower beyond its interval; 1 a cell could not
# be timed on a side (its line says why); 2 a misused argument; SLOWER_EXIT a cell is slower.
SLOWER_EXIT = 3

SLOWER, FASTER, CANNOT_TELL = "slower", "faster", "cannot tell"

# The worker: imports whichever nvsbench comes first on its path, prepares one cell with that
# code's nvs-perf helpers, then times `steps` steps per line read ("time") until "quit".
WORKER = r"""
import json, sys, torch
torch.set_num_threads(int(sys.argv[1]))
from hydra import compose, initialize_config_dir
try:
    from nvsbench.bench.cell.data import rays_from_images
    from nvsbench.bench.perf import cells as perf
except ImportError:  # a revision from before bench/ had subpackages: the same helpers, flat
    from nvsbench.bench import perf
    from nvsbench.bench.data import rays_from_images
from nvsbench.configs import CONFIG_DIR
from nvsbench.scenes.generate import load_scene
field, integ, scene, cache, device, steps = sys.argv[2:8]
overrides = sys.argv[8:]
with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
    cfg = compose("bench", overrides=[f"scene={scene}"])
    cfg_cell = compose("bench", overrides=[f"field={field}", f"integrator={integ}", *overrides])
dataset = load_scene(cfg.scene, cache)
tr = dataset.split("train")
rays = rays_from_images(tr.images, tr.poses, tr.focal, dataset.aabb)
rays = rays.index((rays.far > rays.near).nonzero()[:, 0]).to(device)
cell = perf.prepare_cell(field, integ, dataset, rays, device=device, overrides=overrides)
if getattr(cell["integrator"], "renders_images", False):
    # a step is one whole training view (the harness's batch_loss), on every image's rays
    try:
        from nvsbench.bench.cell.train import batch_loss, make_optimizer
    except ImportError:  # before bench/ had subpackages
        from nvsbench.bench.train import batch_loss, make_optimizer
    views = rays_from_images(tr.images, tr.poses, tr.focal, dataset.aabb).to(device)
    opt = make_optimizer(cell["field"], float(cfg_cell.field.optim.lr))
    gen = torch.Generator().manual_seed(0)
    def image_step():
        loss, _, _ = batch_loss(cell["field"], cell["integrator"], views, 0, gen, device)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    cell["step"] = image_step
for _ in range(2):
    cell["step"]()
print(json.dumps({"ready": perf.__file__}), flush=True)
for line in sys.stdin:
    if line.strip() != "time":
        break
    print(json.dumps({"s": perf.time_steps(cell["step"], int(steps), device)}), flush=True)
"""


class Side:
    """One worker process and its timings."""

    def __init__(self, name: str, argv: list[str], env: dict):
        self.name = name
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER, *argv],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.units: list[float] = []
        self.step_s: list[float] = []

    def read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.name}: worker ended: {last_error(self.proc.stderr.read())}")
        return json.loads(line)

    def round(self, probe: cost.ReferenceProbe) -> None:
        refs = [probe.sample()[0] for _ in range(REF_SAMPLES)]
        self.proc.stdin.write("time\n")
        self.proc.stdin.flush()
        s = float(self.read()["s"])
        refs += [probe.sample()[0] for _ in range(REF_SAMPLES)]
        self.step_s.append(s)
        self.units.append(s / float(np.median(refs)))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()


def last_error(stderr: str) -> str:
    """The line of a worker's stderr that says why it ended: the last exception line (``Name:
    message``, a traceback's last; Hydra's errors go on with search-path lines), else the last
    line."""
    lines = [ln.strip() for ln in stderr.strip().splitlines() if ln.strip()]
    raised = [ln for ln in lines if re.match(r"[A-Za-z_][\w.]*(Error|Exception)\b", ln)]
    return (raised or lines or ["no output"])[-1]


def revision_tree(repo: Path, rev: str, tmp: Path) -> Path:
    """A detached ``git worktree`` of ``rev`` under ``tmp`` and a folder that imports it as
    ``nvsbench`` (its package folders linked under ``nvsbench/``, as pyproject maps them)."""
    tree = tmp / "tree"
    out = subprocess.run(
        ["git", "worktree", "add", "--detach", str(tree), rev],
        cwd=repo,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        msg = (out.stderr.strip().splitlines() or ["git worktree failed"])[-1]
        raise ValueError(f"--ab {rev!r}: {msg}; give a commit, branch or tag of this repository")
    pkg = tmp / "path" / "nvsbench"
    pkg.mkdir(parents=True)
    for name in ("bench", "methods", "scenes", "configs"):
        (pkg / name).symlink_to(tree / name, target_is_directory=True)
    return tmp / "path"


def ab_verdict(tree, rev) -> dict:
    """Paired rounds → the ratio working tree / REV of the step cost (geometric mean of the
    paired ratios) with its 95 % CI, and the verdict: :data:`SLOWER` (the whole interval above
    1), :data:`FASTER` (below 1) or :data:`CANNOT_TELL` (it holds 1, or fewer than
    ``MIN_PAIRS`` rounds; ``why`` then says which)."""
    lt, lr = np.log(np.asarray(tree, dtype=float)), np.log(np.asarray(rev, dtype=float))
    c = compare(lt, lr)
    if c.n < MIN_PAIRS:
        verdict, why = CANNOT_TELL, f"too few rounds ({c.n} < {MIN_PAIRS})"
    elif c.low > 0:
        verdict, why = SLOWER, ""
    elif c.high < 0:
        verdict, why = FASTER, ""
    else:
        verdict, why = CANNOT_TELL, "the interval holds 1"
    return {
        "ratio": math.exp(c.mean),
        "low": math.exp(c.low),
        "high": math.exp(c.high),
        "n": c.n,
        "verdict": verdict,
        "why": why,
    }


def exit_code(verdicts, failed: int = 0) -> int:
    """``nvs-perf --ab``'s exit status from the cells' verdicts (:func:`ab_verdict`'s
    ``verdict`` strings) and the number of cells that could not be timed: :data:`SLOWER_EXIT`
    when a cell is slower beyond its interval, else 1 when a cell failed, else 0."""
    if any(v == SLOWER for v in verdicts):
        return SLOWER_EXIT
    return 1 if failed else 0


def ab_line(cell: str, wall: dict, units: dict | None, ms: tuple[float, float]) -> str:
    """One cell's line: the wall-seconds ratio with its CI and verdict, both sides' median ms
    per step, and the same ratio in reference units."""
    why = f" ({wall['why']})" if wall["why"] else ""
    ref = ""
    if units is not None:
        ref = f"; ref units {units['ratio']:.3f} [{units['low']:.3f}, {units['high']:.3f}]"
    return (
        f"  {cell:<32} {wall['ratio']:.3f} [{wall['low']:.3f}, {wall['high']:.3f}]  "
        f"{wall['verdict']}{why}  ({ms[0]:.1f} vs {ms[1]:.1f} ms/step, {wall['n']} rounds{ref})"
    )


def ab_environment(pairs: list[str]) -> dict[str, str]:
    """``--ab-env KEY=VALUE`` pairs as the environment REV's side adds to this one (the same code
    under another setting: ``--ab HEAD --ab-env OMP_WAIT_POLICY=ACTIVE``); ValueError naming a
    pair without ``=`` or with an empty key."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--ab-env {pair!r}: give KEY=VALUE, e.g. OMP_WAIT_POLICY=ACTIVE")
        out[key] = value
    return out


def ab_cells(fields: list[str], integrators: list[str], overrides=()) -> list[tuple]:
    """Every field × integrator given, as ``(field, integrator, why not)``: ``why not`` None
    for a cell to time, else the reason the pair cannot run (a capability the field lacks).
    Image rasterisers are timed too (a step is one whole training view)."""
    from nvsbench.bench.config import catalog
    from nvsbench.bench.perf.cells import compose_cell

    out = []
    for f in fields:
        for i in integrators:
            cfg = compose_cell(f, i, overrides)
            out.append((f, i, catalog.pair_mismatch(cfg.field, cfg.integrator)))
    return out


def ensure_scene(scene: str, cache_dir) -> None:
    from hydra import compose, initialize_config_dir

    from nvsbench.configs import CONFIG_DIR
    from nvsbench.scenes.generate import load_scene

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=[f"scene={scene}"])
    load_scene(cfg.scene, cache_dir)


def _time_cell(a, field: str, integ: str, path: Path, threads: int, device, probe):
    """Both sides' rounds of one cell: the working tree's and REV's :class:`Side`; a RuntimeError
    (with the side's last error line) when a worker ends."""
    argv = [str(threads), field, integ, a.scene, str(a.cache_dir), device, str(a.steps), *a.set]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env_rev = dict(env, PYTHONPATH=os.pathsep.join([str(path), env.get("PYTHONPATH", "")]))
    env_rev.update(ab_environment(getattr(a, "ab_env", None) or []))
    sides = [Side("working tree", argv, env), Side(a.ab, argv, env_rev)]
    try:
        for s in sides:
            s.read()  # ready
        for k in range(a.repeats):
            for s in sides if k % 2 == 0 else sides[::-1]:
                s.round(probe)
    finally:
        for s in sides:
            s.close()
    return sides


def run_ab(a, device: str) -> int:
    """Run the A/B for nvs-perf's parsed arguments ``a`` on every field × integrator given;
    prints one line per cell, returns the exit status (:func:`exit_code`)."""
    repo = Path(__file__).resolve().parents[2]
    threads = torch.get_num_threads()
    cells = ab_cells(a.fields.split(","), a.integrators.split(","), a.set)
    probe = cost.ReferenceProbe(device)
    print(
        f"[nvs-perf ab] working tree / {a.ab}, step wall seconds (95% CI over paired rounds) on "
        f"{a.scene}, {threads} threads, {a.repeats} alternating rounds of {a.steps} steps per "
        "cell; > 1: the working tree is slower",
        flush=True,
    )
    verdicts, failed = [], 0
    with tempfile.TemporaryDirectory(prefix="nvs-perf-ab-") as tmp:
        try:
            path = revision_tree(repo, a.ab, Path(tmp))
        except ValueError as e:
            print(f"nvs-perf: error: {e}", file=sys.stderr)
            return 2
        try:
            ensure_scene(a.scene, a.cache_dir)  # generated once here, not by every worker
            for field, integ, why_not in cells:
                name = f"{field} x {integ}"
                if why_not is not None:
                    print(f"  {name:<32} not timed: {why_not}", flush=True)
                    continue
                try:
                    wt, rev = _time_cell(a, field, integ, path, threads, device, probe)
                except RuntimeError as e:
                    failed += 1
                    print(f"  {name:<32} {CANNOT_TELL} (not timed: {e})", flush=True)
                    continue
                wall = ab_verdict(wt.step_s, rev.step_s)
                units = ab_verdict(wt.units, rev.units)
                ms = (1000 * float(np.median(wt.step_s)), 1000 * float(np.median(rev.step_s)))
                verdicts.append(wall["verdict"])
                print(ab_line(name, wall, units, ms), flush=True)
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(Path(tmp) / "tree")],
                cwd=repo,
                capture_output=True,
            )
    slower = sum(v == SLOWER for v in verdicts)
    print(
        f"[nvs-perf ab] {slower} of {len(verdicts)} timed cells slower than {a.ab}"
        + (f", {failed} not timed" if failed else "")
    )
    return exit_code(verdicts, failed)
