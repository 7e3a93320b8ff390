"""The test process itself: the fast tier's guard (tests/tier_guard.py) catches every way a test can
start a Python process, and an in-process sweep leaves no thread and no fork server behind
(tests/conftest.py).

A small test file runs under ``COSIM_TEST_TIER=fast`` in pytest's own ``pytester`` (in this
process). This test is marked ``process`` because its allowed cases do start processes: under the
guard of an outer fast tier they would be refused too.
"""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import pytest
from faults import open_loop, write_toml

pytest_plugins = ["pytester"]

CASES = '''
import multiprocessing
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def server():
    # a module-scoped fixture is set up before any function-scoped fixture could patch anything
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    yield p
    p.wait()


def test_run_python():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


def test_module_fixture(server):
    pass


def test_swallowed():
    try:
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    except Exception:
        pass  # code under test that reports a failed start instead of raising


def test_multiprocessing_spawn():
    p = multiprocessing.get_context("spawn").Process(target=print)
    p.start()
    p.join()


def test_fork():
    import os
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)


def test_a_compiler_may_run():
    subprocess.run(["true"], check=True)


@pytest.mark.process
def test_marked_may_start_python():
    subprocess.run([sys.executable, "-c", "pass"], check=True)
'''


@pytest.mark.process
@pytest.mark.parametrize("tier", ["fast", "full"])
def test_every_process_start_of_an_unmarked_test_fails_in_the_fast_tier(pytester, monkeypatch, tier):
    pytester.makeconftest("from tier_guard import *  # noqa: F403\n")
    pytester.makeini("[pytest]\nmarkers =\n    process: starts processes\n")
    pytester.makepyfile(test_cases=CASES)
    if tier == "fast":
        monkeypatch.setenv("COSIM_TEST_TIER", "fast")
    else:
        monkeypatch.delenv("COSIM_TEST_TIER", raising=False)
    res = pytester.runpytest_inprocess("-q", "-rA", "-p", "no:cacheprovider")
    outcomes = _outcomes(res.outlines)
    refused = {"test_run_python", "test_module_fixture", "test_swallowed", "test_multiprocessing_spawn",
               "test_fork"}
    allowed = {"test_a_compiler_may_run", "test_marked_may_start_python"}
    assert set(outcomes) == refused | allowed, outcomes
    want = "failed" if tier == "fast" else "passed"
    assert {k for k, v in outcomes.items() if v == want} >= refused, outcomes
    assert all(outcomes[k] == "passed" for k in allowed), outcomes
    if tier == "fast":
        assert "mark it @pytest.mark.process" in res.stdout.str()


def _outcomes(lines: list[str]) -> dict[str, str]:
    """{test name: "passed" | "failed"} from the -rA summary lines (an ERROR in setup is a failure)."""
    out: dict[str, str] = {}
    for line in lines:
        word, _, rest = line.partition(" ")
        if word in ("PASSED", "FAILED", "ERROR") and "::" in rest:
            name = rest.split(" ")[0].split("::")[-1]
            out[name] = "passed" if word == "PASSED" and out.get(name) != "failed" else "failed"
    return out


@pytest.mark.process
@pytest.mark.parametrize("progress", [False, True])
def test_an_in_process_sweep_starts_no_thread(tmp_path, monkeypatch, progress):
    """tqdm starts a monitor thread for every bar, even a disabled one (the sweep's, progress=False).

    A second thread makes the engine isolate every later run of this process through a fork server
    (``isolate.default_mode``): the suite's runs, and a user's notebook, would depend on whether a
    sweep ran first.  The engine's bars turn the monitor off (``progress.tqdm_class``); the test
    puts tqdm's default back first (the session turns it off too, tests/tier_guard.py).
    """
    import tqdm

    from cosim.study.sweep import Sweep, run_sweep

    monkeypatch.setattr(tqdm.tqdm, "monitor_interval", 10)

    before = {t.name for t in threading.enumerate()}
    write_toml(open_loop(0.01), tmp_path / "base.toml")
    d = {"base": "base.toml", "name": "tiny", "grid": {"dist.a_1": [1.0]}}
    table = run_sweep(Sweep.from_dict(d, source=str(tmp_path / "tiny.toml"), root=tmp_path), tmp_path / "out",
                      workers=1, progress=progress, report=False)
    assert list(table["status"]) == ["ok"], table
    assert {t.name for t in threading.enumerate()} - before == set()


LEFTOVERS = '''
import os
import subprocess
import sys
import threading
from pathlib import Path

import cosim
from faults import open_loop, write_toml


def test_a_run_beside_a_thread_uses_a_fork_server(tmp_path):
    # as after a Dask client: another thread is alive, so the run goes through a fork server that
    # this thread keeps (CI's "ResourceWarning: subprocess ... is still running" at exit)
    stop = threading.Event()
    threading.Thread(target=stop.wait, daemon=True).start()
    write_toml(open_loop(0.01), tmp_path / "s.toml")
    res = cosim.simulate(cosim.load_scenario(tmp_path / "s.toml"), out_dir=tmp_path / "run")
    stop.set()
    assert res.status == "ok", res.message
    from cosim.engine.process import isolate
    Path(os.environ["SERVER_PID"]).write_text(str(isolate._SERVERS.server.proc.pid))


def test_leaves_a_process():
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    Path(os.environ["LEFT_PID"]).write_text(str(p.pid))
'''


def _alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except OSError:
        return False


@pytest.mark.process
def test_the_session_stops_the_fork_server_and_fails_on_a_leftover(pytester, monkeypatch, tmp_path):
    pytester.makeconftest("from tier_guard import *  # noqa: F403\n")
    pytester.makepyfile(test_left=LEFTOVERS)
    monkeypatch.setenv("SERVER_PID", str(tmp_path / "server"))
    monkeypatch.setenv("LEFT_PID", str(tmp_path / "left"))
    here = str(Path(__file__).resolve().parent)  # tier_guard and faults, for the session in a subprocess
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p))
    res = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider", "-p", "no:xdist")
    left = int((tmp_path / "left").read_text())
    try:
        out = res.stdout.str()
        assert "2 passed, 1 error" in out, out
        assert "processes left behind by the tests" in out and f"{left} " in out, out
        server = int((tmp_path / "server").read_text())
        assert not _alive(server), "the fork server outlived the session"
        assert "--server" not in out.split("processes left behind")[1]  # stopped, not reported
    finally:
        os.kill(left, signal.SIGKILL)
