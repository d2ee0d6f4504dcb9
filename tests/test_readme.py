"""The README's examples run as written; its and the guide's command lines are commands the CLI takes.

The fast tests run the README on level 0 (its ``level=1`` and ``--level 1`` replaced, simulated
times shortened); ``test_the_readme_as_written`` (slow) runs it unchanged.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from descriptorlqr.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
README, GUIDE = ROOT / "README.md", ROOT / "docs" / "guide.md"


def blocks(path: Path, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", path.read_text(encoding="utf-8"), re.S | re.M)


def command_lines(path: Path) -> list[list[str]]:
    """The ``descriptorlqr ...`` lines of the ```bash blocks, without comments, as argument lists."""
    lines = [line.split("#", 1)[0].strip() for block in blocks(path, "bash") for line in block.splitlines()]
    return [shlex.split(line)[1:] for line in lines if line.startswith("descriptorlqr ")]


def on_level_0(argv: list[str]) -> list[str]:
    argv = [a for i, a in enumerate(argv) if a != "--level" and (i == 0 or argv[i - 1] != "--level")]
    return argv + ["--level", "0"] + (["--T", "0.1"] if argv[0] in ("simulate", "demo") else [])


@pytest.mark.parametrize("path", [README, GUIDE], ids=["README", "guide"])
def test_every_command_line_is_one_the_cli_takes(path):
    lines = command_lines(path)
    commands = {argv[0] for argv in lines}
    assert len(lines) >= 4 and {"lqr", "simulate", "eigs", "demo"} <= commands <= {"lqr", "simulate", "eigs", "demo",
                                                                                  "sweep"}
    parser = build_parser()
    for argv in lines:
        parser.parse_args(argv)  # an unknown option or value exits with a usage message


def test_the_readme_commands_run_on_level_0(tmp_path, monkeypatch, capsys):
    """In order and in one folder, as a user types them (``simulate --K`` reads what ``lqr`` wrote)."""
    monkeypatch.chdir(tmp_path)
    for argv in command_lines(README):
        if argv[0] == "demo":  # tests/test_simulate.py runs the demo on level 0
            continue
        assert main(on_level_0(argv)) == 0, argv
    assert "was computed for" not in capsys.readouterr().err  # lqr and simulate agree on level and Re
    for name in ("out/lqr/K.npz", "out/simulate/flow.xdmf", "out/simulate/simulation.png", "out/eigs/spectrum.png"):
        assert (tmp_path / name).exists(), name


def test_the_readme_python_runs_on_level_0(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (code,) = blocks(README, "python")
    assert "level=1" in code
    exec(compile(code.replace("level=1", "level=0"), str(README), "exec"), {"__name__": "readme"})


@pytest.mark.slow
def test_the_readme_as_written(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (code,) = blocks(README, "python")
    exec(compile(code, str(README), "exec"), {"__name__": "readme"})
    for argv in command_lines(README):
        assert main(argv) == 0, argv
