"""Fig. 5's closed loop as an SSP of four FMUs: round trip, and fmpy's SSP simulator on the same file.

``cosim export-ssp scenarios/paper_fig5_fmu.toml`` writes plant, disturbance,
measurement sum (the Sum block as the Sum2 FMU) and the AdaptiveController FMU
as one system.  ``cosim run`` of the package reproduces the scenario's run bit
for bit over the whole 40 s.

fmpy's ``simulate_ssp`` runs the same file, with three differences of
convention, each stated and aligned or measured here:

1. time: fmpy accumulates ``t += h``, we compute ``t0 + n h``; with a dyadic
   step (h = 2^-13 s) both are exact, so the FMUs see the same times;
2. labels: fmpy's row at t holds the outputs after the step t -> t + h, and
   the Sum's output there is y(t) (its inputs are those of t): row n is our y
   at t_n for n >= 1 (row 0 is fmpy's zero start value);
3. schedule: fmpy is a Jacobi master (every input is the previous step's
   output, connections applied after all FMUs stepped); ours evaluates the
   outputs in feedthrough order within the step (Gauss-Seidel).  The plant
   (D = 1.7e-3) and the Sum feed through, so in fmpy's loop the controller sees
   y two steps late.  This cannot be aligned by relabelling: before the
   controller switches on (t < 5 s) the two agree bit for bit; after it they
   differ by the measured amount.  A plain fmpy master written here with both
   schedules shows that this is all there is: its Jacobi schedule reproduces
   ``simulate_ssp`` bit for bit, its Gauss-Seidel schedule our run bit for bit.

fmpy also ignores the SSD's parameter binding (the SSV): it is passed
explicitly with fmpy's own ``read_ssv`` (shown in test_ssp_export.py).
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv
from test_ssp_export import _run as _signals

from cosim.cli import main
from cosim.engine.model.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
FIG5 = ROOT / "scenarios" / "paper_fig5_fmu.toml"
H = 2.0**-13  # dyadic: fmpy's accumulated time is exact
T_ON = 5.0


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


@pytest.mark.slow
def test_fig5_round_trip_identical(tmp_path, capsys):
    """export-ssp of paper_fig5_fmu, then cosim run of the .ssp: every signal identical over the 40 s."""
    ssp = tmp_path / "fig5.ssp"
    assert main(["export-ssp", str(FIG5), str(ssp)]) == 0
    out = capsys.readouterr().out
    assert "4 FMU components (plant, dist, meas, ctrl)" in out and "4 connections" in out
    ssd = read_ssd(str(ssp), validate=True)
    assert [e.name for e in ssd.system.elements] == ["plant", "dist", "meas", "ctrl"]
    with zipfile.ZipFile(ssp) as z:
        assert "resources/Sum2.fmu" in z.namelist() and "resources/parameters.ssv" in z.namelist()
    ref = _signals(load_scenario(FIG5), tmp_path / "ref")
    back = _signals(load_scenario(ssp), tmp_path / "back")
    assert list(back.columns) == list(ref.columns)
    assert len(ref) == 400001
    pd.testing.assert_frame_equal(back, ref, check_exact=True)
    assert np.abs(ref["u"]).max() > 0 and ref["theta_norm"].iloc[-1] > 0  # the controller did act


def _plain_master(ssp: Path, work: Path, n_steps: int, jacobi: bool) -> np.ndarray:
    """y (the Sum's output) of the SSP's loop, stepped by a master written with plain fmpy calls.

    ``jacobi``: fmpy's simulate_ssp schedule (each FMU: set inputs from the previous step, doStep, get
    outputs; connections applied after all FMUs).  Otherwise ours: at t_n get the outputs in
    feedthrough order ctrl, plant (after its u), dist, meas (after in1, in2), set ctrl.y, record,
    then doStep every FMU.  Times are n h (exact for the dyadic h).
    """
    with zipfile.ZipFile(ssp) as z:
        z.extractall(work)
    ssd = read_ssd(str(ssp))
    pset = read_ssv(str(ssp), resource="resources/parameters.ssv")
    fmus, var = {}, {}
    for comp in ssd.system.elements:
        md = read_model_description(str(work / comp.source))
        unzip = work / f"unz_{comp.name}"
        with zipfile.ZipFile(work / comp.source) as z:
            z.extractall(unzip)
        f = FMU2Slave(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=comp.name,
        )
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        var[comp.name] = {v.name: v for v in md.modelVariables}
        for p in pset.parameters:
            c, _, name = p.name.partition(".")
            if c == comp.name:
                v = var[c][name]
                if v.type == "Real":
                    f.setReal([v.valueReference], [float(p.value)])
                else:
                    f.setInteger([v.valueReference], [int(p.value)])
        f.enterInitializationMode()
        f.exitInitializationMode()
        fmus[comp.name] = f
    cons = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]

    def vr(c, name):
        return [var[c][name].valueReference]

    y = np.empty(n_steps)
    held = {(b, bp): 0.0 for _, _, b, bp in cons}  # fmpy's connector values start at 0
    for n in range(n_steps):
        t = n * H
        if jacobi:
            out = {}
            for c, f in fmus.items():
                for _a, _ap, b, bp in cons:
                    if b == c:
                        f.setReal(vr(c, bp), [held[(b, bp)]])
                f.doStep(currentCommunicationPoint=t, communicationStepSize=H)
                for a, ap, _b, _bp in cons:
                    if a == c:
                        out[(a, ap)] = f.getReal(vr(a, ap))[0]
            for a, ap, b, bp in cons:
                held[(b, bp)] = out[(a, ap)]
            y[n] = out[("meas", "out")]
        else:
            u = fmus["ctrl"].getReal(vr("ctrl", "u"))[0]
            fmus["plant"].setReal(vr("plant", "u"), [u])
            yp = fmus["plant"].getReal(vr("plant", "y"))[0]
            d = fmus["dist"].getReal(vr("dist", "d"))[0]
            fmus["meas"].setReal(vr("meas", "in1") + vr("meas", "in2"), [yp, d])
            y[n] = fmus["meas"].getReal(vr("meas", "out"))[0]
            fmus["ctrl"].setReal(vr("ctrl", "y"), [y[n]])
            for f in fmus.values():
                f.doStep(currentCommunicationPoint=t, communicationStepSize=H)
    for f in fmus.values():
        f.terminate()
        f.freeInstance()
    return y


@pytest.mark.slow
def test_fmpy_simulate_ssp_runs_fig5(tmp_path, capsys):
    """simulate_ssp of the exported loop: bit-identical to ours while the schedules cannot differ
    (t < t_on), the measured Jacobi difference after; both schedules reproduced by a plain master."""
    stop = T_ON + 0.25
    n = round(stop / H)
    ssp = tmp_path / "fig5_dyadic.ssp"
    sets = ["--set", f"run.step={H!r}", "--set", f"ctrl.h={H!r}", "--set", f"run.stop={stop!r}"]
    assert main(["export-ssp", str(FIG5), str(ssp), *sets]) == 0
    pset = read_ssv(str(ssp), resource="resources/parameters.ssv")  # fmpy ignores the SSD's binding
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=H, parameter_set=pset)
    assert len(res) == n
    ours = _signals(load_scenario(ssp), tmp_path / "ours")["y"].to_numpy()
    t = np.arange(n) * H
    np.testing.assert_array_equal(res["time"], t)  # convention 1 aligned: the same times
    y_fmpy = res["meas.out"][1:]  # convention 2: row n is y(t_n)
    y_ours = ours[1:n]
    off = t[1:] < T_ON
    np.testing.assert_array_equal(y_fmpy[off], y_ours[off])
    diff = np.abs(y_fmpy - y_ours)[~off].max()
    assert 1e-3 < diff < 0.5  # convention 3: the Jacobi schedule's two-step loop delay (measured 0.09)
    # the plain master: Jacobi == fmpy's simulate_ssp, Gauss-Seidel == cosim, bit for bit
    jac = _plain_master(ssp, tmp_path / "jac", n, jacobi=True)
    np.testing.assert_array_equal(jac, res["meas.out"])
    gs = _plain_master(ssp, tmp_path / "gs", n, jacobi=False)
    np.testing.assert_array_equal(gs, ours[:n])
    shutil.rmtree(tmp_path / "jac")
    shutil.rmtree(tmp_path / "gs")
