"""Differential test of the two backends of the step plan (issue 21): bit-identical signals.

A seeded generator makes small random systems of our real FMUs (Disturbance, BeamPlant19,
NominalPlant3, Sum2; FMI 2 and 3) and blocks (Sum, Gain, Delay), wired at random with SSP
factor/offset, ``delay = true`` feedback, the Gauss-Seidel and the Jacobi schedule and
``record_every`` of 1 to 4.  Each system runs once through the Python backend (the generated
loop, ``cosim.engine.step.plan.Plan``) and once through the C loop (``cosim.engine.step.native_loop``), in
chunks of random lengths as the run loop calls them; every recorded value must be equal bit
for bit, and every system must run natively.  The shipped scenarios use none of Gain, Delay,
factor/offset, ``delay = true`` or ``record_every > 1``: this is their engine-against-engine test.

Breaking one backend on purpose shows the test can fail (done by hand, e.g. ``v = v - x->o``
for the offset in ``value()`` of ``cosim/engine/step/c/loop.c``: most seeds then fail).
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.engine.model.scenario import Scenario
from cosim.engine.model.system import build_system, ports
from cosim.engine.output.recorder import Recorder
from cosim.engine.step.instructions import Backend
from cosim.engine.step.native_loop import NativePlan
from cosim.engine.step.plan import Plan

SEEDS = 200
BATCH = 25

#: (kind, inputs, outputs) of the parts the generator draws from
FMUS = {
    "Disturbance": ((), ("d", "ds", "v")),
    "BeamPlant19": (("u",), ("y",)),
    "NominalPlant3": (("u",), ("y",)),
    "Sum2": (("in1", "in2"), ("out",)),
}


def _num(rng: random.Random, lo: float, hi: float) -> float:
    """A random double that is not a short decimal (so factor * x is rarely exact)."""
    return rng.uniform(lo, hi)


def random_system(seed: int) -> dict[str, Any]:
    """The scenario dict of random system ``seed``: 2 to 6 components, random wiring."""
    rng = random.Random(seed)
    jacobi = rng.random() < 0.3
    comps: dict[str, dict[str, Any]] = {}
    shape: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
    n_fmu = rng.randint(1, 3)
    n_block = rng.randint(1 if n_fmu > 1 else 2, 3)
    kinds = ["Disturbance"] + [rng.choice(list(FMUS)) for _ in range(n_fmu - 1)]
    for j, kind in enumerate(kinds):
        name = f"f{j}"
        c: dict[str, Any] = {"fmu": kind, "fmi_version": rng.choice((2, 3))}
        if kind == "Disturbance":
            c["parameters"] = {"a_1": _num(rng, 0.5, 2), "omega_1": _num(rng, 20, 80),
                               "phi_1": _num(rng, 0, 3), "v0": _num(rng, 0, 0.1), "seed": rng.randint(1, 99)}
        elif kind == "Sum2":
            c["parameters"] = {"k1": _num(rng, -2, 2), "k2": _num(rng, -2, 2)}
        comps[name] = c
        shape[name] = FMUS[kind]
    for j in range(n_block):
        name = f"b{j}"
        kind = rng.choice(("Sum", "Gain", "Delay"))
        if kind == "Sum":
            signs = [_num(rng, -2, 2) for _ in range(rng.randint(2, 3))]
            comps[name] = {"block": "Sum", "parameters": {"signs": signs}}
            shape[name] = (tuple(f"in{i + 1}" for i in range(len(signs))), ("out",))
        elif kind == "Gain":
            comps[name] = {"block": "Gain", "parameters": {"k": _num(rng, -3, 3)}}
            shape[name] = (("in",), ("out",))
        else:
            comps[name] = {"block": "Delay", "parameters": {"initial": _num(rng, -1, 1)}}
            shape[name] = (("in",), ("out",))
    order = list(comps)
    rng.shuffle(order)  # a connection against this order is feedback: delayed (Gauss-Seidel)
    rank = {n: i for i, n in enumerate(order)}
    outs = [(n, p) for n in comps for p in shape[n][1]]
    connections = []
    for n in comps:
        for p in shape[n][0]:
            if rng.random() < 0.15:
                continue  # an unconnected input reads 0.0 (a block) or its start value (an FMU)
            src = rng.choice([o for o in outs if o[0] != n])
            con: dict[str, Any] = {"from": f"{src[0]}.{src[1]}", "to": f"{n}.{p}"}
            if rng.random() < 0.5:
                con["factor"] = _num(rng, -2, 2)
            if rng.random() < 0.5:
                con["offset"] = _num(rng, -1, 1)
            if not jacobi and (rank[src[0]] >= rank[n] or rng.random() < 0.2):
                con["delay"] = True
            connections.append(con)
    record: dict[str, str] = {}
    for n in comps:
        ins, os_ = shape[n]
        for p in os_:
            record[f"{n}_{p}"] = f"{n}.{p}"
        for p in ins:
            if rng.random() < 0.5:  # a recorded input: its source through factor/offset (or the FMU's own)
                record[f"{n}_{p}_in"] = f"{n}.{p}"
    step = rng.choice((1e-3, 5e-4, 1e-4))
    n_steps = rng.randint(20, 60)
    run = {"start": rng.choice((0.0, 0.25)), "step": step, "record_every": rng.choice((1, 1, 2, 3, 4))}
    run["stop"] = run["start"] + n_steps * step
    if jacobi:
        run["schedule"] = "jacobi"
    return {"run": run, "components": comps, "connections": connections, "record": record}


def simulate(d: dict[str, Any], backend: type, tmp: Path, chunks: list[int]) -> np.ndarray:
    """Run ``d`` with ``backend`` (Plan or NativePlan) as the run loop does; the recorded rows."""
    tmp.mkdir(parents=True)
    sc = Scenario.from_dict(d)
    system = build_system(sc)
    run = sc.run
    n_total = int(round((run["stop"] - run["start"]) / run["step"]))
    rec = Recorder(tmp / "signals.parquet", list(sc.data["record"]), capacity=n_total + 1)
    try:
        for c in system.fmus().values():
            c.instantiate(run["start"], run["stop"])
        plan = backend(system, rec)
        assert plan.engine == ("native" if backend is NativePlan else "python")
        plan.bind()
        assert isinstance(plan, Backend)  # the one protocol of both backends
        r, n = 0, 0
        for size in chunks:  # chunk boundaries must not change results
            n1 = min(n_total, n + size)
            r = plan.run_steps(n, n1, r)
            n = n1
        r = plan.run_steps(n, n_total, r)
        if n_total % run["record_every"] == 0:
            r = plan.final_point(n_total, r)
        k = run["record_every"]
        assert r == -(-n_total // k) + (n_total % k == 0)  # the points n % k == 0 of 0 .. n_total
        plan.close()
        return rec.view[:, :r].copy()
    finally:
        system.free()
        rec.close()


def test_generator_covers_every_feature():
    """The generated systems use what the differential test is about (so a passing test means it)."""
    seen: set[str] = set()
    for seed in range(SEEDS):
        d = random_system(seed)
        kinds = {c.get("fmu") or c["block"] for c in d["components"].values()}
        seen |= kinds
        seen |= {f"fmi{c['fmi_version']}" for c in d["components"].values() if "fmu" in c}
        for con in d["connections"]:
            seen |= {k for k in ("factor", "offset", "delay") if k in con}
        seen.add(d["run"].get("schedule", "gauss-seidel"))
        if d["run"]["record_every"] > 1:
            seen.add("record_every")
    want = {*FMUS, "Sum", "Gain", "Delay", "fmi2", "fmi3", "factor", "offset", "delay", "jacobi",
            "gauss-seidel", "record_every"}
    assert want <= seen, want - seen


#: the fast tier runs the first FAST_SEEDS systems; `make test` all SEEDS
FAST_SEEDS = 50


@pytest.mark.parametrize("first", [pytest.param(f, marks=[pytest.mark.slow] if f >= FAST_SEEDS else [])
                                   for f in range(0, SEEDS, BATCH)])
def test_python_and_native_backends_agree_bit_for_bit(first, tmp_path):
    failures = []
    for seed in range(first, first + BATCH):
        d = random_system(seed)
        rng = random.Random(-seed)
        chunks = [rng.randint(1, 25) for _ in range(rng.randint(0, 3))]
        a = simulate(d, Plan, tmp_path / f"{seed}p", chunks)
        b = simulate(d, NativePlan, tmp_path / f"{seed}n", chunks)
        assert a.shape == b.shape and a.shape[1] > 0
        assert np.isfinite(a).all(), f"seed {seed}: the generator made a diverging system"
        if a.tobytes() != b.tobytes():
            bad = np.flatnonzero((a.view(np.uint64) != b.view(np.uint64)).any(axis=1))
            names = ["time", *d["record"]]
            failures.append(f"seed {seed}: columns {[names[j] for j in bad]} differ")
    assert not failures, "\n".join(failures)


def test_ports_of_the_generator_match_the_components():
    """The generator's port table is the components' real one (it must not wire ports that do not exist)."""
    d = random_system(0)
    d["components"] = {kind: {"fmu": kind} for kind in FMUS}
    d["connections"], d["record"] = [], {}
    system = build_system(Scenario.from_dict(d))
    try:
        for kind, (ins, outs) in FMUS.items():
            got_in, got_out = ports(system.components[kind])
            assert set(ins) <= set(got_in) and set(outs) <= set(got_out), kind
    finally:
        system.free()
