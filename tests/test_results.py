"""Result records: validated on every read, written atomically, archived never deleted."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import pytest

from nvsbench.bench.records import results as R


def record(status: str = R.STATUS_OK, **extra) -> dict:
    config = {"field": {"name": "nerf"}, "seed": 3, "lr": 0.01}
    rec = {
        "schema_version": R.SCHEMA_VERSION,
        "status": status,
        "cell": "nerf-quadrature-smoke-s3-abc",
        "config": config,
        "config_hash": R.config_hash(config),
        "seed": 3,
    }
    if status == R.STATUS_OK:
        rec |= {"metrics": {"psnr": 20.0}, "timing": {"train_s": 1.0}}
    return rec | extra


def write(path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def test_config_hash_is_the_sha256_of_the_sorted_compact_json():
    config = {"b": [1, 2], "a": {"y": 1.5, "x": None}}
    blob = '{"a":{"x":null,"y":1.5},"b":[1,2]}'  # written out by hand: keys sorted, no spaces
    assert R.config_hash(config) == hashlib.sha256(blob.encode()).hexdigest()
    assert R.config_hash({"a": {"x": None, "y": 1.5}, "b": [1, 2]}) == R.config_hash(config)
    assert R.config_hash({"a": 1}) != R.config_hash({"a": 2})


def test_a_valid_record_reads_back_as_written(tmp_path):
    for rec in (record(), record(R.STATUS_FAILED, error="ValueError: x")):
        path = tmp_path / rec["status"] / R.RECORD_NAME
        R.write_json_atomic(path, rec)
        assert R.read_record(path) == rec
    assert R.REQUIRED_KEYS == ("cell", "config", "config_hash", "schema_version", "seed", "status")


@pytest.mark.parametrize(
    "text, reason",
    [
        ('{"schema_version": 1, "sta', "not valid JSON"),  # truncated
        (b"\xff\xfe{}", "not valid JSON"),  # not text
        ("[1, 2]", "top level is not an object"),
    ],
)
def test_a_corrupt_file_is_invalid_never_a_result(tmp_path, text, reason):
    path = tmp_path / R.RECORD_NAME
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(R.InvalidRecord, match=reason):
        R.read_record(path)


def test_missing_keys_wrong_version_status_or_hash_are_invalid(tmp_path):
    path = tmp_path / R.RECORD_NAME
    cases = [
        ({k: v for k, v in record().items() if k != "seed"}, r"missing keys \['seed'\]"),
        ({k: v for k, v in record().items() if k != "timing"}, r"missing keys \['timing'\]"),
        (record(schema_version=R.SCHEMA_VERSION + 1), "schema_version 2 != 1"),
        (record(status="running"), "unknown status 'running'"),
        (record(config_hash="0" * 64), "config_hash does not match"),
    ]
    for rec, reason in cases:
        write(path, rec)
        with pytest.raises(R.InvalidRecord, match=reason):
            R.read_record(path)
    # a failed cell needs no metrics or timing
    write(path, record(R.STATUS_FAILED))
    assert R.read_record(path)["status"] == R.STATUS_FAILED
    with pytest.raises(FileNotFoundError):
        R.read_record(tmp_path / "absent.json")


def test_write_is_atomic_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "cell" / R.RECORD_NAME
    R.write_json_atomic(path, record())
    R.write_json_atomic(path, record(seed=4))  # a rewrite replaces the whole file
    assert json.loads(path.read_text())["seed"] == 4
    assert os.listdir(path.parent) == [R.RECORD_NAME]
    # a write that fails half-way (a key json cannot encode) leaves the old record whole
    with pytest.raises(TypeError):
        R.write_json_atomic(path, {"seed": 5, 1j: 0})
    assert json.loads(path.read_text())["seed"] == 4
    assert os.listdir(path.parent) == [R.RECORD_NAME]


def test_archive_moves_the_record_into_history(tmp_path):
    path = tmp_path / "cell" / R.RECORD_NAME
    assert R.archive_record(path) is None  # nothing to archive
    R.write_json_atomic(path, record())
    dest = R.archive_record(path)
    assert not path.exists() and dest.parent == path.parent / "history"
    assert dest.name.startswith("result-") and dest.name.endswith(f"-{os.getpid()}.json")
    assert R.read_record(dest) == record()


def test_find_records_skips_history_and_names_the_invalid(tmp_path):
    R.write_json_atomic(tmp_path / "a" / R.RECORD_NAME, record(seed=1))
    R.write_json_atomic(tmp_path / "b" / R.RECORD_NAME, record(seed=2))
    R.write_json_atomic(tmp_path / "a" / "history" / R.RECORD_NAME, record(seed=9))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / R.RECORD_NAME).write_text("{")
    recs, problems = R.find_records(tmp_path)
    assert [r["seed"] for r in recs] == [1, 2]
    assert [r["_dir"] for r in recs] == [str(tmp_path / "a"), str(tmp_path / "b")]
    assert len(problems) == 1 and "c" in problems[0] and "not valid JSON" in problems[0]


def test_files_digest_is_order_free_and_none_without_files():
    files = {"b.png": "22", "a.png": "11"}
    text = '[["a.png","11"],["b.png","22"]]'
    assert R.files_digest({"files": files}) == hashlib.sha256(text.encode()).hexdigest()
    assert R.files_digest(None) is None and R.files_digest({"files": {}}) is None


def test_a_second_archive_goes_beside_the_first(tmp_path, monkeypatch):
    path = tmp_path / "cell" / R.RECORD_NAME
    stamps = iter(["20260101T000000", "20260101T000001"])
    monkeypatch.setattr(R.time, "strftime", lambda fmt: next(stamps))
    for seed in (1, 2):
        R.write_json_atomic(path, record(seed=seed))
        R.archive_record(path)
    kept = sorted((path.parent / "history").iterdir())
    assert [R.read_record(p)["seed"] for p in kept] == [1, 2]


def test_git_info_outside_a_repository_is_unknown(tmp_path):
    assert R.git_info(tmp_path) == {"commit": None, "dirty": None}


def _git(cwd, *args):
    subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
        cwd=cwd, check=True, capture_output=True,
    )  # fmt: skip


def test_git_info_names_the_commit_and_only_code_changes_make_it_dirty(tmp_path):
    _git(tmp_path, "init", "-q")
    assert R.git_info(tmp_path) == {"commit": None, "dirty": None}  # no commit yet
    (tmp_path / "bench").mkdir()
    (tmp_path / "bench" / "x.py").write_text("a = 1\n")
    (tmp_path / "notes.md").write_text("notes\n")
    _git(tmp_path, "add", "-A")
    _git(tmp_path, "commit", "-qm", "first")
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True
    ).stdout.strip()
    assert R.git_info(tmp_path) == {"commit": head, "dirty": False}
    (tmp_path / "notes.md").write_text("changed\n")  # not code
    (tmp_path / "bench" / "new.py").write_text("")  # untracked
    assert R.git_info(tmp_path)["dirty"] is False
    (tmp_path / "bench" / "x.py").write_text("a = 2\n")
    assert R.git_info(tmp_path) == {"commit": head, "dirty": True}


def test_package_versions_are_the_installed_ones():
    import numpy

    v = R.package_versions()
    assert v["numpy"] == numpy.__version__
    assert v["python"] == sys.version.split()[0]
    assert set(v) == {"python", *R.PACKAGES}
