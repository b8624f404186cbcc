"""The OpenMP wait policy: set before torch loads, unless the environment sets it, recorded."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = (
    "{pre}import nvsbench.bench.cell.run, os, json; from nvsbench.bench.cell import threads; "
    "from nvsbench.bench.records.results import machine_info; m = machine_info('cpu'); "
    "print(json.dumps([os.environ.get('OMP_WAIT_POLICY'), threads.wait_policy(), "
    "m['omp_wait_policy'], threads.waits_passively()]))"
)


def probe(pre: str = "", **env) -> list:
    clean = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format(pre=pre)],
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_harness_makes_idle_workers_sleep_before_torch_loads():
    env, policy, recorded, passive = probe()
    assert env == "PASSIVE" and recorded == "PASSIVE" and passive
    assert policy == {"omp_wait_policy": "PASSIVE", "wait_policy_source": "nvsbench"}


@pytest.mark.parametrize("value", ["ACTIVE", "passive"])
def test_a_policy_in_the_environment_wins(value):
    env, policy, recorded, passive = probe(OMP_WAIT_POLICY=value)
    assert env == value
    assert policy == {"omp_wait_policy": value.upper(), "wait_policy_source": "environment"}
    assert passive == (value.upper() == "PASSIVE")


def test_torch_loaded_first_is_recorded_as_the_default_policy():
    env, policy, recorded, passive = probe(pre="import torch; ")
    assert env is None and recorded == "default" and not passive
    assert policy["wait_policy_source"] == "torch imported first"
