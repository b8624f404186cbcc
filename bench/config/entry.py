"""Console-script entry: a misused command line is refused in one line, before any work starts.

:func:`hydra_preflight` runs before a Hydra app (``nvs-bench``, ``nvs-scene``, ``nvs-oned``)
hands over to ``hydra.main``: it parses the overrides, composes the config as Hydra will, checks
it with the app's schema (``nvsbench.bench.config.schema``) and, on any misuse, prints one line
naming the override or key, its value and the fix, and exits 2. Hydra's own errors (a malformed
override, an unknown option or key, a failing interpolation) are turned into such lines too,
instead of Hydra's multi-line message and its "Set the environment variable HYDRA_FULL_ERROR=1"
hint.

In a multirun (``-m``) with Hydra's basic sweeper the sweep is checked before its first cell:
the first cell (every swept key at its first value) and, for each swept key, each of its other
values with the remaining keys at their first values. So a value that is wrong on its own, or a
sweep whose every cell is wrong, is refused before a dataset is generated; a cell that is wrong
only in combination is refused by the job itself (``nvs-bench`` records it as a failed cell and
the sweep goes on), still before its dataset.

:class:`ArgParser` is ``argparse``'s parser with a one-line error and the help layout of
``nvsbench.bench.config.help`` (``nvs-report``, ``nvs-perf``).
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from omegaconf import DictConfig, OmegaConf

from nvsbench.bench.config.help import FRONT, front_text, plain
from nvsbench.bench.config.help import register_resolvers as register_help_resolvers
from nvsbench.bench.config.schema import ConfigError, first_line, show
from nvsbench.configs import CONFIG_DIR

BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
# Hydra flags after which the app does not run a job (help, printing the config, completion).
NO_JOB_FLAGS = ("help", "hydra_help", "version", "cfg", "info", "shell_completion")
# The flags an app with a ``verbose`` key reads as ``verbose=true`` (nvs-bench).
VERBOSE_FLAGS = ("-v", "--verbose")
LOG_LEVEL_RESOLVER = "log_level"
# A check: the composed config of one job -> None, or ConfigError. ``here``: the job runs on
# this machine (not through a remote launcher).
Check = Callable[..., None]


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    """Print ``prog: message`` (one line) on stderr and exit with ``code``."""
    print(f"{prog}: {first_line(message)}", file=sys.stderr, flush=True)
    sys.exit(code)


class ArgParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (no usage block), exit status 2,
    and whose help opens with the script's sentence, examples and subcommands
    (``nvsbench.bench.config.help.FRONT``, by ``prog``) above the usage line, with no
    reStructuredText markup in any text."""

    def __init__(self, *args, **kwargs):
        kwargs["description"] = plain(kwargs.get("description"))
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        if "help" in kwargs:
            kwargs["help"] = plain(kwargs["help"])
        return super().add_argument(*args, **kwargs)

    def format_help(self) -> str:
        front = FRONT.get(self.prog)
        if front is None:
            return super().format_help()
        description, self.description = self.description, None
        try:
            return front_text(self.prog, front) + super().format_help()
        finally:
            self.description = description

    def error(self, message: str) -> NoReturn:
        fail(self.prog, f"error: {message} (see {self.prog} --help)")


