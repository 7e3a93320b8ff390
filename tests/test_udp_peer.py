"""The UdpPeer block and the reference peer (``python -m cosim.peer``): loopback only.

Real processes, real sockets, the real FMUs: the peer serves paper_fig5's adaptive controller; the
run with the controller on the other end gives paper_fig5's signals bit for bit; a peer killed
mid-run ends the run as ``on_timeout`` says, rows kept, no process left.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import load_scenario
from cosim.engine.model.udp import UdpPeer, pack, unpack
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "scenarios" / "paper_fig5.toml"
UDP = ROOT / "scenarios" / "paper_fig5_udp.toml"
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
T_ON = 0.05   # control on early, so that u is not zero in a short run


def start_peer(*sets: str) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "cosim.peer", str(FIG5), "--port", "0",
                          *(a for s in sets for a in ("--set", s))],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    line = p.stdout.readline()
    assert line.startswith("listening on 127.0.0.1:"), (line, p.stderr.read() if p.poll() is not None else "")
    return p, line.split()[-1]


def stop(p: subprocess.Popen) -> None:
    p.kill()
    p.wait(timeout=30)


def cosim_run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", "run", *args, "--no-progress"],
                          capture_output=True, text=True, timeout=600, env=ENV)


def test_packet_is_little_endian_step_time_count_values() -> None:
    data = pack(7, 0.25, [1.5, -2.0])
    want = ((7).to_bytes(8, "little", signed=True) + struct.pack("<d", 0.25) + (2).to_bytes(4, "little")
            + struct.pack("<d", 1.5) + struct.pack("<d", -2.0))
    assert data == want and len(data) == 20 + 16
    assert unpack(data) == (7, 0.25, (1.5, -2.0))
    with pytest.raises(ValueError):
        unpack(data[:-1])
    with pytest.raises(ValueError):
        unpack(b"abc")


def test_bad_parameters_are_user_errors() -> None:
    with pytest.raises(UserError, match="address"):
        UdpPeer("localhost")
    with pytest.raises(UserError, match="on_timeout"):
        UdpPeer("127.0.0.1:5", on_timeout="skip")


@pytest.mark.process
def test_controller_in_another_process_gives_paper_fig5_bit_for_bit(tmp_path: Path) -> None:
    peer, address = start_peer(f"ctrl.t_on={T_ON}")
    try:
        r = cosim_run(str(UDP), "--set", "run.stop=0.3", "--set", f"ctrl.address={address}",
                      "--out", str(tmp_path / "udp"))
    finally:
        stop(peer)
    assert r.returncode == 0, r.stderr
    ref = run_scenario(load_scenario(FIG5).set("run.stop", 0.3).set("ctrl.t_on", T_ON), tmp_path / "ref")
    assert ref.status == "ok"
    a = pd.read_parquet(tmp_path / "udp" / "signals.parquet")
    b = pd.read_parquet(tmp_path / "ref" / "signals.parquet")
    assert len(a) == len(b) == 3001
    for c in a.columns:
        assert np.array_equal(a[c].to_numpy(), b[c].to_numpy()), c
    assert np.abs(a["u"].to_numpy()[a["time"].to_numpy() > T_ON + 0.01]).max() > 0   # the controller acted


def scenario_with_missed(tmp_path: Path, address: str, on_timeout: str) -> Path:
    text = UDP.read_text().replace('address = "127.0.0.1:50028"', f'address = "{address}"')
    text = text.replace('on_timeout = "fail"', f'on_timeout = "{on_timeout}"')
    text = text.replace('v = "dist.v"', 'v = "dist.v"\nmissed = "ctrl.missed"')
    p = tmp_path / f"udp_{on_timeout}.toml"
    p.write_text(text)
    return p


@pytest.mark.process
@pytest.mark.parametrize("on_timeout", ["fail", "hold"])
def test_peer_killed_mid_run_ends_the_run_as_on_timeout_says(tmp_path: Path, on_timeout: str) -> None:
    peer, address = start_peer(f"ctrl.t_on={T_ON}")
    scen = scenario_with_missed(tmp_path, address, on_timeout)
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(scen), "--set", "run.stop=3",
                            "--realtime", "--no-progress", "--out", str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        # kill the peer once the paced run is well under way (its rows are being flushed)
        deadline = time.monotonic() + 120
        status = out / "run.json"
        while not status.is_file() or json.loads(status.read_text())["status"] != "running":
            assert time.monotonic() < deadline and run.poll() is None
            time.sleep(0.05)
        time.sleep(1.0)
        stop(peer)
        stdout, stderr = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
        if peer.poll() is None:
            stop(peer)
    doc = json.loads((out / "run.json").read_text())
    rows = pd.read_parquet(out / "signals.parquet")
    if on_timeout == "fail":
        assert run.returncode == 1, stderr
        assert doc["status"] == "failed" and "UdpPeer: no reply" in doc["message"]
        assert 0 < len(rows) < 30001
        assert (rows["missed"] == 0).all()   # the failing step's row is not recorded
    else:
        assert run.returncode == 0, stderr
        assert doc["status"] == "ok" and len(rows) == 30001
        missed = rows["missed"].to_numpy()
        assert missed[0] == 0 and missed[-1] > 0 and np.all(np.diff(missed) >= 0)
        u = rows["u"].to_numpy()
        k = int(np.argmax(missed > 0))
        assert np.all(u[k:] == u[k])   # held: the last value received
