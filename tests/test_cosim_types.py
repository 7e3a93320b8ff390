"""Every FMI variable type as a port (issue 12, item 1), on the project's own TypedPorts test FMU.

fmus/c/test_types.c (built by tests/testfmus.py with fmus.package) has inputs and outputs of every
type of its FMI version.  Each run goes through ``run_scenario`` and is compared with
``fmpy.simulate_fmu`` on the same time grid, sample for sample, and with the model's formulas.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import testfmus
from fmpy import simulate_fmu

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario
from cosim.engine.model.system import build_system
from cosim.engine.run import run_scenario

H, STOP = 0.1, 1.0


@pytest.fixture(scope="module", params=[2, 3])
def fmu(request) -> tuple[int, str]:
    return request.param, str(testfmus.types_fmu(request.param))


def scenario(out: Path, components, connections=(), record=None, events=()) -> Scenario:
    return Scenario.from_dict({
        "run": {"name": "types", "stop": STOP, "step": H, "output": str(out)},
        "components": components, "connections": list(connections), "events": list(events),
        "record": record or {},
    })


def run(sc: Scenario) -> pd.DataFrame:
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    return pd.read_parquet(res.out_dir / "signals.parquet")


def test_typed_outputs_match_fmpy_sample_for_sample(fmu, tmp_path):
    v, path = fmu
    params = {"k0": 5, "tag": "Q", "gain": 0.25}
    starts = {"k_in": 3, "b_in": True, "s_in": "xy", "e_in": 2}
    outs = ["count", "k_out", "b_out", "flag", "mode", "e_out", "y"]
    if v == 3:
        outs += ["f32_out", "int8_out", "uint16_out", "int64_out", "uint64_out"]
        starts.update(f32_in=1.5, int8_in=120, uint16_in=65530, int64_in=-(2**62), uint64_in=2**64 - 3)
    comp = {"fmu": path, "parameters": {**params, **starts}}
    df = run(scenario(tmp_path, {"p": comp}, record={o: f"p.{o}" for o in [*outs, "label"]}))
    ref = simulate_fmu(path, stop_time=STOP, step_size=H, output_interval=H, output=outs,
                       start_values={**params, **starts})
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])  # same grid, no one-step shift
    for o in outs:
        np.testing.assert_array_equal(df[o].to_numpy(), ref[o], err_msg=o)
    # the types survive into signals.parquet (int64 / bool / float32 / string columns)
    schema = pq.read_schema(tmp_path / "signals.parquet")
    assert str(schema.field("count").type) == "int64" and str(schema.field("flag").type) == "bool"
    assert str(schema.field("label").type) == "string"
    assert schema.field("y").metadata == {b"unit": b"rad"}
    if v == 3:
        assert str(schema.field("f32_out").type) == "float"
        assert str(schema.field("uint64_out").type) == "uint64"
        assert df["uint64_out"].iloc[3] == (2**64 - 3 + 5 + 3) % 2**64  # wrapped in the FMU, exact here
        assert df["int8_out"].iloc[0] == 125 and df["int8_out"].iloc[3] == -128
    # fmpy does not record strings: the label is checked against the model's formula
    count = df["count"].to_numpy()
    assert list(df["label"]) == [f"Qxy:{k}" for k in count]


def test_typed_connections_carry_every_type(fmu, tmp_path):
    """src outputs -> dst inputs of the same type, Integer/Boolean -> Real, a String, an event."""
    v, path = fmu
    cons = [("src.count", "dst.k_in"), ("src.flag", "dst.b_in"), ("src.label", "dst.s_in"),
            ("src.mode", "dst.e_in"), ("src.count", "dst.u"), ("src.flag", "g.in")]
    rec = {"count": "src.count", "flag": "src.flag", "mode": "src.mode", "k_out": "dst.k_out",
           "b_out": "dst.b_out", "dlabel": "dst.label", "e_out": "dst.e_out", "dy": "dst.y", "g": "g.out"}
    if v == 3:
        cons += [("src.f32_out", "dst.f32_in"), ("src.uint64_out", "dst.uint64_in")]
        rec.update(f32="dst.f32_out", u64="dst.uint64_out")
    comps = {"src": {"fmu": path, "parameters": {"k0": 5, "tag": "Q"}}, "dst": {"fmu": path},
             "g": {"block": "Gain", "parameters": {"k": 2.0}}}
    ev = [{"time": 0.3, "action": "set", "target": "src.s_in", "value": "zz"}]
    df = run(scenario(tmp_path, comps, [{"from": a, "to": b} for a, b in cons], rec, ev))
    count, steps = df["count"].to_numpy(), np.arange(len(df))
    np.testing.assert_array_equal(count, 5 + steps)
    np.testing.assert_array_equal(df["k_out"], 2 * count + steps)  # feedthrough in the same step
    np.testing.assert_array_equal(df["b_out"], ~df["flag"].to_numpy())
    np.testing.assert_array_equal(df["e_out"], df["mode"])
    np.testing.assert_array_equal(df["dy"], count + count + df["flag"].astype(int) + df["mode"])
    np.testing.assert_array_equal(df["g"], 2.0 * df["flag"].astype(float))
    s_in = ["a" if t < 0.3 - 1e-9 else "zz" for t in df["time"]]
    assert list(df["dlabel"]) == [f"TQ{s}:{k}:{n}" for s, k, n in zip(s_in, count, steps, strict=True)]
    if v == 3:
        np.testing.assert_array_equal(df["f32"], (0.5 * (0.0 + count) + steps).astype(np.float32))
        np.testing.assert_array_equal(df["u64"], (count + steps).astype(np.uint64))


def test_only_used_outputs_are_read(fmu, tmp_path):
    """A plant with String/Boolean/Integer outputs runs when only its Real output is used."""
    _, path = fmu
    df = run(scenario(tmp_path, {"p": {"fmu": path, "parameters": {"gain": 1.0}}}, record={"y": "p.y"}))
    np.testing.assert_allclose(df["y"], 1.0 + np.arange(len(df)))


def test_real_to_integer_needs_a_cast(fmu, tmp_path):
    _, path = fmu
    comps = {"src": {"fmu": path, "parameters": {"gain": 0.5}}, "dst": {"fmu": path}}
    con = {"from": "src.y", "to": "dst.k_in"}
    refused = r"\[\[connections\]\] #1: src.y \(Float64\) -> dst.k_in \(Int32\).*cast"
    with pytest.raises(UserError, match=refused):
        build_system(scenario(tmp_path, comps, [con]))
    rec = {"y": "src.y", "k_out": "dst.k_out"}
    for cast, f in (("floor", np.floor), ("ceil", np.ceil), ("trunc", np.trunc)):
        df = run(scenario(tmp_path / cast, comps, [{**con, "cast": cast}], rec))
        np.testing.assert_array_equal(df["k_out"], 2 * f(df["y"]).astype(int) + np.arange(len(df)))
    df = run(scenario(tmp_path / "round", comps, [{**con, "cast": "round"}], rec))
    # round half away from zero: 1.5 -> 2, 2.5 -> 3 (not Python's banker's rounding)
    np.testing.assert_array_equal(df["k_out"], 2 * np.floor(df["y"] + 0.5).astype(int) + np.arange(len(df)))


@pytest.mark.parametrize(
    ("con", "match"),
    [
        ({"from": "src.label", "to": "dst.k_in"}, r"String into Int32 is none of these"),
        ({"from": "src.y", "to": "dst.b_in"}, r"Float64 into Boolean is none of these"),
        ({"from": "src.count", "to": "dst.s_in"}, r"Int32 into String is none of these"),
        ({"from": "src.count", "to": "dst.k_in", "factor": 2.0}, r"factor or offset .* needs a cast"),
        ({"from": "src.y", "to": "dst.k_in", "cast": "nearest"}, r"key 'cast': 'nearest' is not a cast"),
        ({"from": "src.count", "to": "dst.k_in", "delay": True}, r"key 'delay'"),
    ],
)
def test_incompatible_connections_refused(fmu, tmp_path, con, match):
    _, path = fmu
    comps = {"src": {"fmu": path}, "dst": {"fmu": path}}
    with pytest.raises(UserError, match=match):
        build_system(scenario(tmp_path, comps, [con]))


@pytest.mark.parametrize(
    ("target", "value", "match"),
    [
        ("p.k_in", 1.5, r"\[\[events\]\] #1 key 'value': variable 'k_in' is (Int32|Integer)"),
        ("p.b_in", 1, r"\[\[events\]\] #1 key 'value': variable 'b_in' is Boolean"),
        ("p.s_in", 3, r"\[\[events\]\] #1 key 'value': variable 's_in' is String"),
        ("p.e_in", 7, r"\[\[events\]\] #1 key 'value': 7 is not an item of enumeration 'Mode'"),
    ],
)
def test_event_values_of_the_wrong_type_refused(fmu, tmp_path, target, value, match):
    _, path = fmu
    ev = [{"time": 0.5, "action": "set", "target": target, "value": value}]
    with pytest.raises(UserError, match=match):
        build_system(scenario(tmp_path, {"p": {"fmu": path}}, events=ev))


def test_parameters_of_the_wrong_type_refused(fmu, tmp_path):
    _, path = fmu
    with pytest.raises(UserError, match=r"key 'parameters.tag': variable 'tag' is String"):
        build_system(scenario(tmp_path, {"p": {"fmu": path, "parameters": {"tag": 1}}}))
    with pytest.raises(UserError, match=r"outside the range of .*'k0'"):
        build_system(scenario(tmp_path, {"p": {"fmu": path, "parameters": {"k0": 2**40}}}))


def test_inspect_shows_types_missing_starts_and_the_verdict(fmu):
    from cosim.commands.inspect import describe

    v, path = fmu
    lines = describe(Path(path)).splitlines()
    head = next(ln for ln in lines if ln.split()[:2] == ["name", "causality"])
    rows = [ln for ln in lines[lines.index(head) + 1:] if ln.strip()][:-1]
    # every column starts where its heading does, whatever the names' lengths
    for col in ("causality", "type", "start"):
        x = head.index(col)
        assert all(r[x - 1] == " " and r[x] != " " for r in rows), col
    mode = next(r for r in rows if r.split()[0] == "mode")
    assert "Enumeration(Mode)" in mode and mode.split()[4:6] == ["\u2014", "\u2014"]  # no unit, no start
    verdict = "cosim can run it as Co-Simulation: yes; Model Exchange: no, the FMU does not offer it"
    assert lines[-1].strip() == verdict


@pytest.mark.slow
def test_typed_runs_are_read_and_reported(fmu, tmp_path):
    """read_signals gives the typed columns; cosim report takes a run with them."""
    import cosim

    v, path = fmu
    rec = {"count": "p.count", "flag": "p.flag", "label": "p.label", "y": "p.y"}
    run(scenario(tmp_path / "run", {"p": {"fmu": path}}, record=rec))
    df = cosim.read_signals(tmp_path / "run")
    assert str(df["count"].dtype) == "int64" and str(df["flag"].dtype) == "bool"
    assert list(df["label"][:2]) == ["Ta:0", "Ta:1"]
    html = cosim.report([tmp_path / "run"], tmp_path / "report")
    assert Path(html).exists()


def test_typed_columns_survive_a_crash(tmp_path):
    """Rows of int64 / uint64 / bool / float32 / string columns come back from the stream and the tail."""
    from cosim.engine.output.recorder import Recorder, recover_signals

    path = tmp_path / "signals.parquet"
    types = ["Int32", "UInt64", "Boolean", "Float32", "String"]
    units = [None, None, None, "m", None]
    rec = Recorder(path, ["k", "u", "b", "f", "s"], capacity=4, types=types, units=units)
    cap = rec.capacity

    def row(r, n):
        rec.buf[r] = 0.1 * n
        rec.buf_i64[cap + r] = -n
        rec.buf_u64[2 * cap + r] = 2**64 - 1 - n
        rec.buf_i64[3 * cap + r] = n % 2
        rec.buf[4 * cap + r] = n + 0.5
        rec.buf_i64[5 * cap + r] = rec.string_code(f"s{n % 3}".encode())

    for n in range(4):
        row(n, n)
    rec.flush(4)
    for n in range(4, 6):  # in the tail only: the process "dies" here, never closing the recorder
        row(n - 4, n)
    assert recover_signals(path) == 6
    t = pq.read_table(path)
    assert [str(x) for x in t.schema.types] == ["double", "int64", "uint64", "bool", "float", "string"]
    assert t.schema.field("f").metadata == {b"unit": b"m"}
    assert t.column("k").to_pylist() == [0, -1, -2, -3, -4, -5]
    assert t.column("u").to_pylist()[-1] == 2**64 - 6
    assert t.column("b").to_pylist() == [False, True] * 3
    assert t.column("s").to_pylist() == ["s0", "s1", "s2", "s0", "s1", "s2"]


ARRAY_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Arr"
    instantiationToken="{00000000-0000-0000-0000-000000000001}">
  <ModelExchange modelIdentifier="Arr"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="3"/>
    <Float64 name="x" valueReference="2" causality="local" variability="continuous" initial="exact"
             start="1 2 3"><Dimension valueReference="1"/></Float64>
    <Float64 name="der(x)" valueReference="3" causality="local" variability="continuous" derivative="2">
      <Dimension valueReference="1"/></Float64>
    <Float64 name="A" valueReference="4" causality="parameter" variability="fixed"
             start="1 0 0 0 1 0 0 0 1"><Dimension start="3"/><Dimension start="3"/></Float64>
    <Float64 name="y" valueReference="5" causality="output" variability="continuous">
      <Dimension start="2"/></Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="5"/>
    <ContinuousStateDerivative valueReference="3"/>
  </ModelStructure>
</fmiModelDescription>
"""


