"""FMI 3 arrays (issue 12, item 2) on the project's own ArraySS test FMU (fmus/c/test_array_ss.c).

ArraySS is x' = A x + B u, y = C x + D u with structural parameters n, m, r (set in Configuration
Mode) and array parameters A[n,n], B[n,m], C[r,n], D[r,m], x0[n], array input u[m] and output
y[r], stepped by exact zero-order hold.  The runs go through ``run_scenario`` / the CLI and are
compared with ``fmpy.simulate_fmu`` (which sets array start values, but neither structural
parameters nor array inputs) and, for the rest, with an independent scipy ZOH computation.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import testfmus
from fmpy import simulate_fmu
from scipy.linalg import expm

from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

H, STOP = 0.01, 1.0
ST = testfmus.ARRAY_SS_START


@pytest.fixture(scope="module")
def fmu() -> str:
    return str(testfmus.array_ss_fmu())


def scenario(out: Path, components, connections=(), record=None, stop=STOP, h=H) -> Scenario:
    return Scenario.from_dict({
        "run": {"name": "arrays", "stop": stop, "step": h, "output": str(out)},
        "components": components, "connections": list(connections), "record": record or {},
    })


def run(sc: Scenario) -> pd.DataFrame:
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    return pd.read_parquet(res.out_dir / "signals.parquet")


def zoh(A, B, C, D, x0, u, h):
    """y_k = C x_k + D u_k, x_{k+1} = Ad x_k + Bd u_k with [[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] h)."""
    A, B, C, D = map(np.atleast_2d, (A, B, C, D))
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    Ad, Bd = E[:n, :n], E[:n, n:]
    x = np.array(x0, float)
    ys = []
    for uk in u:
        ys.append(C @ x + D @ uk)
        x = Ad @ x + Bd @ uk
    return np.array(ys)


def test_start_values_match_fmpy_sample_for_sample(fmu, tmp_path):
    """Default shapes (n = 3, m = 2, r = 2), array start values set by both masters."""
    params = {"u": [1.0, -0.5], "x0": [0.5, 0.0, -1.0], "D": [[0.0, 0.2], [0.1, 0.0]]}
    df = run(scenario(tmp_path, {"p": {"fmu": fmu, "parameters": params}}, record={"y": "p.y"}))
    flat = {k: [x for row in v for x in row] if isinstance(v[0], list) else v for k, v in params.items()}
    ref = simulate_fmu(fmu, stop_time=STOP, step_size=H, output_interval=H, output=["y"], start_values=flat)
    assert list(df.columns) == ["time", "y[1]", "y[2]"]
    schema = pq.read_schema(tmp_path / "signals.parquet")  # each element column keeps the FMU's unit
    assert schema.field("y[1]").metadata == {b"unit": b"rad"} == schema.field("y[2]").metadata
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])  # same grid, no one-step shift
    np.testing.assert_array_equal(df["y[1]"].to_numpy(), ref["y"][:, 0])
    np.testing.assert_array_equal(df["y[2]"].to_numpy(), ref["y"][:, 1])
    # and both are the exact ZOH response
    u = np.tile(params["u"], (len(df), 1))
    y = zoh(ST["A"], ST["B"], ST["C"], np.array(params["D"]), params["x0"], u, H)
    np.testing.assert_allclose(df[["y[1]", "y[2]"]].to_numpy(), y, rtol=1e-12, atol=1e-13)


def test_array_inputs_match_fmpy_sample_for_sample(fmu, tmp_path):
    """Two scalar sources into u[1], u[2]; fmpy is given the recorded u as an array input signal.

    With D = 0 the outputs agree bit for bit.  With feedthrough they differ by exactly D (u_k+1 - u_k):
    fmpy samples y at t_k+1 before it applies u(t_k+1); cosim's y(t_k+1) is C x_k+1 + D u_k+1."""
    d1 = {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 7.0, "v0": 0.0}}
    d2 = {"fmu": "Disturbance", "parameters": {"a_1": 0.5, "omega_1": 3.0, "phi_1": 1.0, "v0": 0.0}}
    cons = [{"from": "d1.d", "to": "p.u[1]"}, {"from": "d2.d", "to": "p.u[2]"}]
    for D in ([[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.1, 0.0]]):
        p = {"fmu": fmu, "parameters": {"D": D}}
        comps = {"d1": d1, "d2": d2, "p": p}
        df = run(scenario(tmp_path / str(D[1][0]), comps, cons, {"y": "p.y", "u": "p.u"}))
        u = df[["u[1]", "u[2]"]].to_numpy()
        sig = np.zeros(len(df), dtype=[("time", float), ("u", float, (2,))])
        sig["time"], sig["u"] = df["time"], u
        ref = simulate_fmu(fmu, stop_time=STOP, step_size=H, output_interval=H, output=["y"], input=sig,
                           start_values={"D": [x for row in D for x in row]})
        np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])
        y = df[["y[1]", "y[2]"]].to_numpy()
        if D[1][0] == 0.0:
            np.testing.assert_array_equal(y, ref["y"])
        else:
            lag = np.vstack([np.zeros((1, 2)), (np.array(D) @ np.diff(u, axis=0).T).T])
            np.testing.assert_allclose(y - ref["y"], lag, rtol=0, atol=1e-15)


