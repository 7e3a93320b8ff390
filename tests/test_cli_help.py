"""The CLI for people: help with examples, --version, help when bare, a description for every command and
option; `cosim run`'s progress in simulated seconds (one line per 10 % when not a terminal) and its
summary line (wall time, real-time factor, per-step cost of the loop alone, RMS(y) of the last window)."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import cosim
from cosim.cli import build_parser

REPO = Path(__file__).resolve().parents[1]


def cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.mark.process
def test_bare_cosim_shows_the_help_with_examples():
    done = cli()
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout.startswith("usage: cosim")
    assert "examples:" in done.stdout and "cosim compare" in done.stdout and "exit codes" in done.stdout
    assert "sub-command per module" not in done.stdout  # no developer text up front
    assert cli("--help").stdout == done.stdout


@pytest.mark.process
def test_version():
    done = cli("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"cosim {cosim.__version__}"
    assert re.fullmatch(r"cosim \d+\.\d+\.\d+.*", done.stdout.strip())


def test_every_command_and_option_is_described():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, p in sub.choices.items():
        if not (p.description or "").strip():
            missing.append(f"{name}: no description")
        for a in p._actions:
            if not isinstance(a, argparse._HelpAction) and not (a.help or "").strip():
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}: no help")
    assert not missing, missing
    assert "--excitation" in sub.choices["identify"].format_help()


@pytest.mark.process
def test_run_progress_in_simulated_seconds_and_summary(tmp_path):
    out = tmp_path / "r"
    done = cli("run", str(REPO / "scenarios" / "paper_fig5.toml"), "--set", "run.stop=0.5", "--set",
               "ctrl.t_on=0.1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("cosim paper_fig5: ")]
    # not a terminal: no bar, at most one line per 10 % (the loop reports after each chunk of steps)
    assert 1 <= len(lines) <= 9, done.stderr
    pct = [int(re.search(r"(\d+)% \([\d.]+ of 0.5 s simulated\), [\d.]+ s, ETA [\d.]+ s", ln).group(1))
           for ln in lines]
    assert pct == sorted(pct) and len({p // 10 for p in pct}) == len(pct) and "\r" not in done.stderr
    summary = done.stdout.strip()
    m = re.search(r"ok: paper_fig5, 5000 steps \(0.5 s simulated\) in ([\d.]+) s \(loop ([\d.]+) s, "
                  r"([\d.]+) us/step, real-time factor ([\d.]+)\); RMS\(y\) ([\d.]+) over before", summary)
    assert m, summary
    total, loop, per = float(m.group(1)), float(m.group(2)), float(m.group(3))
    doc = json.loads((out / "run.json").read_text())
    assert loop < total and abs(per - doc["loop_time"] / 5000 * 1e6) < 0.01 + 1e-3 * per
    assert doc["loop_time"] <= doc["wall_time"]  # the loop alone: no FMU loading, no plan compiling