def test_inspect_counts_array_states_and_shows_shapes(tmp_path):
    """An FMI 3 ME FMU with a 3-element state array: 3 continuous states, shapes shown, arrays as ports."""
    import zipfile

    from cosim.commands.inspect import describe
    from cosim.engine.fmi.archive import binary_dir

    path = tmp_path / "Arr.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", ARRAY_MD)
        z.writestr(f"binaries/{binary_dir()['3']}/Arr.so", b"not loaded by inspect")
    text = describe(path)
    assert "continuous states 3, event indicators 0" in text  # not len(derivatives) == 1
    row = {ln.split()[0]: ln for ln in text.splitlines()[1:] if ln.startswith("  ") and ln.split()}
    assert "Float64[3x3]" in row["A"] and "[3x3] 1 0 0 0 1 0 ..." in row["A"]
    assert "Float64[3]" in row["x"] and "[3] 1 2 3" in row["x"]
    # arrays are ports since issue 12 item 2: y is recorded as its elements (tests/test_cosim_arrays.py)
    system = build_system(scenario(tmp_path, {"p": {"fmu": str(path), "kind": "me"}}, record={"y": "p.y"}))
    assert [r[0] for r in system.records] == ["y[1]", "y[2]"]


@pytest.mark.process
def test_validate_lists_only_the_ports_a_step_reads(fmu, tmp_path):
    import subprocess
    import sys

    _, path = fmu
    toml = tmp_path / "s.toml"
    toml.write_text(f'[run]\nstop = 1.0\nstep = 0.1\n[components.p]\nfmu = "{path}"\n[record]\ny = "p.y"\n')
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(toml)], capture_output=True,
                       text=True, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr
    assert r.stdout.rstrip().endswith("evaluation order: p.y"), r.stdout