def hydra_preflight(prog: str, config_name: str, check: Check, argv: Sequence[str] | None = None):
    """Check the Hydra command line ``argv`` (default ``sys.argv[1:]``) of the app whose primary
    config is ``config_name``; exit 2 with one line on a misuse. Returns nothing when the
    command line is fine (or asks Hydra for help, a config printout or completion)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    register_help_resolvers()  # the app's --help lists its groups (configs/hydra/help/)
    from hydra._internal.utils import get_args_parser

    parser = get_args_parser()
    parser.prog = prog

    def parse_error(message: str) -> NoReturn:
        fail(prog, f"error: {message} (see {prog} --help)")

    parser.error = parse_error  # type: ignore[method-assign]
    args = parser.parse_args(argv)
    if any(getattr(args, flag, None) for flag in NO_JOB_FLAGS) or args.experimental_rerun:
        return
    if args.config_path or args.config_dir:
        return  # another config tree: Hydra reports on it
    try:
        _preflight(args.config_name or config_name, list(args.overrides), args.multirun, check)
    except ConfigError as e:
        fail(prog, f"config error: {e}")
    except Exception as e:  # Hydra's and OmegaConf's errors, in one line
        fail(prog, hydra_message(e, list(args.overrides), args.config_name or config_name))


def _preflight(config_name: str, overrides: list[str], multirun: bool, check: Check) -> None:
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.types import RunMode

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        hydra = GlobalHydra.instance().hydra
        parser = OverridesParser.create(config_loader=hydra.config_loader)
        parser.parse_overrides(overrides)
        mode = RunMode.MULTIRUN if multirun else RunMode.RUN
        cfg = hydra.compose_config(config_name, overrides, run_mode=mode)
        if not multirun:
            check(cfg, here=True)
            return
        target = str(OmegaConf.select(cfg, "hydra.launcher._target_", default=""))
        here = "submitit" not in target or target.endswith("LocalLauncher")
        cells = sweep_cells(cfg, overrides, parser)
        if not cells:
            check(cfg, here=here)
        for cell in cells:
            job = hydra.config_loader.load_sweep_config(cfg, cell)
            try:
                check(job, here=here)
            except ConfigError as e:
                swept = " ".join(o for o in cell if o not in overrides)
                where = f" [cell {swept}]" if swept else ""
                raise ConfigError(e.key, e.value, e.allowed + where) from None


def sweep_cells(cfg: DictConfig, overrides: list[str], parser) -> list[list[str]]:
    """The cells of a basic-sweeper multirun that the preflight composes: the first cell, then
    each other value of each swept key with the rest at their first values (see the module
    docstring). Empty for another sweeper."""
    if OmegaConf.select(cfg, "hydra.sweeper._target_") != BASIC_SWEEPER:
        return []
    params = OmegaConf.select(cfg, "hydra.sweeper.params") or {}
    args = [f"{k}={v}" for k, v in params.items()] + list(overrides)
    axes: dict[str, list[str]] = {}
    for o in parser.parse_overrides(args):  # as BasicSweeper.split_arguments
        key = o.get_key_element()
        if o.is_sweep_override():
            if not o.is_discrete_sweep():
                raise ConfigError(
                    key,
                    o.get_value_element_as_str(),
                    "the basic sweeper takes lists, range() or choice() only",
                )
            axes[key] = [f"{key}={v}" for v in o.sweep_string_iterator()]
        else:
            axes[key] = [f"{key}={o.get_value_element_as_str()}"]
    axes = {k: v for k, v in axes.items() if v}
    first = [v[0] for v in axes.values()]
    cells = [first]
    for i, values in enumerate(axes.values()):
        for value in values[1:]:
            cells.append(first[:i] + [value] + first[i + 1 :])
    return cells


def _override_value(overrides: list[str], key: str) -> str | None:
    for o in overrides:
        k, sep, v = o.lstrip("+~").partition("=")
        if sep and k == key:
            return v
    return None


def hydra_message(e: Exception, overrides: list[str], config_name: str) -> str:
    """One line for an error Hydra or OmegaConf raised while composing: the override, the value
    and the fix."""
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import OmegaConfBaseException

    msg = str(e)
    if isinstance(e, OverrideParseException):
        lines = msg.splitlines()
        reason = lines[1].strip() if len(lines) > 1 else "malformed"
        reason = reason.split(" expecting ")[0]
        return (
            f"config error: override {e.override!r}: cannot be parsed ({reason}); write "
            "key=value (+key=value adds a key, -m key=a,b sweeps)"
        )
    if isinstance(e, MissingConfigException) and e.options is not None and e.missing_cfg_file:
        group, _, name = str(e.missing_cfg_file).rpartition("/")
        return (
            f"config error: {group}={name}: no such option; choose one of "
            + ", ".join(e.options)
            + f" (configs/{group}/)"
        )
    if msg.startswith("Could not override '"):
        key = msg.split("'")[1]
        value = _override_value(overrides, key)
        hint = _close_keys(key, [o for o in overrides if not o.startswith(key + "=")], config_name)
        return (
            f"config error: {key}={value}: no such key{hint}; to add a new key write +{key}={value}"
        )
    if msg.startswith("Could not append to config. An item is already at '"):
        key = msg.split("'")[1]
        value = _override_value(overrides, key)
        return f"config error: +{key}={value}: {key} already exists; drop the +: {key}={value}"
    if msg.startswith("Ambiguous value for argument '"):
        arg = msg.split("'")[1]
        key, _, value = arg.partition("=")
        return (
            f"config error: {arg}: a sweep of {key}; add -m to run one cell per value "
            f"(or {key}=[{value}] for a list)"
        )
    if msg.startswith("Could not delete from config."):
        key = msg.split("'")[1] if "'" in msg else "?"
        return f"config error: ~{key}: no such key to delete"
    if isinstance(e, OmegaConfBaseException):
        key = getattr(e, "full_key", None) or "config"
        return f"config error: {key}: {first_line(getattr(e, 'msg', None) or msg)}"
    cause = f" ({first_line(e.__cause__)})" if e.__cause__ is not None else ""
    return f"config error: {first_line(msg)}{cause}"


def _close_keys(key: str, overrides: list[str], config_name: str) -> str:
    """``"; did you mean K?"`` (or the keys at that level) for an unknown key ``key``."""
    from hydra import compose, initialize_config_dir

    parent, _, leaf = key.rpartition(".")
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=overrides)
        node = OmegaConf.select(cfg, parent) if parent else cfg
        keys = [str(k) for k in node.keys()] if isinstance(node, DictConfig) else []
    except Exception:  # the rest of the command line is wrong too: no suggestion
        return ""
    close = difflib.get_close_matches(leaf, keys, n=1)
    if close:
        return f" (did you mean {(parent + '.') if parent else ''}{close[0]}?)"
    return f" (keys of {parent or 'the top level'}: {', '.join(keys)})" if keys else ""


def log_level(verbose) -> str:
    """The logging level of a Hydra app's console and log file: ``INFO`` when ``verbose``
    (Hydra's launch lines, third-party INFO lines), else ``WARNING`` (the
    ``${log_level:${verbose}}`` resolver of ``configs/hydra/*_logging/bench.yaml``)."""
    return "INFO" if verbose is True else "WARNING"


def register_resolvers() -> None:
    """Register ``${log_level:VERBOSE}`` (idempotent)."""
    if not OmegaConf.has_resolver(LOG_LEVEL_RESOLVER):
        OmegaConf.register_new_resolver(LOG_LEVEL_RESOLVER, log_level)


def verbose_flag(argv: Sequence[str]) -> list[str]:
    """``argv`` with the flag ``-v`` (or ``--verbose``) written as the override
    ``verbose=true``."""
    return ["verbose=true" if a in VERBOSE_FLAGS else a for a in argv]


def refuse(prog: str, error: ConfigError) -> int:
    """Print a checked argument's error in one line; the exit status to return (2)."""
    print(f"{prog}: error: {error}", file=sys.stderr, flush=True)
    return 2


__all__ = ["ArgParser", "ConfigError", "fail", "hydra_preflight", "refuse", "show"]
