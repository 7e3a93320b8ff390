"""Blocks with a native form (issue 21): the documented capabilities of ``cosim.engine.model.blocks``.

- ``native_scalar()`` on a block that does not subclass ``ScalarBlock`` (duck-typed): it used to
  pass the native loop's check while the plan emitted the general block calls, and the run died
  with a ``KeyError`` traceback; now it runs natively, bit for bit as the Python engine, and a
  block whose shape does not fit ``native_scalar`` falls back with the reason in run.json.
- ``native_block()``: a vector block's C entry points ``void out(void *h, double t, double *y)``
  and ``void upd(void *h, const double *u)``, compiled here from a real C file.
"""

from __future__ import annotations

import ctypes
import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from cosim.controller import AdaptiveController
from cosim.controller.sections import cascade
from cosim.fmus.plants import nominal_sections

from cosim import _cbuild
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario


class DuckController:
    """The adaptive law (eqs. (16)-(18)) as a duck-typed block: ``native_scalar`` without ``ScalarBlock``."""

    inputs = ("y",)
    outputs = ("u",)
    feedthrough: dict = {}

    def __init__(self, h: float) -> None:
        self.ctrl = AdaptiveController(cascade(nominal_sections()), h, N=6, t_on=0.002)

    def output(self, t, u):
        return (self.ctrl.output(t),)

    def update(self, t, u):
        self.ctrl.update(t, u[0])

    def native_scalar(self):
        return self.ctrl.native_functions()


class DuckTwoInputs(DuckController):
    """``native_scalar`` on a block with two inputs: no native form, and run.json says why."""

    inputs = ("y", "w")

    def update(self, t, u):
        self.ctrl.update(t, u[0] + u[1])