# --- FMI 3 Binary -------------------------------------------------------------------------------
def _fmpy_binary_reference(path: str, bin_in: bytes, steps: int) -> list[bytes]:
    """bin_out at each communication point, driven through fmpy's own FMU3Slave (an independent loop)."""
    import fmpy
    from fmpy import read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(path)
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.enterInitializationMode()
    fmu.setBinary([60], [bin_in])
    fmu.exitInitializationMode()
    out = []
    for k in range(steps + 1):
        out.append(fmu.getBinary([61])[0])
        fmu.doStep(k * H, H)
    fmu.terminate()
    fmu.freeInstance()
    return out


def test_binary_ports_connect_record_and_set(tmp_path):
    """FMI 3 Binary: a parameter in hex, a connection, a set event, binary columns; checked against fmpy."""
    import cosim

    path = str(testfmus.types_fmu(3))
    comps = {"a": {"fmu": path, "parameters": {"bin_in": "0x0102"}}, "b": {"fmu": path}}
    con = [{"from": "a.bin_out", "to": "b.bin_in"}]
    ev = [{"time": 0.55, "action": "set", "target": "a.bin_in", "value": "ff00"}]
    rec = {"ain": "a.bin_in", "aout": "a.bin_out", "bout": "b.bin_out", "count": "a.count"}
    df = run(scenario(tmp_path / "run", comps, con, rec, ev))
    assert str(pq.read_schema(tmp_path / "run" / "signals.parquet").field("aout").type) == "binary"
    ref = _fmpy_binary_reference(path, b"\x01\x02", 5)
    assert list(df["aout"][:6]) == ref  # same samples, no one-step shift
    count = df["count"].to_numpy()
    after = df["time"].to_numpy() > 0.55
    for k, (ain, aout, bout) in enumerate(zip(df["ain"], df["aout"], df["bout"], strict=True)):
        want_in = b"\xff\x00" if after[k] else b"\x01\x02"
        assert ain == want_in and aout == want_in + bytes([count[k] % 256])
        assert bout == aout + bytes([count[k] % 256])  # b echoes what a sent in the same step
    signals = cosim.read_signals(tmp_path / "run")
    assert signals["aout"].iloc[0] == b"\x01\x02\x00"
    assert Path(cosim.report([tmp_path / "run"], tmp_path / "report")).exists()


