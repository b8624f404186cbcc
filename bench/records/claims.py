"""Claim files: a cell's folder is claimed atomically before it trains, so two sweeps over one
results folder (a SLURM array resubmitted while the first still runs, two launchers on one
machine) never train the same cell at once or clobber each other's record.

A claim is ``claim.json`` in the cell's folder, created with ``O_CREAT | O_EXCL`` (exactly one
creator wins, also on NFS v3+), holding the claimant's host, pid and start time. A worker that
finds a claim skips the cell, unless the claim is stale: its process is gone (same host) or it
is older than the configured timeout (another host, or a hung job). A stale claim is taken over
with a warning.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

CLAIM_NAME = "claim.json"


@dataclass(frozen=True)
class Claim:
    host: str
    pid: int
    started_at: float  # time.time() when claimed
    token: str  # unique per claim: a worker releases only its own

    def describe(self) -> str:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started_at))
        return f"{self.host} pid {self.pid} since {when}"


def new_claim() -> Claim:
    return Claim(socket.gethostname(), os.getpid(), time.time(), uuid.uuid4().hex)


def read_claim(path: Path) -> Claim | None:
    """The claim in ``path``; None when it is missing or unreadable (being written, or corrupt)."""
    try:
        return Claim(**json.loads(Path(path).read_text()))
    except (OSError, ValueError, TypeError):
        return None


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def stale_reason(claim: Claim | None, mtime: float, timeout_s: float) -> str | None:
    """Why a claim may be taken over, or None while it holds.

    An unreadable claim (its creator is between create and write, or died there) holds until
    the timeout, counted from the file's mtime.
    """
    age = time.time() - (mtime if claim is None else claim.started_at)
    if age > timeout_s:
        return f"older than claim_timeout_s={timeout_s:g} ({age:.0f} s)"
    if claim is not None and claim.host == socket.gethostname() and not pid_alive(claim.pid):
        return f"process {claim.pid} on {claim.host} is gone"
    return None


def _create(path: Path, claim: Claim) -> bool:
    """Create ``path`` holding ``claim``, only if it does not exist (the atomic step)."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        json.dump(asdict(claim), f)
        f.flush()
        os.fsync(f.fileno())
    return True


def acquire(folder: Path, timeout_s: float) -> tuple[Claim | None, Claim | None]:
    """Claim ``folder``. Returns ``(ours, None)`` on success, ``(None, holder)`` when another
    live worker holds it (``holder`` None if its claim is still being written)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / CLAIM_NAME
    ours = new_claim()
    if _create(path, ours):
        return ours, None
    try:
        mtime = path.stat().st_mtime
    except FileNotFoundError:  # released in between: try once more
        return (ours, None) if _create(path, ours) else (None, read_claim(path))
    held = read_claim(path)
    reason = stale_reason(held, mtime, timeout_s)
    if reason is None:
        return None, held
    # Take over: move the stale claim aside (rename is atomic: one taker wins), check that what
    # moved is the claim judged stale and not a fresh one created meanwhile, then create ours.
    aside = folder / f".{CLAIM_NAME}.stale-{ours.token}"
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return None, read_claim(path)
    moved = read_claim(aside)
    if moved != held:  # a fresh claim: put it back and leave the cell to its owner
        try:
            os.link(aside, path)
        finally:
            aside.unlink()
        return None, moved
    aside.unlink()
    if not _create(path, ours):
        return None, read_claim(path)
    who = "an unreadable claim" if held is None else f"the claim of {held.describe()}"
    print(f"[nvs-bench] warning: taking over {who} on {folder.name}: {reason}", file=sys.stderr)
    return ours, None


def release(folder: Path, claim: Claim) -> None:
    """Remove ``claim`` from ``folder`` if it is still ours (never another worker's)."""
    path = Path(folder) / CLAIM_NAME
    if read_claim(path) == claim:
        path.unlink(missing_ok=True)