def _run_both(d: dict, tmp_path: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    frames, doc = [], {}
    for engine in ("python", "native"):
        d["run"]["engine"] = engine
        res = run_scenario(Scenario.from_dict(json.loads(json.dumps(d))), tmp_path / engine)
        assert res.status == "ok", res.message
        frames.append(pd.read_parquet(tmp_path / engine / "signals.parquet"))
        doc = json.loads((tmp_path / engine / "run.json").read_text())
    return frames[0], frames[1], doc


def _loop(block: str, extra: dict | None = None) -> dict:
    return {
        "run": {"stop": 0.05, "step": 1e-3},
        "components": {"dist": {"fmu": "Disturbance",
                                "parameters": {"a_1": 1.0, "omega_1": 40.0, "v0": 0.01}},
                       "plant": {"fmu": "NominalPlant3"},
                       "meas": {"block": "Sum"},
                       "ctrl": {"block": block, **(extra or {})}},
        "connections": [{"from": "ctrl.u", "to": "plant.u"}, {"from": "plant.y", "to": "meas.in1"},
                        {"from": "dist.d", "to": "meas.in2"}, {"from": "meas.out", "to": "ctrl.y"}],
        "record": {"y": "meas.out", "u": "ctrl.u"},
    }


def test_duck_typed_native_scalar_runs_natively_bit_for_bit(tmp_path):
    a, b, doc = _run_both(_loop("test_native_forms:DuckController"), tmp_path)
    assert doc["engine"] == "native", doc.get("engine_note")
    assert a.equals(b)
    assert (a["u"].abs() > 0).any()  # the law acted (t_on = 2 ms): the comparison compares something


def test_native_scalar_on_a_block_of_another_shape_falls_back_with_the_reason(tmp_path):
    d = _loop("test_native_forms:DuckTwoInputs")
    d["connections"].append({"from": "dist.v", "to": "ctrl.w"})
    a, b, doc = _run_both(d, tmp_path)
    assert doc["engine"] == "python"
    assert "native_scalar() needs one input and one output" in doc["engine_note"], doc["engine_note"]
    assert "ctrl" in doc["engine_note"] and a.equals(b)


# --- native_block(): a vector block in C ---------------------------------------------------------
_VECTOR_C = r"""
#define EXPORT __attribute__((visibility("default")))
typedef struct { double s[2]; double a; } vb_t;
/* y0 = s0, y1 = s1 + a t;  s0 <- 0.5 s0 + u0 - u1, s1 <- u0 u1 */
EXPORT void vb_out(void *h, double t, double *y) { vb_t *b = h; y[0] = b->s[0]; y[1] = b->s[1] + b->a * t; }
EXPORT void vb_upd(void *h, const double *u)
{ vb_t *b = h; b->s[0] = 0.5 * b->s[0] + u[0] - u[1]; b->s[1] = u[0] * u[1]; }
"""


class _VB(ctypes.Structure):
    _fields_ = [("s", ctypes.c_double * 2), ("a", ctypes.c_double)]


def _vector_lib() -> ctypes.CDLL:
    d = Path(tempfile.gettempdir()) / "cosim-test-vector-block"
    d.mkdir(exist_ok=True)
    src = d / "vb.c"
    if not src.is_file() or src.read_text() != _VECTOR_C:
        src.write_text(_VECTOR_C)
    return ctypes.CDLL(str(_cbuild.shared_library("vb", [src], [d], d)))


class VectorBlock:
    """Two inputs, two outputs, no feedthrough; Python and C act on the same C state (``_VB``)."""

    inputs = ("u1", "u2")
    outputs = ("y1", "y2")
    feedthrough: dict = {}

    def __init__(self, a: float = 0.5) -> None:
        self.lib = _vector_lib()
        self.state = _VB((0.25, -0.5), a)
        self.y = (ctypes.c_double * 2)()
        self.u = (ctypes.c_double * 2)()

    def output(self, t, u):
        self.lib.vb_out(ctypes.byref(self.state), ctypes.c_double(t), self.y)
        return (self.y[0], self.y[1])

    def update(self, t, u):
        self.u[0], self.u[1] = u[0], u[1]
        self.lib.vb_upd(ctypes.byref(self.state), self.u)

    def native_block(self):
        addr = ctypes.cast
        return (addr(self.lib.vb_out, ctypes.c_void_p).value, addr(self.lib.vb_upd, ctypes.c_void_p).value,
                ctypes.addressof(self.state), 2, 2)


def test_vector_native_block_runs_natively_bit_for_bit_and_computes_its_law(tmp_path):
    d = {
        "run": {"stop": 0.04, "step": 1e-3},
        "components": {"dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 40.0}},
                       "vb": {"block": "test_native_forms:VectorBlock", "parameters": {"a": 0.75}},
                       "g": {"block": "Gain", "parameters": {"k": 3.0}}},
        "connections": [{"from": "dist.d", "to": "vb.u1", "factor": 2.0},
                        {"from": "vb.y2", "to": "g.in", "offset": 0.5},
                        {"from": "g.out", "to": "vb.u2"}],
        "record": {"d": "dist.d", "y1": "vb.y1", "y2": "vb.y2", "u2": "vb.u2"},
    }
    a, b, doc = _run_both(d, tmp_path)
    assert doc["engine"] == "native", doc.get("engine_note")
    assert a.equals(b)
    # the law of vb.c, computed independently from the recorded signals (numpy, the same IEEE
    # operations): y1' = 0.5 y1 + u1 - u2, y2' = u1 u2 + a t', with u1 = 2 d and u2 = 3 (y2 + 0.5)
    t, d_, y1, y2, u2 = (a[c].to_numpy() for c in ("time", "d", "y1", "y2", "u2"))
    u1 = 2.0 * d_
    assert np.array_equal(u2, 3.0 * (y2 + 0.5))
    assert np.array_equal(y1[1:], 0.5 * y1[:-1] + u1[:-1] - u2[:-1])
    assert np.array_equal(y2[1:], u1[:-1] * u2[:-1] + 0.75 * t[1:])
    assert y1[0] == 0.25 and y2[0] == -0.5