def stable(n: int, m: int, r: int, seed: int):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)  # shift the eigenvalues left of -1
    return A, rng.normal(size=(n, m)), rng.normal(size=(r, n)), rng.normal(size=(r, m)), rng.normal(size=n)


def test_structural_parameters_size_the_arrays_elements_connected(fmu, tmp_path):
    """n = 5, m = 2, r = 3 set in Configuration Mode; scalar -> element inputs, element and whole records."""
    A, B, C, D, x0 = stable(5, 2, 3, seed=7)
    plant = {"fmu": fmu, "parameters": {"n": 5, "m": 2, "r": 3, "A": A.tolist(), "B": B.ravel().tolist(),
                                        "C": C.tolist(), "D": D.tolist(), "x0": x0.tolist()}}
    d1 = {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 7.0, "v0": 0.0}}
    d2 = {"fmu": "Disturbance", "parameters": {"a_1": 0.5, "omega_1": 3.0, "phi_1": 1.0, "v0": 0.0}}
    cons = [{"from": "d1.d", "to": "plant.u[1]"}, {"from": "d2.d", "to": "plant.u[2]"}]
    rec = {"y": "plant.y", "y2": "plant.y[2]", "u": "plant.u"}
    df = run(scenario(tmp_path, {"d1": d1, "d2": d2, "plant": plant}, cons, rec))
    assert list(df.columns) == ["time", "y[1]", "y[2]", "y[3]", "y2", "u[1]", "u[2]"]
    u = df[["u[1]", "u[2]"]].to_numpy()
    assert np.ptp(u[:, 0]) > 1.0 and np.ptp(u[:, 1]) > 0.5  # the inputs reach the array
    y = zoh(A, B, C, D, x0, u, H)
    np.testing.assert_allclose(df[["y[1]", "y[2]", "y[3]"]].to_numpy(), y, rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(df["y2"].to_numpy(), df["y[2]"].to_numpy())


def test_whole_array_connection_and_element_to_scalar(fmu, tmp_path):
    """first.y (r = 2) -> second.u (m = 2) whole; second.y[1] -> a Gain block (element -> scalar)."""
    A1, B1, C1, D1, x1 = stable(3, 2, 2, seed=1)
    A2, B2, C2, D2, x2 = stable(4, 2, 2, seed=2)

    def comp(A, B, C, D, x0):
        n, m = B.shape
        return {"fmu": fmu, "parameters": {"n": n, "m": m, "r": C.shape[0], "A": A.tolist(), "B": B.tolist(),
                                           "C": C.tolist(), "D": D.tolist(), "x0": x0.tolist()}}

    first = comp(A1, B1, C1, D1, x1)
    first["parameters"]["u"] = [1.0, -2.0]
    cons = [{"from": "first.y", "to": "second.u"}, {"from": "second.y[1]", "to": "g.in"}]
    comps = {"first": first, "second": comp(A2, B2, C2, D2, x2),
             "g": {"block": "Gain", "parameters": {"k": 2.0}}}
    df = run(scenario(tmp_path, comps, cons, {"y1": "first.y", "y2": "second.y", "g": "g.out"}))
    y1 = zoh(A1, B1, C1, D1, x1, np.tile([1.0, -2.0], (len(df), 1)), H)
    np.testing.assert_allclose(df[["y1[1]", "y1[2]"]].to_numpy(), y1, rtol=1e-11, atol=1e-12)
    y2 = zoh(A2, B2, C2, D2, x2, y1, H)
    np.testing.assert_allclose(df[["y2[1]", "y2[2]"]].to_numpy(), y2, rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(df["g"].to_numpy(), 2.0 * df["y2[1]"].to_numpy())


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True,
                          timeout=300)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.process
def test_wrong_shape_exits_2_naming_the_key_and_both_shapes(fmu, tmp_path):
    sc = write(tmp_path / "s.toml", f"""
[run]
stop = 0.1
step = 0.01
[components.plant]
fmu = "{fmu}"
parameters = {{ n = 2, A = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]] }}
[record]
y = "plant.y"
""")
    for cmd in ("validate", "run"):
        p = cli(cmd, str(sc))
        assert p.returncode == 2, p.stderr
        assert "parameters.A" in p.stderr and "[2x2]" in p.stderr and "[2x3]" in p.stderr, p.stderr
        assert "Traceback" not in p.stderr


@pytest.mark.process
@pytest.mark.parametrize("plant", ["BeamPlant19", "NominalPlant3"])
def test_array_ss_as_the_papers_plant_rejects_to_the_noise(fmu, tmp_path, plant):
    """Done means (issue 12): scenarios/paper_fig5.toml with the plant swapped for ArraySS, its A, B,
    C, D set in the scenario file (TOML arrays) to the cascade realization of the paper's 19th-order
    plant G = G0 (1 + Delta_m) (fmus.plants.beam_sections, which BeamPlant19 realizes) or of G0 itself
    (eq. (20), NominalPlant3), 10 s: steady RMS(y) <= 1.15 x noise RMS over [6.5, 10] s; the plant's
    output equals the built-in FMU's on the same input (both in the loop, fed by ctrl.u)."""
    import tomllib

    from cosim.controller.sections import cascade
    from cosim.fmus.plants import PLANTS
    from faults import write_toml

    from cosim.study.metrics import run_metrics

    g = cascade(PLANTS[plant]())  # series cascade of the small sections: well conditioned
    A, B, C, D = (np.asarray(x, float) for x in (g.A, g.B, g.C, g.D))
    n = A.shape[0]
    assert n == {"BeamPlant19": 19, "NominalPlant3": 3}[plant]
    assert np.max(np.abs(A)) < 1e6  # entries ~ the sections' frequencies, not polynomial coefficients
    repo = Path(__file__).resolve().parents[1]
    d = tomllib.loads((repo / "scenarios" / "paper_fig5.toml").read_text())
    d["run"].update(stop=10.0, output=str(tmp_path / "run"))
    d["components"]["plant"] = {"fmu": fmu, "parameters": {
        "n": n, "m": 1, "r": 1, "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist(),
        "x0": [0.0] * n}}
    d["components"]["ref"] = {"fmu": plant, "fmi_version": 2}
    for con in d["connections"]:
        if con["to"] == "plant.u":
            con["to"] = "plant.u"        # whole array of size m = 1 <- scalar
        if con["from"] == "plant.y":
            con["from"] = "plant.y[1]"   # one element -> scalar
    d["connections"].append({"from": "ctrl.u", "to": "ref.u"})
    d["record"].update(y_plant="plant.y", y_ref="ref.y")
    sc = write_toml(d, tmp_path / "fig5_arrayss.toml")
    with open(sc, "a") as fh:
        fh.write("[report]\nwindows = { before = [0.0, 5.0], transient = [5.0, 6.5], "
                 "steady = [6.5, 10.0] }\n")
    p = cli("run", str(sc))
    assert p.returncode == 0, p.stderr
    df = pd.read_parquet(tmp_path / "run" / "signals.parquet")
    assert df["time"].iloc[-1] == pytest.approx(10.0) and len(df) == 100_001
    m = run_metrics(tmp_path / "run")
    sel = m[(m["window"] == "steady") & (m["metric"] == "y_rms_over_noise")]
    ratio = float(sel["value"].iloc[0])
    # the same figure computed here from the columns
    w = (df["time"] >= 6.5) & (df["time"] < 10.0)
    mine = np.sqrt(np.mean(df["y"][w] ** 2)) / np.sqrt(np.mean(df["v"][w] ** 2))
    assert ratio == pytest.approx(mine, rel=1e-9)
    print(f"{plant} as ArraySS: steady RMS(y) / noise RMS = {ratio:.4f}")
    assert ratio <= 1.15, ratio
    before = df["time"] < 5.0
    assert np.sqrt(np.mean(df["y"][before] ** 2)) > 10 * np.sqrt(np.mean(df["v"][before] ** 2))  # it had work
    # the array plant and the built-in FMU realize the same model: same output on the same input
    y, yr = df["y_plant[1]"].to_numpy(), df["y_ref"].to_numpy()
    print(f"max |y_ArraySS - y_{plant}| = {np.max(np.abs(y - yr)):.3g} (max |y| {np.max(np.abs(yr)):.3g})"
          )
    assert np.max(np.abs(y - yr)) <= 1e-12 * np.max(np.abs(yr)), np.max(np.abs(y - yr))
    run_json = __import__("json").loads((tmp_path / "run" / "run.json").read_text())
    assert run_json["engine"] == "native", run_json.get("engine_note")  # arrays keep the C loop


BAD = [
    # (case, extra TOML, words the message must contain)
    ("wrong shape", 'parameters = { A = [1.0, 2.0] }\n[record]\ny = "p.y"',
     ["parameters.A", "[3x3]", "[2]"]),
    ("scalar for an array", 'parameters = { x0 = 1.0 }\n[record]\ny = "p.y"', ["parameters.x0", "[3]"]),
    ("structural 0", 'parameters = { n = 0 }\n[record]\ny = "p.y"', ["parameters.n", "at least 1"]),
    ("structural not an integer", 'parameters = { m = 1.5 }\n[record]\ny = "p.y"',
     ["parameters.m", "integer"]),
    ("structural above the FMU's bound", 'parameters = { r = 17 }\n[record]\ny = "p.y"',
     ["fmi3ExitConfigurationMode", "r = 17"]),
    ("element 0", '[record]\ny = "p.y[0]"', ["'y'", "y[0]", "1-based", "y[2]"]),
    ("element r + 1", 'parameters = { r = 3 }\n[record]\ny = "p.y[4]"', ["y[4]", "y[3]"]),
    ("connection size mismatch", '[components.q]\nfmu = "{fmu}"\nparameters = {{ m = 3 }}\n'
     '[[connections]]\nfrom = "p.y"\nto = "q.u"\n[record]\ny = "q.y"', ["#1", "2 element", "3"]),
    ("element set by an event", '[[events]]\ntime = 0.05\naction = "set"\ntarget = "p.u[1]"\nvalue = 1.0\n'
     '[record]\ny = "p.y"', ["[[events]] #1", "whole array"]),
]


@pytest.mark.process
@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_array_input_exits_2_in_validate_and_run(fmu, tmp_path, case):
    """validate says no (exit 2, a message naming the key) exactly where the run cannot start."""
    _, extra, words = case
    sc = write(tmp_path / "s.toml", f'[run]\nstop = 0.1\nstep = 0.01\noutput = "{tmp_path / "out"}"\n'
               f'[components.p]\nfmu = "{fmu}"\n' + extra.replace("{fmu}", fmu).replace("{{", "{")
               .replace("}}", "}") + "\n")
    for cmd in ("validate", "run"):
        p = cli(cmd, str(sc))
        assert p.returncode == 2, (cmd, p.stdout, p.stderr)
        assert "Traceback" not in p.stderr
        for w in words:
            assert w in p.stderr, (cmd, w, p.stderr)


def test_inspect_shows_structural_parameters_and_shapes(fmu):
    from cosim.commands.inspect import describe

    text = describe(Path(fmu))
    row = {ln.split()[0]: ln for ln in text.splitlines() if ln.startswith("  ") and ln.split()}
    assert "Float64[3x3](n,n)" in row["A"] and "[3x3] -1.0 2.0 0.0" in row["A"]
    assert "Float64[2x3](r,n)" in row["C"] and "Float64[2](r)" in row["y"]
    assert "structuralParameter" in row["n"]
    assert "structural parameters n = 3, m = 2, r = 2" in text and "Configuration Mode" in text
    verdict = text.splitlines()[-1]
    assert verdict.endswith("can run it as Co-Simulation: yes; Model Exchange: no, the FMU does not offer it")


ME_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Arr" instantiationToken="{x}">
  <ModelExchange modelIdentifier="Arr"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="3"/>
    <Float64 name="x" valueReference="2" causality="local" variability="continuous" initial="exact"
             start="0 0 0">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="der(x)" valueReference="3" causality="local" variability="continuous" derivative="2">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="z" valueReference="4" causality="local" variability="continuous" initial="exact" start="0">
      <Dimension start="2"/>
    </Float64>
    <Float64 name="der(z)" valueReference="5" causality="local" variability="continuous" derivative="4">
      <Dimension start="2"/>
    </Float64>
  </ModelVariables>
  <ModelStructure>
    <ContinuousStateDerivative valueReference="3"/>
    <ContinuousStateDerivative valueReference="5"/>
  </ModelStructure>
</fmiModelDescription>
"""


def test_continuous_states_follow_the_structural_parameters(tmp_path):
    """The ME state count (CVode's nx) is the derivatives' elements after the scenario's n."""
    from fmpy import read_model_description

    from cosim.engine.fmi.fmu import n_states

    (tmp_path / "modelDescription.xml").write_text(ME_MD)
    md = read_model_description(str(tmp_path / "modelDescription.xml"), validate=False)
    assert n_states(md) == 3 + 2
    assert n_states(md, {1: 7}) == 7 + 2


@pytest.mark.parametrize("schedule", ["gauss-seidel", "jacobi"])
def test_native_and_python_engines_agree_on_arrays(fmu, tmp_path, schedule):
    """a.y -> b.u whole: the C loop and the Python plan give the same bits, under both schedules."""
    frames = {}
    for engine in ("native", "python"):
        sc = Scenario.from_dict({
            "run": {"stop": 0.2, "step": H, "output": str(tmp_path / engine), "schedule": schedule,
                    "engine": engine},
            "components": {"a": {"fmu": fmu, "parameters": {"u": [1.0, 2.0]}}, "b": {"fmu": fmu}},
            "connections": [{"from": "a.y", "to": "b.u"}], "record": {"ya": "a.y", "ub": "b.u", "yb": "b.y"}})
        frames[engine] = run(sc)
        assert __import__("json").loads((tmp_path / engine / "run.json").read_text())["engine"] == engine
    pd.testing.assert_frame_equal(frames["native"], frames["python"], check_exact=True)
    df = frames["native"]
    # b's input over [t_k, t_k+1] is a's output at t_k; Jacobi: 0.0 before the first exchange at t_1
    first = 1 if schedule == "jacobi" else 0
    for k in (1, 2):
        np.testing.assert_array_equal(df[f"ub[{k}]"].to_numpy()[first:], df[f"ya[{k}]"].to_numpy()[first:])
    assert first == 0 or (df["ub[1]"].iloc[0] == 0.0 and df["ub[2]"].iloc[0] == 0.0)


def test_unconnected_element_of_an_array_input_keeps_its_start(fmu, tmp_path):
    """Only u[1] is connected: the array is set whole each step, u[2] at its scenario value 3.0."""
    d1 = {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 7.0, "v0": 0.0}}
    p = {"fmu": fmu, "parameters": {"u": [0.0, 3.0]}}
    df = run(scenario(tmp_path, {"d1": d1, "p": p}, [{"from": "d1.d", "to": "p.u[1]"}],
                      {"y": "p.y", "u1": "p.u[1]"}))
    u = np.column_stack([df["u1"].to_numpy(), np.full(len(df), 3.0)])
    y = zoh(ST["A"], ST["B"], ST["C"], ST["D"], ST["x0"], u, H)
    np.testing.assert_allclose(df[["y[1]", "y[2]"]].to_numpy(), y, rtol=1e-12, atol=1e-13)


def test_set_event_sets_a_whole_array_input(fmu, tmp_path):
    """[[events]] value = [1.0, 0.0] at t = 0.02 s on the unconnected u; a wrong size is the event's key."""
    p = {"fmu": fmu, "parameters": {"x0": [0.0, 0.0, 0.0]}}
    ev = {"time": 0.02, "action": "set", "target": "p.u", "value": [1.0, 0.0]}
    sc = Scenario.from_dict({"run": {"stop": 0.1, "step": H, "output": str(tmp_path / "r")},
                             "components": {"p": p}, "events": [ev], "record": {"y": "p.y"}})
    df = run(sc)
    u = np.where((df["time"].to_numpy() >= 0.02 - 1e-12)[:, None], [1.0, 0.0], [0.0, 0.0])
    y = zoh(ST["A"], ST["B"], ST["C"], ST["D"], [0.0, 0.0, 0.0], u, H)
    np.testing.assert_allclose(df[["y[1]", "y[2]"]].to_numpy(), y, rtol=1e-12, atol=1e-14)
    from cosim.engine.errors import UserError
    from cosim.engine.model.system import build_system

    run_table = {"stop": 0.1, "step": H, "output": str(tmp_path / "b")}
    bad = Scenario.from_dict({"run": run_table, "components": {"p": p}, "events": [{**ev, "value": [1.0]}],
                              "record": {"y": "p.y"}})
    with pytest.raises(UserError, match=r"\[\[events\]\] #1 key 'value'.*shape \[2\].*shape \[1\]"):
        build_system(bad)


@pytest.mark.process
def test_export_ssp_refuses_arrays_with_a_message(fmu, tmp_path):
    """SSP 1.0 has scalar connectors and parameter values: exit 2 naming the arrays, no traceback."""
    sc = write(tmp_path / "s.toml", f'[run]\nstop = 0.1\nstep = 0.01\n[components.p]\nfmu = "{fmu}"\n'
               'parameters = { u = [1.0, 2.0] }\n[record]\ny = "p.y"\n')
    p = cli("export-ssp", str(sc), str(tmp_path / "s.ssp"))
    assert p.returncode == 2 and "array variables (u, y" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "s.ssp").exists()
