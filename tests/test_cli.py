"""The `swarm` command's help: every command and subcommand prints it, every flag has a text."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from hocbf_swarm.cli import build_parser, main
from hocbf_swarm.spec import builtin_path, read_file


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("swarm",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from commands(sub, path + (name,))


ALL = list(commands(build_parser()))


@pytest.mark.parametrize("path", [p for p, _ in ALL], ids=lambda p: " ".join(p))
def test_every_command_prints_its_help_and_every_flag_says_what_it_does(path, capsys):
    with pytest.raises(SystemExit) as done:
        main([*path[1:], "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("usage: swarm")
    parser = dict(ALL)[path]
    silent = [a.dest for a in parser._actions
              if not a.help and not isinstance(a, (argparse._SubParsersAction, argparse._HelpAction))]
    assert not silent, f"{' '.join(path)}: flags without help: {silent}"


def test_swarm_help_runs_as_a_command():
    done = subprocess.run([sys.executable, "-m", "hocbf_swarm", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "examples:" in done.stdout and "sweep" in done.stdout


def test_sweep_help_explains_its_keys_instead_of_pointing_to_the_source(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = capsys.readouterr().out
    for key in ("network.delay", "network.loss", "estimator", "control.barrier", "--seeds", "results.csv",
                "Wilson 95 % interval"):
        assert key in text


def test_the_schema_knows_every_key_of_every_built_in_scenario(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)

    def check(tree, node, where):
        if "$ref" in node:
            node = schema["$defs"][node["$ref"].split("/")[-1]]
        if node.get("type") == "object" and "properties" in node:
            assert isinstance(tree, dict), where
            for key, value in tree.items():
                assert key in node["properties"], f"{where}.{key}: not in the schema"
                check(value, node["properties"][key], f"{where}.{key}")
        elif node.get("type") == "array":
            for k, item in enumerate(tree):
                check(item, node["items"], f"{where}.{k}")

    names = [p.stem for p in builtin_path("case_study").parent.glob("*.toml")]
    names += [f"stress/{p.stem}" for p in builtin_path("stress/swap8").parent.glob("*.toml") if p.stem != "suite"]
    for name in names:
        check(read_file(builtin_path(name)), schema, name)
    assert schema["$defs"]["Control"]["properties"]["gamma"]["description"].startswith("1/s")
