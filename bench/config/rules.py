"""The building blocks of the config schema (``bench/config/schema.py``): one-line
:class:`ConfigError`, a key's :class:`Rule` and its builders (integer, number, choice, ...),
checking a node's keys by a schema, writable output folders and files, and the device.

A misuse raises :class:`ConfigError`, whose text is one line: the key, the value and what is
allowed, e.g. ``threads=0: must be an integer >= 1 or null (cores / n_jobs)``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from nvsbench.configs import CONFIG_DIR

DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")
SEED_MAX = 2**32 - 1  # numpy's np.random.seed range
MISSING_VALUE = "???"


class ConfigError(ValueError):
    """A misused config value: ``key=value: what is allowed`` (one line)."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key}={show(value)}: {allowed}")


def show(value: Any) -> str:
    """A value as it would be written on the command line (null, true, [1, 2], ???)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, ListConfig)):
        return "[" + ",".join(show(v) for v in value) + "]"
    if isinstance(value, (dict, DictConfig)):
        return "{" + ",".join(f"{k}:{show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, str) and value == "":
        return "''"
    return str(value)


def options(group: str) -> list[str]:
    """The config options of a group folder (``configs/<group>/*.yaml``)."""
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


# ---------------------------------------------------------------------------------------------
# Rules


@dataclass(frozen=True)
class Rule:
    """One key's rule: ``test(value)`` is true for an allowed value, ``allowed`` says which
    values those are; ``required=False`` lets the key be absent."""

    allowed: str
    test: Callable[[Any], bool]
    required: bool = True

    def check(self, key: str, value: Any) -> None:
        if not self.test(value):
            raise ConfigError(key, value, self.allowed)


def is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def is_list(v) -> bool:
    return isinstance(v, (list, tuple, ListConfig))


def _note(text: str, note: str) -> str:
    return f"{text} ({note})" if note else text


def integer(lo=None, hi=None, *, null=False, required=True, note="") -> Rule:
    words = "an integer"
    if lo is not None and hi is not None:
        words += f" in [{lo}, {hi}]"
    elif lo is not None:
        words += f" >= {lo}"
    if null:
        words += " or null"

    def test(v):
        if v is None:
            return null
        return is_int(v) and (lo is None or v >= lo) and (hi is None or v <= hi)

    return Rule(_note("must be " + words, note), test, required)


def number(*, gt=None, ge=None, lt=None, le=None, null=False, required=True, note="") -> Rule:
    bounds = [f"> {gt}" if gt is not None else "", f">= {ge}" if ge is not None else ""]
    bounds += [f"< {lt}" if lt is not None else "", f"<= {le}" if le is not None else ""]
    words = "a number " + " and ".join(b for b in bounds if b)
    if null:
        words += " or null"

    def test(v):
        if v is None:
            return null
        if not is_num(v):
            return False
        return (
            (gt is None or v > gt)
            and (ge is None or v >= ge)
            and (lt is None or v < lt)
            and (le is None or v <= le)
        )

    return Rule(_note("must be " + words.strip(), note), test, required)


def boolean(*, required=True, note="") -> Rule:
    return Rule(_note("must be true or false", note), lambda v: isinstance(v, bool), required)


def text(*, null=False, required=True, note="") -> Rule:
    words = "a non-empty string" + (" or null" if null else "")

    def test(v):
        return (v is None and null) or (isinstance(v, str) and v.strip() != "")

    return Rule(_note("must be " + words, note), test, required)


def choice(*values, required=True, note="") -> Rule:
    return Rule(
        _note("choose one of " + ", ".join(map(show, values)), note),
        lambda v: any(v == c and type(v) is type(c) for c in values),
        required,
    )


def int_list(lo=None, *, nonempty=True, required=True, note="") -> Rule:
    each = integer(lo)

    def test(v):
        return is_list(v) and (len(v) > 0 or not nonempty) and all(each.test(x) for x in v)

    words = "a list of integers" + (f" >= {lo}" if lo is not None else "")
    return Rule(
        _note("must be " + ("a non-empty " + words[2:] if nonempty else words), note),
        test,
        required,
    )


def num_list(*, ge=None, le=None, nonempty=True, required=True, note="") -> Rule:
    each = number(ge=ge, le=le)

    def test(v):
        return is_list(v) and (len(v) > 0 or not nonempty) and all(each.test(x) for x in v)

    bounds = " and ".join(
        b for b in (f">= {ge}" if ge is not None else "", f"<= {le}" if le is not None else "") if b
    )
    words = "a list of numbers" + (f" {bounds}" if bounds else "")
    return Rule(_note("must be " + words, note), test, required)


def mapping(*, required=True, null=False, note="") -> Rule:
    return Rule(
        _note("must be a mapping {key: value}" + (" or null" if null else ""), note),
        lambda v: isinstance(v, (Mapping, DictConfig)) or (v is None and null),
        required,
    )


def device_rule(note="") -> Rule:
    return Rule(
        _note("choose auto, cpu, cuda or cuda:N", note),
        lambda v: isinstance(v, str) and DEVICE_PATTERN.fullmatch(v) is not None,
    )


# ---------------------------------------------------------------------------------------------
# Walking a config node


def node_items(node) -> Iterable[tuple[str, Any]]:
    """(key, value) of a config node, unresolved interpolations resolved on access; a mandatory
    ``???`` value comes back as :data:`MISSING_VALUE`."""
    if isinstance(node, DictConfig):
        for k in node.keys():
            if OmegaConf.is_missing(node, k):
                yield str(k), MISSING_VALUE
            else:
                yield str(k), node[k]
    else:
        yield from ((str(k), v) for k, v in node.items())


def check_keys(node, schema: Mapping[str, Rule], prefix: str = "", *, extra: bool = False) -> dict:
    """Check ``node``'s keys by ``schema``: each present key by its rule, a required key that is
    absent or ``???`` as missing, an unknown key (unless ``extra``) with the allowed ones named.
    Returns the node's values as a plain dict."""
    values = dict(node_items(node))
    where = f"{prefix}." if prefix else ""
    for key, rule in schema.items():
        if key not in values or values[key] == MISSING_VALUE:
            if rule.required:
                raise ConfigError(
                    where + key,
                    values.get(key, MISSING_VALUE),
                    "required: " + rule.allowed.removeprefix("must be "),
                )
            continue
        rule.check(where + key, values[key])
    if not extra:
        for key, value in values.items():
            if key not in schema:
                raise ConfigError(
                    where + key,
                    value,
                    f"unknown key; allowed in {prefix or 'the top level'}: " + ", ".join(schema),
                )
    return values


# ---------------------------------------------------------------------------------------------
# Output paths


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def writable_dir(key: str, value) -> Path:
    """A folder that exists and is writable, or can be created (its first existing ancestor is
    a writable folder)."""
    path = Path(os.path.expanduser(str(value)))
    if path.exists():
        if not path.is_dir():
            raise ConfigError(key, value, "exists and is not a folder; give a folder path")
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(key, value, "folder is not writable; choose a writable folder")
        return path
    anc = _first_existing(path.absolute().parent)
    if not anc.is_dir():
        raise ConfigError(key, value, f"cannot be created: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(key, value, f"cannot be created: {anc} is not writable")
    return path


def writable_file(key: str, value) -> Path:
    """A file path that can be written: not a folder, and its folder writable or creatable."""
    path = Path(os.path.expanduser(str(value)))
    if path.is_dir():
        raise ConfigError(key, value, "is a folder; give a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(key, value, "file is not writable")
    parent = path.absolute().parent
    anc = _first_existing(parent)
    if not anc.is_dir():
        raise ConfigError(key, value, f"cannot be written: {anc} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(key, value, f"cannot be written: {anc} is not writable")
    return path


def check_device(value, key: str = "device", *, here: bool = True) -> None:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N``; with ``here``, CUDA must be on this machine."""
    device_rule().check(key, value)
    if here and value.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(key, value, "CUDA is not available here; use device=cpu or auto")
        index = int(value.split(":")[1]) if ":" in value else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(key, value, f"this machine has {torch.cuda.device_count()} GPU(s)")
