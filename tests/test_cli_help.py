"""Every console script's ``--help``: one sentence, an example, its subcommands and groups, every
option documented, no markup, and no config dump."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from nvsbench.bench.config.help import FRONT, plain

# The Hydra apps, run as their console scripts run them.
HYDRA_APPS = {
    "nvs-bench": "nvsbench.bench.cell.run",
    "nvs-scene": "nvsbench.scenes.cli",
    "nvs-oned": "nvsbench.bench.oned.cli",
}
MARKUP = re.compile(r"``|:[a-z]+:`")


def hydra_help(script: str, *args: str) -> str:
    code = f"from {HYDRA_APPS[script]} import main; main()"
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not proc.stderr, proc.stderr[-2000:]
    return proc.stdout


def argparse_help(capsys, main, *args: str) -> str:
    with pytest.raises(SystemExit) as e:
        main([*args, "--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def assert_helpful(text: str, script: str) -> None:
    """One sentence first (naming the script), an example, no markup."""
    first = text.splitlines()[0]
    assert first.startswith(script + " ") and first.endswith("."), first
    assert len(first) <= 100 and first.count(". ") == 0, first
    assert "Example" in text, text
    assert not MARKUP.search(text), MARKUP.search(text)


def group_lines(text: str) -> dict[str, str]:
    """The config groups a help lists: ``  NAME        a, b, c`` -> {NAME: "a, b, c"}."""
    rows = re.findall(r"^  ([a-z0-9_]+) {2,}(\S.*)$", text, flags=re.M)
    return {name: options for name, options in rows if "," in options}


def test_nvs_bench_help_says_what_it_does_with_examples_and_its_groups():
    text = hydra_help("nvs-bench", "--help")
    assert_helpful(text, "nvs-bench")
    assert "-m experiment=quick" in text and "-m field=" in text  # one cell, sweeps
    groups = group_lines(text)
    assert set(groups) == {"scene", "field", "integrator", "budget", "experiment"}
    assert "lego_truck" in groups["scene"] and "(now: lego_truck)" in groups["scene"]
    assert "splat" in text and "ours_mis" in groups["integrator"]
    assert "smoke" in groups["budget"] and "quick" in groups["experiment"]
    assert "--cfg job" in text and "verbose=true" in text and "-v" in text
    # not the config dump Hydra's default help prints
    assert "== Config ==" not in text and "chunk_rays" not in text and "_target_" not in text
    assert len(text.splitlines()) < 60


def test_nvs_bench_help_marks_the_command_line_s_choices():
    text = hydra_help("nvs-bench", "field=nerf", "budget=smoke", "--help")
    groups = group_lines(text)
    assert "(now: nerf)" in text and "(now: smoke)" in groups["budget"]


def test_hydra_s_own_help_still_works():
    text = hydra_help("nvs-bench", "--hydra-help")
    assert text.startswith("Hydra (") and "--cfg" in text and "hydra/help: bench" in text


def test_nvs_scene_help_lists_only_the_scene_group():
    text = hydra_help("nvs-scene", "--help")
    assert_helpful(text, "nvs-scene")
    assert set(group_lines(text)) == {"scene"}
    assert "out=DIR" in text and "== Config ==" not in text


def test_nvs_oned_help_lists_no_group_of_the_matrix():
    text = hydra_help("nvs-oned", "--help")
    assert_helpful(text, "nvs-oned")
    assert set(group_lines(text)) == {"volume1d"}  # the profiles scenes=[...] names
    assert "fog" in text and "out=reports" in text and "== Config ==" not in text


def test_nvs_report_help_lists_its_subcommands(capsys):
    from nvsbench.bench.records.console import SUBCOMMANDS
    from nvsbench.bench.report.writer import main

    text = argparse_help(capsys, main)
    assert_helpful(text, "nvs-report")
    # the sentence comes before the usage line, the subcommands between them
    assert text.index("Example") < text.index("Commands") < text.index("usage: nvs-report")
    for name in SUBCOMMANDS:
        assert re.search(rf"^  nvs-report {name} [A-Z[]", text, flags=re.M), name
        sub = argparse_help(capsys, main, name)
        assert_helpful(sub, f"nvs-report {name}")
        assert f"usage: nvs-report {name}" in sub
    # every subcommand the dispatcher knows, and none it does not
    listed = {n.split()[0] for n in FRONT["nvs-report"].subcommands if n.split()[0].islower()}
    assert listed == set(SUBCOMMANDS)


def test_nvs_perf_help_documents_every_option(capsys):
    from nvsbench.bench.perf.cli import main, parser

    text = argparse_help(capsys, main)
    assert_helpful(text, "nvs-perf")
    assert text.index("Example") < text.index("usage: nvs-perf")
    actions = parser()._actions
    assert len(actions) > 15
    undocumented = [a.option_strings for a in actions if not a.help or a.help == argparse.SUPPRESS]
    assert undocumented == []


def test_plain_drops_restructured_text_markup():
    assert plain("``nvs-report compare``: :mod:`a.b` and :class:`~a.b.C`") == (
        "nvs-report compare: a.b and a.b.C"
    )
    assert plain("no markup, `one` backtick") == "no markup, `one` backtick"
    assert plain(None) is None