@pytest.mark.parametrize(
    ("comps", "con", "match"),
    [
        ({"p": {"parameters": {"bin_in": "xyz"}}}, [],
         r"key 'parameters.bin_in': variable 'bin_in' is Binary, so the value must be hexadecimal digits"),
        ({"src": {}, "dst": {}}, [{"from": "src.bin_out", "to": "dst.u"}], r"Binary into Float64 is none"),
        ({"src": {}, "dst": {}}, [{"from": "src.label", "to": "dst.bin_in"}], r"String into Binary is none"),
        ({"src": {}, "dst": {}}, [{"from": "src.bin_out", "to": "dst.bin_in", "factor": 2.0}],
         r"a factor or offset applies to numbers"),
    ],
)
def test_binary_refusals(tmp_path, comps, con, match):
    path = str(testfmus.types_fmu(3))
    comps = {k: {"fmu": path, **v} for k, v in comps.items()}
    with pytest.raises(UserError, match=match):
        build_system(scenario(tmp_path, comps, con))


def test_binary_too_long_for_the_fmu_fails_validate(tmp_path):
    """The FMU refuses a 65-byte value: validate says so (exit 2 in the CLI), naming the FMU's message."""
    from cosim.engine.run import validate_scenario

    path = str(testfmus.types_fmu(3))
    comps = {"p": {"fmu": path, "parameters": {"bin_in": "00" * 65}}}
    sc = scenario(tmp_path, comps, record={"o": "p.bin_out"})
    with pytest.raises(UserError, match=r"bin_in takes at most 64 bytes, got 65"):
        validate_scenario(sc)
