"""``nvs-perf --ab REV``: the working tree's training step against a git revision's, paired.

Both sides run as worker processes started together, each with its own code (the revision in a
temporary ``git worktree``, imported ahead of the installed package), the same cell, scene,
seed and thread count. The parent alternates them round by round (A then B, then B then A, ...)
and times the reference workload (bench.stats.cost) right before and after each side's round, so
each round gives each side's step in reference units under the load of that moment; the verdict
pairs the rounds: ratio B / A of the step cost, with a 95 % bootstrap CI
(``verdicts.compare`` on the logs).
"""

from __future__ import annotations

import json
import math
import os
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
dataset = load_scene(cfg.scene, cache)
tr = dataset.split("train")
rays = rays_from_images(tr.images, tr.poses, tr.focal, dataset.aabb)
rays = rays.index((rays.far > rays.near).nonzero()[:, 0]).to(device)
cell = perf.prepare_cell(field, integ, dataset, rays, device=device, overrides=overrides)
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
            err = self.proc.stderr.read().strip().splitlines()
            raise RuntimeError(f"{self.name}: worker ended: {err[-1] if err else 'no output'}")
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


def ab_verdict(a_units, b_units) -> dict:
    """Paired rounds → ratio B / A of the step cost (geometric mean) with its 95 % CI and a
    verdict: A faster / slower / no significant difference; too few below ``MIN_PAIRS``."""
    la, lb = np.log(np.asarray(a_units)), np.log(np.asarray(b_units))
    c = compare(lb, la)
    if c.n < MIN_PAIRS:
        verdict = f"too few rounds ({c.n} < {MIN_PAIRS})"
    else:
        verdict = {"better": "faster", "worse": "slower"}.get(c.verdict, c.verdict)
    return {
        "ratio": math.exp(c.mean),
        "low": math.exp(c.low),
        "high": math.exp(c.high),
        "n": c.n,
        "verdict": verdict,
    }


def ensure_scene(scene: str, cache_dir) -> None:
    from hydra import compose, initialize_config_dir

    from nvsbench.configs import CONFIG_DIR
    from nvsbench.scenes.generate import load_scene

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("bench", overrides=[f"scene={scene}"])
    load_scene(cfg.scene, cache_dir)


def run_ab(a, device: str) -> int:
    """Run the A/B for nvs-perf's parsed arguments ``a``; prints the result, returns 0."""
    repo = Path(__file__).resolve().parents[2]
    field, integ = a.fields.split(",")[0], a.integrators.split(",")[0]
    threads = torch.get_num_threads()
    argv = [str(threads), field, integ, a.scene, str(a.cache_dir), device, str(a.steps), *a.set]
    probe = cost.ReferenceProbe(device)
    with tempfile.TemporaryDirectory(prefix="nvs-perf-ab-") as tmp:
        try:
            path = revision_tree(repo, a.ab, Path(tmp))
        except ValueError as e:
            print(f"nvs-perf: error: {e}", file=sys.stderr)
            return 2
        try:
            ensure_scene(a.scene, a.cache_dir)  # generated once here, not by both workers
            env = dict(os.environ, OMP_NUM_THREADS=str(threads))
            env_rev = dict(env, PYTHONPATH=os.pathsep.join([str(path), env.get("PYTHONPATH", "")]))
            sides = [Side("working tree", argv, env), Side(a.ab, argv, env_rev)]
            try:
                for s in sides:
                    s.read()  # ready
                for k in range(a.repeats):
                    for s in sides if k % 2 == 0 else sides[::-1]:
                        s.round(probe)
            except RuntimeError as e:
                print(f"nvs-perf: error: {e}", file=sys.stderr)
                return 1
            finally:
                for s in sides:
                    s.close()
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(Path(tmp) / "tree")],
                cwd=repo,
                capture_output=True,
            )
    wt, rev = sides
    v = ab_verdict(wt.units, rev.units)
    w = ab_verdict(wt.step_s, rev.step_s)  # the same rounds paired on wall seconds alone
    print(
        f"[nvs-perf ab] {field} x {integ} on {a.scene}, {threads} threads, {a.repeats} "
        f"alternating rounds of {a.steps} steps\n"
        f"  working tree: {1000 * float(np.median(wt.step_s)):.1f} ms/step, "
        f"{np.mean(wt.units):.2f} ref units/step\n"
        f"  {a.ab}: {1000 * float(np.median(rev.step_s)):.1f} ms/step, "
        f"{np.mean(rev.units):.2f} ref units/step\n"
        f"  {a.ab} / working tree = {v['ratio']:.3f} [{v['low']:.3f}, {v['high']:.3f}] "
        f"(95% CI, {v['n']} paired rounds); working tree: {v['verdict']}\n"
        f"  on wall seconds alone (same rounds): {w['ratio']:.3f} [{w['low']:.3f}, "
        f"{w['high']:.3f}]; working tree: {w['verdict']}"
    )
    return 0
