"""What a console script's ``--help`` shows first: one sentence, an example, its subcommands.

The Hydra apps (``nvs-bench``, ``nvs-scene``, ``nvs-oned``) write their help as a Hydra help
config each (``configs/hydra/help/``), listing only the config groups the app composes, with
their options through the ``${help_groups:GROUP,...}`` resolver registered here. The argparse
scripts (``nvs-report`` and its subcommands, ``nvs-perf``) take theirs from :data:`FRONT`
through :class:`~nvsbench.bench.config.entry.ArgParser`, which prints it above the usage line
and shows every help text without reStructuredText markup (:func:`plain`).
"""

from __future__ import annotations

import re
import textwrap
from dataclasses import dataclass, field

from omegaconf import OmegaConf

# ``${help_groups:scene,field}``: the groups' options, one group a line (configs/hydra/help/).
RESOLVER = "help_groups"
# Width of a help screen, the group-name column of the groups' listing and its indent.
WIDTH = 100
GROUP_COLUMN = 12
INDENT = "  "


@dataclass(frozen=True)
class Front:
    """The top of one argparse script's help."""

    sentence: str  # what it does, one sentence (the first line of the help)
    examples: tuple[str, ...]  # command lines, each with an optional ``  # comment``
    # synopsis (``NAME ARGS``, or the bare ARGS of the script itself) -> what it does
    subcommands: dict[str, str] = field(default_factory=dict)


# Keyed by the parser's ``prog``. ``nvs-report``'s subcommands are dispatched by the first
# argument (``bench.records.console.SUBCOMMANDS``; a test keeps the two lists equal).
FRONT: dict[str, Front] = {
    "nvs-report": Front(
        "nvs-report turns the result records of a results folder into a markdown report.",
        (
            "nvs-report results/quick -o results/quick/report.md --html   # + report.html",
            "nvs-report compare reports/quick.records.json.gz results/quick",
        ),
        {
            "RESULTS_DIR": "the report: tables, figures, paired verdicts",
            "export RESULTS OUT": "the compact reference records of a results folder",
            "compare REFERENCE RESULTS": "did RESULTS reproduce REFERENCE?",
            "reproduce NAME [OVERRIDES]": "rerun reports/NAME.md's command and compare it",
            "index [--check]": "reports/index.md and .html: every experiment, its verdicts, cost",
        },
    ),
    "nvs-report reproduce": Front(
        "nvs-report reproduce reruns a committed report's command and checks it against "
        "its records.",
        (
            "nvs-report reproduce quick   # the whole main job, then compare",
            "nvs-report reproduce quick field=dvgo integrator=quadrature   # a sample",
        ),
    ),
    "nvs-report index": Front(
        "nvs-report index writes reports/index.md and .html from the configs and reference "
        "records.",
        ("nvs-report index", "nvs-report index --reports reports --check  # exit 1 if stale"),
    ),
    "nvs-report export": Front(
        "nvs-report export writes the compact reference records of a results folder.",
        ("nvs-report export results/quick results/quick.records.json.gz",),
    ),
    "nvs-report compare": Front(
        "nvs-report compare checks whether RESULTS reproduced the REFERENCE records.",
        ("nvs-report compare reports/quick.records.json.gz results/quick",),
    ),
    "nvs-perf": Front(
        "nvs-perf times every field × integrator on this machine and prints speed tables.",
        (
            "nvs-perf --fields nerf,plenoxels --integrators quadrature,ours_trapezoid -o reports",
            "nvs-perf --ab HEAD~1 --fields plenoxels --integrators quadrature  # A/B, 2 commits",
        ),
    ),
}

# reStructuredText the docstrings use: ``literal``, :role:`target` and :role:`~a.b.target`.
_LITERAL = re.compile(r"``(.+?)``")
_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str | None) -> str | None:
    """``text`` without reStructuredText markup: ``x`` -> x, :mod:`a.b` -> a.b."""
    if text is None:
        return None
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", text))


def front_text(prog: str, front: Front) -> str:
    """The help's first block: the sentence, the examples and the subcommands of ``prog``."""
    lines = [front.sentence, "", "Examples:"]
    lines += [INDENT + e for e in front.examples]
    if front.subcommands:
        lines += ["", f"Commands ({prog} SUBCOMMAND --help: its options):"]
        rows = {f"{prog} {n}": what for n, what in front.subcommands.items()}
        width = max(len(n) for n in rows) + 2
        lines += [f"{INDENT}{n:<{width}}{what}" for n, what in rows.items()]
    return "\n".join(lines) + "\n\n"


def groups_listing(*groups: str) -> str:
    """The options of each config group, one group a block (wrapped at :data:`WIDTH`), the
    running app's current choice marked: what ``${help_groups:GROUP,...}`` prints."""
    from hydra.core.hydra_config import HydraConfig

    from nvsbench.bench.config.catalog import group_options

    choices = HydraConfig.get().runtime.choices if HydraConfig.initialized() else {}
    out = []
    for group in groups:
        names = group_options(str(group))
        now = choices.get(group)
        text = ", ".join(names) + (f" (now: {now})" if now else "")
        out.append(
            textwrap.fill(
                text,
                WIDTH,
                initial_indent=f"{INDENT}{group:<{GROUP_COLUMN}}",
                subsequent_indent=INDENT + " " * GROUP_COLUMN,
                break_on_hyphens=False,
            )
        )
    return "\n".join(out)


def register_resolvers() -> None:
    """Register ``${help_groups:GROUP,...}`` (idempotent)."""
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, groups_listing)
