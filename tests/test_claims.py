"""Claim files: one worker per cell; stale claims (dead process, too old) are taken over."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, replace

from nvsbench.bench.records import claims
from nvsbench.bench.records.results import find_records

TIMEOUT_S = 3600.0


def write_claim(folder, claim: claims.Claim) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / claims.CLAIM_NAME).write_text(json.dumps(asdict(claim)))


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_first_claim_wins_and_a_second_is_refused_while_it_lives(tmp_path):
    ours, holder = claims.acquire(tmp_path, TIMEOUT_S)
    assert ours is not None and holder is None
    assert ours.host == socket.gethostname() and ours.pid == os.getpid()
    # the holder (this very process) is alive: a second claim is refused and names the holder
    again, holder = claims.acquire(tmp_path, TIMEOUT_S)
    assert again is None and holder == ours
    claims.release(tmp_path, ours)
    assert not (tmp_path / claims.CLAIM_NAME).exists()
    assert claims.acquire(tmp_path, TIMEOUT_S)[0] is not None


def test_release_never_removes_another_workers_claim(tmp_path):
    ours, _ = claims.acquire(tmp_path, TIMEOUT_S)
    theirs = replace(ours, token="someone-else")
    write_claim(tmp_path, theirs)
    claims.release(tmp_path, ours)
    assert claims.read_claim(tmp_path / claims.CLAIM_NAME) == theirs


def test_claim_of_a_dead_process_on_this_host_is_taken_over_with_a_warning(tmp_path, capsys):
    stale = replace(claims.new_claim(), pid=dead_pid())
    write_claim(tmp_path, stale)
    ours, holder = claims.acquire(tmp_path, TIMEOUT_S)
    assert ours is not None and ours != stale and holder is None
    assert claims.read_claim(tmp_path / claims.CLAIM_NAME) == ours
    err = capsys.readouterr().err
    assert "taking over" in err and f"process {stale.pid}" in err and "gone" in err


def test_claim_on_another_host_holds_until_the_timeout(tmp_path, capsys):
    fresh = replace(claims.new_claim(), host="elsewhere", pid=dead_pid())
    write_claim(tmp_path, fresh)
    # another host's pid cannot be checked: it holds while younger than the timeout ...
    assert claims.acquire(tmp_path, TIMEOUT_S) == (None, fresh)
    # ... and is taken over once older
    old = replace(fresh, started_at=time.time() - 2 * TIMEOUT_S)
    write_claim(tmp_path, old)
    ours, _ = claims.acquire(tmp_path, TIMEOUT_S)
    assert ours is not None
    assert "older than claim_timeout_s=3600" in capsys.readouterr().err


def test_unreadable_claim_holds_until_the_timeout(tmp_path):
    (tmp_path / claims.CLAIM_NAME).write_text("")  # its creator is between create and write
    assert claims.acquire(tmp_path, TIMEOUT_S) == (None, None)
    old = time.time() - 2 * TIMEOUT_S
    os.utime(tmp_path / claims.CLAIM_NAME, (old, old))
    assert claims.acquire(tmp_path, TIMEOUT_S)[0] is not None


def test_many_threads_racing_for_one_claim_exactly_one_wins(tmp_path, monkeypatch):
    """The create is the atomic step: threads released together by a barrier against one claim
    path, round after round; exactly one wins each round. A check-then-create (exists, then an
    open without O_EXCL) lets several win: a short pause after each ``os.stat`` (which
    ``os.path.exists`` and ``Path.exists`` call) and before each ``os.open``, harmless to an
    atomic create, holds that window open so the race shows every round."""
    real_open, real_stat = os.open, os.stat

    def slow_open(*args, **kwargs):
        time.sleep(0.002)
        return real_open(*args, **kwargs)

    def slow_stat(*args, **kwargs):
        try:
            return real_stat(*args, **kwargs)
        finally:
            time.sleep(0.002)

    monkeypatch.setattr(os, "open", slow_open)
    monkeypatch.setattr(os, "stat", slow_stat)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # switch threads often: the race is not left to chance
    try:
        n_threads, n_rounds = 8, 10
        for r in range(n_rounds):
            folder = tmp_path / f"cell{r}"
            barrier = threading.Barrier(n_threads)
            results = [None] * n_threads

            def worker(i, folder=folder, barrier=barrier, results=results):
                barrier.wait()
                results[i] = claims.acquire(folder, TIMEOUT_S)

            threads = [threading.Thread(target=worker, args=(i,)) for i in range(n_threads)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            winners = [ours for ours, _ in results if ours is not None]
            assert len(winners) == 1, f"round {r}: {len(winners)} of {n_threads} threads won"
            assert claims.read_claim(folder / claims.CLAIM_NAME) == winners[0]
            # every loser names the winner, or None while its claim was still being written
            assert all(holder in (None, winners[0]) for ours, holder in results if ours is None)
    finally:
        sys.setswitchinterval(switch)


def test_two_processes_on_one_cell_train_it_once(tmp_path, lego_brick_32):
    """Started together on the same cell: one trains, the other skips it; one record."""
    cmd = [
        sys.executable,
        "-m",
        "nvsbench.bench.cell.run",
        "scene=blender",
        f"scene.path={lego_brick_32.root}",
        "field=plenoxels",
        "integrator=quadrature",
        "budget=smoke",
        "budget.steps=40",  # long enough that the two runs overlap
        "budget.test_views=1",
        "threads=1",
        f"results_dir={tmp_path / 'results'}",
    ]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    trained = [out for out, _ in outs if "PSNR" in out]
    skipped = [out for out, _ in outs if "skip (claimed by" in out]
    assert len(trained) == 1 and len(skipped) == 1, outs
    recs, problems = find_records(tmp_path / "results")
    assert len(recs) == 1 and not problems and recs[0]["status"] == "ok"
    assert not list((tmp_path / "results").rglob("history"))  # nothing was clobbered
    assert not list((tmp_path / "results").rglob(claims.CLAIM_NAME))  # released


def test_a_fresh_claim_made_during_a_take_over_is_put_back(tmp_path, monkeypatch):
    """Two workers judge the same claim stale; the first takes it over, then the second moves
    the first's fresh claim aside: it must see that what it moved is not the stale claim, put
    it back and leave the cell to its owner."""
    stale = replace(claims.new_claim(), pid=dead_pid())
    write_claim(tmp_path, stale)
    fresh = replace(claims.new_claim(), token="the-first-taker")
    real_rename = os.rename

    def rename_after_another_take_over(src, dst):
        write_claim(tmp_path, fresh)  # the other worker's take-over completes just before ours
        monkeypatch.setattr(claims.os, "rename", real_rename)
        return real_rename(src, dst)

    monkeypatch.setattr(claims.os, "rename", rename_after_another_take_over)
    assert claims.acquire(tmp_path, TIMEOUT_S) == (None, fresh)
    assert claims.read_claim(tmp_path / claims.CLAIM_NAME) == fresh
    assert os.listdir(tmp_path) == [claims.CLAIM_NAME]  # nothing left aside


def test_a_claim_released_between_create_and_stat_is_taken(tmp_path, monkeypatch):
    """The holder releases just after our create failed: we try once more and win."""
    holder, _ = claims.acquire(tmp_path, TIMEOUT_S)
    real_create = claims._create
    calls = []

    def create_then_release(path, claim):
        calls.append(claim)
        won = real_create(path, claim)
        if len(calls) == 1:
            claims.release(tmp_path, holder)
        return won

    monkeypatch.setattr(claims, "_create", create_then_release)
    ours, held = claims.acquire(tmp_path, TIMEOUT_S)
    assert ours is not None and ours != holder and held is None and len(calls) == 2
    assert claims.read_claim(tmp_path / claims.CLAIM_NAME) == ours


def test_claim_files_hold_what_they_say(tmp_path):
    ours, _ = claims.acquire(tmp_path, TIMEOUT_S)
    on_disk = json.loads((tmp_path / claims.CLAIM_NAME).read_text())
    assert on_disk == asdict(ours) and len(ours.token) == 32
    assert abs(ours.started_at - time.time()) < 60
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(ours.started_at))
    assert ours.describe() == f"{socket.gethostname()} pid {os.getpid()} since {when}"
    assert claims.pid_alive(os.getpid()) and not claims.pid_alive(dead_pid())
    assert claims.read_claim(tmp_path / "missing.json") is None
    (tmp_path / "bad.json").write_text('{"host": "h"}')  # a key short
    assert claims.read_claim(tmp_path / "bad.json") is None
    # a live claim of this host holds: no reason to take it over
    assert claims.stale_reason(ours, time.time(), TIMEOUT_S) is None
    assert claims.stale_reason(None, time.time() - 10, 5.0).startswith("older than")


def test_a_process_of_another_user_counts_as_alive(monkeypatch):
    def kill(pid, sig):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(claims.os, "kill", kill)
    assert claims.pid_alive(12345) is True


def test_claim_files_are_readable_by_every_worker(tmp_path):
    """Mode 0644 (less the umask): workers of other users on a shared results folder can read
    who holds a cell."""
    claims.acquire(tmp_path, TIMEOUT_S)
    umask = os.umask(0)
    os.umask(umask)
    mode = (tmp_path / claims.CLAIM_NAME).stat().st_mode & 0o777
    assert mode == 0o644 & ~umask
