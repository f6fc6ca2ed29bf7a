"""Bench's method families and its method list are spelled once, in :mod:`tcstereo_cli.bench`: the
command's option checks use those names, and its --help lists the methods from :data:`METHOD_HELP`."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

import tcstereo_cli.cli.bench as bench_command
from tcstereo_cli.bench import METHOD_HELP, METHOD_KEYS, RAFT_METHODS, TC_METHODS, BenchConfig, plan_methods
from tcstereo_cli.cli.main import cli


def test_the_families_are_bench_methods_and_apart():
    assert METHOD_KEYS == tuple(METHOD_HELP) == ("tcstereo", "tcstereo-single", "raft-n5", "raft-n32", "sgbm")
    assert TC_METHODS | RAFT_METHODS == set(METHOD_KEYS) - {"sgbm"} and not TC_METHODS & RAFT_METHODS


def test_the_command_checks_its_options_with_bench_s_families():
    assert bench_command.TC_METHODS is TC_METHODS and bench_command.RAFT_METHODS is RAFT_METHODS
    assert bench_command._NETWORK_METHODS == TC_METHODS | RAFT_METHODS
    for methods in ({"raft-n5"}, {"sgbm"}):
        assert bench_command._unused_reason("--weights", frozenset(methods), False) is not None
    assert bench_command._unused_reason("--weights", frozenset({"tcstereo-single"}), False) is None
    assert bench_command._unused_reason("--raft-weights", frozenset({"raft-n32"}), False) is None


def test_the_family_sets_which_methods_load_the_baseline(tmp_path: Path):
    specs = plan_methods(BenchConfig(out_dir=tmp_path, methods=METHOD_KEYS))
    iters = {s.key: s.options.get("iters") for s in specs if s.key in RAFT_METHODS}
    assert iters == {"raft-n5": 5, "raft-n32": 32}
    assert all(s.options.get("single_frame") for s in specs if s.key in RAFT_METHODS)


def test_help_lists_every_method_from_the_list():
    res = CliRunner().invoke(cli, ["bench", "--help"])
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())  # click wraps the lines
    listed = ", ".join(f"{key} ({what})" for key, what in METHOD_HELP.items())
    assert f"Methods: {listed}. Each runs in its own process;" in text
