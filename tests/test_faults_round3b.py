"""The fault campaign, round 3 (issue 24), items 4, 8, 10, 11, 12 and 15: each test names its item.

Real processes (``python -m cosim.cli``), real signals, real FMUs built from the project's C
sources; user blocks are real modules next to the scenario.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from faults import H, run_cli, write_toml
from test_faults import _no_traceback  # the campaign's own helper (issue 13)
from test_faults import _status as _doc

# --- 4. a block returning the wrong number of values fails the run at any step -------------------

_COUNTING = '''
class Gain:
    inputs = ("u",)
    outputs = OUTPUTS

    def __init__(self, at=0.02, give=2):
        self.at, self.give = float(at), int(give)

    def output(self, t, u):
        if t >= self.at and self.give < 0:
            return 2.0 * u[0]  # a float, not a sequence
        n = self.give if t >= self.at else len(self.outputs)
        return tuple(2.0 * u[0] for _ in range(n))

    def update(self, t, u):
        pass
'''


def _counting_scenario(folder: Path, outputs: tuple[str, ...], give: int) -> Path:
    (folder / "counting.py").write_text(_COUNTING.replace("OUTPUTS", repr(outputs)))
    d = {
        "run": {"name": "counting", "stop": 0.05, "step": H},
        "components": {
            "src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
            "blk": {"block": "counting:Gain", "parameters": {"at": 0.02, "give": give}},
        },
        "connections": [{"from": "src.d", "to": "blk.u"}],
        "record": {"d": "src.d", **{o: f"blk.{o}" for o in outputs}},
    }
    return write_toml(d, folder / "counting.toml")


@pytest.mark.process
@pytest.mark.parametrize(
    "outputs, give",
    [(("y",), 2), (("y",), 0), (("y",), -1), (("y", "z"), 3), (("y", "z"), 1)],
    ids=["2-for-1", "0-for-1", "float-for-1", "3-for-2", "1-for-2"],
)
def test_4_block_returning_the_wrong_number_of_values_after_step_0_fails_naming_it(tmp_path, outputs, give):
    scen = _counting_scenario(tmp_path, outputs, give)
    out = tmp_path / "out"
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 1, res.stdout + res.stderr
    _no_traceback(res.stderr)
    doc = _doc(out)
    assert doc["status"] == "failed", doc["message"]
    msg = doc["message"]
    assert "'blk'" in msg and "Gain.output(t, u) must return" in msg, msg
    assert f"{len(outputs)} value(s), one per output" in msg and "t = 0.02 s" in msg, msg
    df = pd.read_parquet(out / "signals.parquet")
    assert len(df) == 200  # every step before t = 0.02 s, the bad step's row not among them
    np.testing.assert_array_equal(df["y"].to_numpy(), 2.0 * df["d"].to_numpy())


# --- 8. blocks of the same module name in two folders, one process --------------------------------

_GAIN = '''
class G:
    inputs = ("u",)
    outputs = ("y",)

    def output(self, t, u):
        return (GAIN * u[0],)

    def update(self, t, u):
        pass
'''

_TWO_FOLDERS = '''
import json, sys
import cosim

out = {}
for name in sys.argv[1:]:
    res = cosim.simulate(name + "/s.toml", out_dir=name + "/run", isolated=False)
    df = res.signals()
    out[name] = [res.status, round(float((df["y"] / df["d"]).iloc[1:].median()), 9)]
print(json.dumps(out))
'''


def _gain_folder(root: Path, name: str, gain: float, package: bool = False) -> Path:
    folder = root / name
    folder.mkdir()
    d = {
        "run": {"name": f"gain_{name}", "stop": 0.01, "step": H},
        "components": {
            "src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0, "phi_1": 0.3}},
            "blk": {"block": "mypkg.myblk:G" if package else "myblk:G"},
        },
        "connections": [{"from": "src.d", "to": "blk.u"}],
        "record": {"y": "blk.y", "d": "src.d"},
    }
    code = _GAIN.replace("GAIN", repr(gain))
    if package:  # a package of the same name in each folder, its block module importing a sibling
        (folder / "mypkg").mkdir()
        (folder / "mypkg" / "__init__.py").write_text("")
        (folder / "mypkg" / "gain.py").write_text(f"GAIN = {gain!r}\n")
        (folder / "mypkg" / "myblk.py").write_text("from .gain import GAIN\n" + _GAIN)
    else:
        (folder / "myblk.py").write_text(code)
    write_toml(d, folder / "s.toml")
    return folder


@pytest.mark.process
@pytest.mark.parametrize("package", [False, True], ids=["module", "package"])
def test_8_in_process_runs_of_two_folders_each_run_their_own_block(tmp_path, package):
    import subprocess
    import sys

    from faults import env

    _gain_folder(tmp_path, "A", 1.0, package)
    _gain_folder(tmp_path, "B", 100.0, package)
    res = subprocess.run([sys.executable, "-c", _TWO_FOLDERS, "A", "B", "A"], cwd=tmp_path, env=env(),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.splitlines()[-1])
    assert got["A"] == ["ok", 1.0] and got["B"] == ["ok", 100.0], got
    blocks = _doc(tmp_path / "B" / "run")["blocks"]["blk"]
    assert blocks["file"] == str((tmp_path / "B" / ("mypkg" if package else "") / "myblk.py").resolve())
    assert blocks["class"] == ("mypkg.myblk:G" if package else "myblk:G")


# --- 10. a record alias equal to another entry's element column ------------------------------------


@pytest.mark.process
@pytest.mark.parametrize("record", [
    {"y": "p.y", "y[1]": "p.y[2]"},  # an array's element column, and an alias of that name
    {"y[2]": "p.y[1]", "y": "p.y"},  # the other way round
    {"a": "p.y", "b": "p.y"},  # two arrays: no column twice, nothing to refuse
], ids=["alias-after", "alias-before", "distinct"])
def test_10_record_alias_equal_to_an_element_column_exits_2_naming_both(tmp_path, record):
    import testfmus

    d = {
        "run": {"name": "columns", "stop": 0.05, "step": 0.01},
        "components": {"p": {"fmu": str(testfmus.array_ss_fmu()), "parameters": {"u": [1.0, -0.5]}}},
    }
    scen = write_toml(d, tmp_path / "s.toml")  # [record] last, its keys quoted (they hold brackets)
    scen.write_text(scen.read_text() + "".join(f'{json.dumps(a)} = "{r}"\n' for a, r in record.items()))
    out = tmp_path / "out"
    for cmd in (["validate"], ["run", "--out", str(out), "--no-progress"]):
        res = run_cli(cmd[0], str(scen), *cmd[1:])
        if "a" in record:
            assert res.returncode == 0, res.stdout + res.stderr
            continue
        assert res.returncode == 2, (cmd, res.stdout + res.stderr)
        _no_traceback(res.stderr)
        first, second = record  # in the table's order
        assert f"[record] keys '{first}' and '{second}' both make column '{max(record, key=len)}'" \
            in res.stderr, res.stderr
    if "a" in record:
        columns = list(pd.read_parquet(out / "signals.parquet").columns)
        assert columns == ["time", "a[1]", "a[2]", "b[1]", "b[2]"]
    else:
        assert not (out / "signals.parquet").exists()


# --- 11. a String value holding NUL (FMI strings are C strings) --------------------------------------


def _types_scenario(path: Path, params: str) -> Path:
    import testfmus

    path.write_text(
        f'[run]\nstop = 0.003\nstep = 0.001\n[components.a]\nfmu = "{testfmus.types_fmu(3)}"\n'
        f"parameters = {{ {params} }}\n"
        '[record]\nlabel = "a.label"\n'
    )
    return path


@pytest.mark.process
def test_11_string_parameter_with_an_embedded_nul_exits_2_naming_it(tmp_path):
    scen = _types_scenario(tmp_path / "s.toml", 'tag = "a\\u0000b"')
    out = tmp_path / "out"
    for cmd in (["validate"], ["run", "--out", str(out), "--no-progress"]):
        res = run_cli(cmd[0], str(scen), *cmd[1:])
        assert res.returncode == 2, (cmd, res.stdout + res.stderr)
        _no_traceback(res.stderr)
        assert "key 'parameters.tag'" in res.stderr and "NUL" in res.stderr, res.stderr
        assert "'a\\x00b'" in res.stderr, res.stderr
    assert not (out / "signals.parquet").exists()
    # the same string without the NUL runs, and its every character reaches the FMU
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress", "--set", "a.tag=a-b")
    assert res.returncode == 0, res.stdout + res.stderr
    assert pd.read_parquet(out / "signals.parquet")["label"].iloc[0].startswith("a-b")


def test_11_string_with_nul_set_from_python_is_refused_naming_it(tmp_path):
    import cosim
    from cosim.engine.errors import UserError

    sc = cosim.load_scenario(_types_scenario(tmp_path / "s.toml", ""))
    with pytest.raises(UserError, match=r"a\.tag.*NUL"):
        sc.set("a.tag", "x\x00y")


# --- 15. two `cosim paper --out R` at once ------------------------------------------------------------


@pytest.mark.process
def test_15_second_paper_into_one_out_exits_2_naming_the_holder(tmp_path):
    import os
    import signal

    from faults import cosim, descendants, wait_for
    from test_faults import _stop

    out = tmp_path / "R"
    first = cosim("paper", "--out", str(out), "--workers", "1", "--no-thirdparty", start_new_session=True)
    try:
        # the first is running its first scenario (a 40 s run: minutes on this machine)
        wait_for(lambda: any((out / "runs").glob("*/run.json")), 180, first)
        second = run_cli("paper", "--out", str(out), "--workers", "1", "--no-thirdparty", timeout=120)
        assert second.returncode == 2, second.stdout + second.stderr
        _no_traceback(second.stderr)
        held = f"paper folder {out} is in use by another cosim run (process {first.pid} holds"
        assert held in second.stderr, second.stderr
        assert first.poll() is None  # the first runs on
        os.killpg(first.pid, signal.SIGINT)
        first.communicate(timeout=60)
        assert first.returncode == 130
        assert not descendants(first.pid)
    finally:
        _stop(first)
    assert not (out / ".cosim.lock").exists()


# --- 12. cosim identify of BeamPlant19 over the default band ----------------------------------------


@pytest.mark.process
@pytest.mark.slow
def test_12_identify_beamplant19_without_band_warns_of_the_undetermined_fit(tmp_path):
    res = run_cli("identify", "BeamPlant19", "--input", "u", "--output", "y", "--out", str(tmp_path / "id"),
                  cwd=tmp_path, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr  # the fit is still written, with the warning
    model = json.loads((tmp_path / "id" / "model.json").read_text())
    assert model["band"] == [1.0, 1000.0]
    # the fit places a pole (and a zero) far above the band: whatever the optimizer's path, it says so
    top = model["band"][1]
    far = [complex(*r) for r in model["poles"] + model["zeros"] if abs(complex(*r)) > 100 * top]
    assert far, model["poles"]
    warning = next(line for line in res.stdout.splitlines() if line.startswith("warning: beyond the band"))
    assert "over 100 x the top of 1-1000 rad/s" in warning and "--band" in warning, warning
    assert any(w.startswith("beyond the band") for w in model["warnings"])
    assert "beyond the band" in (tmp_path / "id" / "check.md").read_text()
