"""What a `cosim` command does once instead of per run (issue 22: instant feedback).

Real processes: the `cosim` CLI in a fresh interpreter, a real run of paper_fig5 and a real
`git` (wrapped to count its calls).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_fig5.toml"

_THREADS = f"""
import os, sys
from cosim.cli import main
rc = main(["validate", {str(SCENARIO)!r}])
# OpenBLAS's workers carry the process's name; pyarrow's allocator has a thread of its own
names = [open(f"/proc/self/task/{{t}}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(rc, os.environ.get("OPENBLAS_NUM_THREADS"), len([n for n in names if n != "jemalloc_bg_thd"]))
"""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    env.update(extra)
    return env


@pytest.mark.process
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_the_cli_runs_openblas_on_one_thread_unless_told():
    """No OpenBLAS thread pool in the CLI (and so in its forked children); a user's setting wins."""
    res = subprocess.run([sys.executable, "-c", _THREADS], cwd=ROOT, env=_env(), capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rc, value, threads = res.stdout.split()[-3:]
    assert (rc, value, threads) == ("0", "1", "1")  # numpy was loaded (validate) with no pool
    res = subprocess.run([sys.executable, "-c", _THREADS], cwd=ROOT, env=_env(OPENBLAS_NUM_THREADS="2"),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split()[-2] == "2"


@pytest.mark.process
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="needs a git checkout")
def test_a_run_asks_git_once_in_the_parent_not_in_its_child(tmp_path):
    """run.json's provenance (commit, dirty) is read by the supervising process before it forks:
    one `git rev-parse` and one `git status` per command, none in the run's own process."""
    log = tmp_path / "git.log"
    bindir = tmp_path / "bin"
    bindir.mkdir()
    wrapper = bindir / "git"
    wrapper.write_text(f'#!/bin/sh\necho "$PPID $1 $2 $3" >> {log}\nexec {shutil.which("git")} "$@"\n')
    wrapper.chmod(0o755)
    env = _env(PATH=f"{bindir}{os.pathsep}{os.environ['PATH']}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", str(SCENARIO), "--set", "run.stop=0.05",
         "--out", str(tmp_path / "run"), "--no-progress"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    calls = log.read_text().splitlines()
    assert len(calls) == 2, calls  # before: four, two per run.json the child wrote
    assert {int(c.split()[0]) for c in calls} == {proc.pid}  # the CLI's own, none of the child's
    doc = json.loads((tmp_path / "run" / "run.json").read_text())
    assert len(doc["project"]["git_commit"]) == 40 and isinstance(doc["project"]["git_dirty"], bool)


_TWO_RUNS = f"""
import os, sys, pathlib, cosim
sc = cosim.load_scenario({str(SCENARIO)!r}).set("run.stop", 0.01)
for k in range(2):
    cosim.simulate(sc, out_dir=os.path.join(sys.argv[1], str(k)), progress=False)
# a child this script has not reaped (a zombie included) shows in /proc with this PPid
mine = [p for p in os.listdir("/proc") if p.isdigit() and p != str(os.getpid())
        and pathlib.Path(f"/proc/{{p}}/stat").read_text().rsplit(")", 1)[1].split()[1] == str(os.getpid())]
print(len(mine))
"""


@pytest.mark.process
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="needs a git checkout")
def test_a_second_run_in_one_script_rereads_git_and_reaps_it(tmp_path):
    """Each ``cosim.simulate`` reads the commit afresh (the checkout may have changed between two runs
    of a notebook).  ``provenance`` was also cached by ``functools.cache``: from the second run on, the two
    ``git`` processes started for it were never read nor reaped (zombies, and ``ResourceWarning:
    subprocess ... is still running`` at exit), and run.json kept the first run's commit."""
    res = subprocess.run([sys.executable, "-W", "error::ResourceWarning", "-c", _TWO_RUNS,
                          str(tmp_path)], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split()[-1] == "0", res.stdout
    assert "ResourceWarning" not in res.stderr, res.stderr


_THREADED_RUN = f"""
import os, sys, threading, cosim
threading.Thread(target=threading.Event().wait, daemon=True).start()  # a thread: runs go to a fork server
cosim.simulate(cosim.load_scenario({str(SCENARIO)!r}).set("run.stop", 0.01), out_dir=sys.argv[1],
               progress=False)
"""


@pytest.mark.process
def test_a_script_with_threads_stops_its_fork_server_at_exit(tmp_path):
    """A script running threads gets its runs from a per-thread fork server.  Nothing stopped that server:
    at exit Python warned ``ResourceWarning: subprocess ... is still running`` and of its two open pipes,
    and the server outlived the script until it read the end of its input."""
    res = subprocess.run([sys.executable, "-W", "error::ResourceWarning", "-c", _THREADED_RUN,
                          str(tmp_path / "run")], cwd=ROOT, env=_env(), capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "run" / "run.json").read_text())["status"] == "ok"
    assert "ResourceWarning" not in res.stderr, res.stderr
