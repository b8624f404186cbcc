"""The cost model under load: one cell run alone, beside a CPU-bound process on one core, and
beside one on each core, at 1 and 2 torch threads, with OpenMP's default wait policy (workers
spin at barriers) and with PASSIVE (they sleep, nvs-bench's default).

Each run is a fresh ``nvs-bench`` cell (same seed, same dataset) whose record gives wall and CPU
seconds, reference units and idle seconds; the table puts each beside the same policy and
thread count alone, so the ratios say whether a neighbour moves the cost figures (they should
not) while it moves wall time (it must). The burners are ``python -c 'while True: pass'``
processes, started before the cell and killed after it.

    python scripts/load_bench.py [--cell field=dvgo integrator=quadrature] [--out DIR]

Run it on an otherwise idle machine: "alone" is only alone there. It takes about
``9 × (one cell)`` (the quick dvgo cell: ~20 s idle at 2 threads, so ~5 min).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

# (label, burners) and (threads, policy) in the order they run; 1 thread has no idle workers,
# so its policy does not matter and it runs once, with the default.
LOADS = (("alone", 0), ("burner on 1 core", 1), ("burner on each core", 2))
RUNS = ((1, "PASSIVE"), (2, "default"), (2, "PASSIVE"))
BURN = "while True: pass"


def nvs_bench() -> str:
    """The nvs-bench beside this interpreter (a virtual environment's bin/)."""
    here = Path(sys.executable).parent / "nvs-bench"
    return str(here) if here.exists() else "nvs-bench"


def run_cell(cell: list[str], threads: int, policy: str, burners: int, root: Path) -> dict:
    """One cell in a fresh results folder under ``burners`` busy processes; its record."""
    results = root / f"t{threads}_{policy}_{burners}"
    env = dict(os.environ)
    # an empty value leaves libgomp at its default (spin, then sleep); it warns once
    env["OMP_WAIT_POLICY"] = "" if policy == "default" else policy
    burn = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(burners)]
    try:
        proc = subprocess.run(
            [
                nvs_bench(),
                *cell,
                f"threads={threads}",
                f"results_dir={results}",
                f"cache_dir={root / 'cache'}",
                "progress=false",
            ],
            env=env,
            capture_output=True,
            text=True,
        )
    finally:
        for p in burn:
            p.kill()
            p.wait()
    if proc.returncode != 0:
        sys.exit(f"load_bench: the cell failed:\n{proc.stderr[-2000:]}")
    (path,) = results.rglob("result.json")
    return json.loads(path.read_text())


def row(label: str, threads: int, policy: str, rec: dict, alone: dict) -> str:
    t, c = rec["timing"], rec["cost"]
    figures = (t["train_s"], t["cpu_s"], c["ref_units"], c["idle_s"])
    base = (alone["timing"]["train_s"], alone["timing"]["cpu_s"])
    base += (alone["cost"]["ref_units"], alone["cost"]["idle_s"])
    cells = [f"{v:,.1f} (×{v / b:.2f})" for v, b in zip(figures, base, strict=True)]
    psnr = rec["metrics"]["psnr"]
    return (
        f"| {threads} | {policy} | {label} | "
        + " | ".join(cells)
        + f" | {c['clock']} | {psnr:.4f} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="One cell alone and beside CPU-bound processes, at 1 and 2 threads, with "
        "the default and the PASSIVE OpenMP wait policy: wall s, CPU s, reference units, idle s. "
        "Example: python scripts/load_bench.py --cell field=dvgo integrator=quadrature",
    )
    ap.add_argument(
        "--cell",
        nargs="+",
        default=["field=dvgo", "integrator=quadrature", "scene=lego_truck", "budget=quick"],
        help="nvs-bench overrides naming the cell (default: dvgo x quadrature, quick budget)",
    )
    ap.add_argument("--out", type=Path, default=None, help="keep the runs' folders here")
    a = ap.parse_args(argv)
    root = a.out or Path(tempfile.mkdtemp(prefix="load_bench_"))
    root.mkdir(parents=True, exist_ok=True)
    lines = [
        "| threads | wait policy | load | wall s | CPU s | ref units | idle s | clock | PSNR |",
        "|--:|:--|:--|--:|--:|--:|--:|:--|--:|",
    ]
    try:
        for threads, policy in RUNS:
            recs = [run_cell(a.cell, threads, policy, n, root) for _, n in LOADS]
            for (label, _), rec in zip(LOADS, recs, strict=True):
                lines.append(row(label, threads, policy, rec, recs[0]))
                print(lines[-1], flush=True)
    finally:
        if a.out is None:
            shutil.rmtree(root, ignore_errors=True)
    print("\n".join(["", f"cell: {' '.join(a.cell)}; (×r): over the same row alone", *lines]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
