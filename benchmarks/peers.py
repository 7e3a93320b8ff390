"""The same co-simulation loop driven by other masters, timed side by side.

Every driver steps the same FMUs (a plant with input ``u`` and output ``y``, and optionally a
disturbance FMU with output ``d``) at the same communication step ``h``, with the same controller
object between steps when one is given (``u = ctrl.output(t)``; ``ctrl.update(t, y + d)``, the
contract of ARCHITECTURE.md). Only the stepping loop is timed; loading, instantiation and
initialization are not. Nothing is recorded: the peers are measured as the floor they offer.

Both wall and process CPU time are taken; per-step figures use CPU time (see ``_since``).

Drivers (FMI 2.0 Co-Simulation only: libcosim reads no FMI 3.0):

``raw``
    (d) direct ctypes calls of ``fmi2SetReal`` / ``fmi2DoStep`` / ``fmi2GetReal`` on buffers
    allocated once: the floor for any master written in Python.
``fmpy``
    (a) fmpy's high-level ``FMU2Slave`` API: ``setReal([vr], [u])``, ``doStep(t, h)``, ``getReal([vr])``.
``libcosim``
    (b) the Open Simulation Platform's libcosim through libcosimpy: one ``execution.step()`` per
    communication step, the input through an override manipulator, the outputs through a
    last-value observer. Two ways: ``api="public"`` uses libcosimpy's classes as documented (they
    look up and re-type the C function on every call); ``api="c"`` calls the same libcosimc
    functions with prebound signatures and preallocated buffers, the fairest figure. libcosim
    steps its slaves on worker threads; ``pin=True`` confines the execution (and its threads,
    created with it) to one CPU, which removes the cross-core hand-off of every step.
``ecospy``
    (c) the Ecos C++ engine through ecospy: ``set_real("plant::u")``, ``step(1)``, ``get_real``;
    ``api="c"`` calls the same ecosc functions with prebound signatures and pre-encoded names.

libcosim and ecospy apply an input at the next step and report outputs computed at the end of
the last one, so in their loops the plant's direct feedthrough (D u) reaches ``y`` one step
later than in ``raw`` / ``fmpy`` / our master. The work per step is the same; the signals differ
by that one-step shift, so only ``raw`` and ``fmpy`` are compared value for value.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_int64, c_size_t, c_uint32, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import fmpy
from fmpy.fmi2 import FMU2Slave


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _since(t0: tuple[float, float]) -> tuple[float, float]:
    """(wall, process CPU) seconds since ``t0 = _now()``.

    CPU time is the figure the tables use: this machine's two cores are shared with other
    tenants, whose load shows in wall time but not in our process's CPU time.
    """
    return time.perf_counter() - t0[0], time.process_time() - t0[1]


class Controller(Protocol):
    """What the loops need of a controller (ARCHITECTURE.md, ``controller``)."""

    def output(self, t: float) -> float: ...

    def update(self, t: float, y: float) -> None: ...


@dataclass
class LoopSpec:
    """One system, as every peer will step it.

    Parameters
    ----------
    plant, dist
        FMI 2.0 Co-Simulation FMU files; ``dist`` may be None (plant alone).
    h, steps
        Communication step (s) and number of steps.
    make_controller
        Factory of a fresh controller per run, or None for an open loop: ``u = d`` (the
        disturbance output fed to the plant input, as a connection would) or ``u = 0`` without
        a disturbance FMU.
    dist_params
        Start values of the disturbance FMU's parameters (name -> float or int).
    """

    plant: Path
    h: float
    steps: int
    dist: Path | None = None
    make_controller: Callable[[], Controller] | None = None
    dist_params: dict[str, float | int] = field(default_factory=dict)
    plant_u: str = "u"
    plant_y: str = "y"
    dist_d: str = "d"

    @property
    def n_fmus(self) -> int:
        return 1 if self.dist is None else 2


@dataclass
class PeerResult:
    """Wall time of the stepping loop (s) and what it ended on (for cross-checks)."""

    peer: str
    how: str
    wall: float
    cpu: float
    steps: int
    n_fmus: int
    y_last: float
    y_sum: float

    @property
    def us_per_step(self) -> float:
        """Process CPU time per step (µs): what the loop costs, whatever else the host runs."""
        return self.cpu / self.steps * 1e6

    @property
    def wall_us_per_step(self) -> float:
        return self.wall / self.steps * 1e6

    @property
    def us_per_fmu_step(self) -> float:
        return self.us_per_step / self.n_fmus


@dataclass
class _Vars:
    """Value references of the FMU variables a loop touches."""

    u: int
    y: int
    d: int | None
    dist_real: dict[int, float]
    dist_int: dict[int, int]


def _vrs(spec: LoopSpec) -> _Vars:
    def table(path: Path) -> dict[str, Any]:
        md = fmpy.read_model_description(str(path))
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise ValueError(f"{path}: the peers drive FMI 2.0 Co-Simulation FMUs only")
        return {v.name: v for v in md.modelVariables}

    pv = table(spec.plant)
    dist_real: dict[int, float] = {}
    dist_int: dict[int, int] = {}
    d_vr = None
    if spec.dist is not None:
        dv = table(spec.dist)
        d_vr = dv[spec.dist_d].valueReference
        for name, value in spec.dist_params.items():
            var = dv[name]
            if var.type == "Real":
                dist_real[var.valueReference] = float(value)
            else:
                dist_int[var.valueReference] = int(value)
    return _Vars(pv[spec.plant_u].valueReference, pv[spec.plant_y].valueReference, d_vr, dist_real, dist_int)


@contextlib.contextmanager
def _fmpy_slaves(spec: LoopSpec, v: _Vars) -> Iterator[tuple[FMU2Slave, FMU2Slave | None]]:
    """Instantiated, initialized fmpy slaves of plant and disturbance; freed on exit."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_peers_"))
    slaves: list[FMU2Slave] = []
    try:
        for role, path in (("plant", spec.plant), ("dist", spec.dist)):
            if path is None:
                continue
            md = fmpy.read_model_description(str(path))
            unzip = fmpy.extract(str(path), unzipdir=str(tmp / role))
            s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            if role == "dist":
                if v.dist_real:
                    s.setReal(list(v.dist_real), list(v.dist_real.values()))
                if v.dist_int:
                    s.setInteger(list(v.dist_int), list(v.dist_int.values()))
            s.enterInitializationMode()
            s.exitInitializationMode()
            slaves.append(s)
        yield slaves[0], (slaves[1] if len(slaves) > 1 else None)
    finally:
        for s in slaves:
            with contextlib.suppress(Exception):
                s.terminate()
            with contextlib.suppress(Exception):
                s.freeInstance()
        shutil.rmtree(tmp, ignore_errors=True)


def _fmi2_calls(slave: FMU2Slave) -> tuple[Any, Any, Any]:
    """fmi2SetReal, fmi2GetReal, fmi2DoStep of a loaded slave, typed here (not fmpy's wrappers)."""
    lib = ctypes.CDLL(slave.dll._name)  # same dlopen handle, our own function objects
    set_real, get_real, do_step = lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep
    for f in (set_real, get_real):
        f.argtypes = [c_void_p, POINTER(c_uint32), c_size_t, POINTER(c_double)]
        f.restype = c_int
    do_step.argtypes = [c_void_p, c_double, c_double, c_int]
    do_step.restype = c_int
    return set_real, get_real, do_step


def run_raw(spec: LoopSpec) -> PeerResult:
    """(d) Raw ctypes loop on preallocated buffers: the floor of a Python master."""
    v = _vrs(spec)
    with _fmpy_slaves(spec, v) as (plant, dist):
        p_set, p_get, p_step = _fmi2_calls(plant)
        pc = c_void_p(plant.component)
        vu, vy = (c_uint32 * 1)(v.u), (c_uint32 * 1)(v.y)
        bu, by = (c_double * 1)(), (c_double * 1)()
        ctrl = spec.make_controller() if spec.make_controller else None
        h, n = spec.h, spec.steps
        y_sum = 0.0
        if dist is None:
            t0 = _now()
            for k in range(n):
                t = k * h
                if ctrl is not None:
                    bu[0] = ctrl.output(t)
                p_set(pc, vu, 1, bu)
                p_get(pc, vy, 1, by)
                y = by[0]
                if ctrl is not None:
                    ctrl.update(t, y)
                y_sum += y
                if p_step(pc, t, h, 1) != 0:
                    raise RuntimeError("plant fmi2DoStep failed")
            wall, cpu = _since(t0)
        else:
            _d_set, d_get, d_step = _fmi2_calls(dist)
            dc = c_void_p(dist.component)
            vd, bd = (c_uint32 * 1)(v.d), (c_double * 1)()
            t0 = _now()
            for k in range(n):
                t = k * h
                d_get(dc, vd, 1, bd)
                bu[0] = ctrl.output(t) if ctrl is not None else bd[0]
                p_set(pc, vu, 1, bu)
                p_get(pc, vy, 1, by)
                y = by[0] + bd[0]
                if ctrl is not None:
                    ctrl.update(t, y)
                y_sum += y
                if p_step(pc, t, h, 1) != 0 or d_step(dc, t, h, 1) != 0:
                    raise RuntimeError("fmi2DoStep failed")
            wall, cpu = _since(t0)
    return PeerResult("raw ctypes (d)", "fmi2SetReal/GetReal/DoStep via ctypes, buffers preallocated, "
                      "no recording", wall, cpu, n, spec.n_fmus, y, y_sum)


def run_fmpy(spec: LoopSpec) -> PeerResult:
    """(a) fmpy's high-level FMU2Slave API, one call per variable per step."""
    v = _vrs(spec)
    with _fmpy_slaves(spec, v) as (plant, dist):
        ctrl = spec.make_controller() if spec.make_controller else None
        h, n = spec.h, spec.steps
        ru, ry = [v.u], [v.y]
        rd = [v.d]
        y_sum = 0.0
        u = 0.0
        t0 = _now()
        for k in range(n):
            t = k * h
            d = dist.getReal(rd)[0] if dist is not None else 0.0
            u = ctrl.output(t) if ctrl is not None else d
            plant.setReal(ru, [u])
            y = plant.getReal(ry)[0] + d
            if ctrl is not None:
                ctrl.update(t, y)
            y_sum += y
            plant.doStep(t, h)
            if dist is not None:
                dist.doStep(t, h)
        wall, cpu = _since(t0)
    return PeerResult("fmpy FMU2Slave (a)", "FMU2Slave.setReal/getReal/doStep (high-level API)",
                      wall, cpu, n, spec.n_fmus, y, y_sum)


# --------------------------------------------------------------------------------------------- libcosim

def libcosim_available() -> str | None:
    """None if libcosimpy can be imported here, else the reason."""
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except Exception as exc:  # an ImportError or an OSError from loading libcosimc.so
        return f"libcosimpy not usable: {exc}"
    return None


@contextlib.contextmanager
def _pinned(pin: bool) -> Iterator[None]:
    """Confine this thread (and threads it starts) to one CPU for the block's duration."""
    if not pin or not hasattr(os, "sched_setaffinity"):
        yield
        return
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(old)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, old)


def run_libcosim(spec: LoopSpec, api: str = "c", pin: bool = True) -> PeerResult:
    """(b) libcosim via libcosimpy, one ``step()`` per communication step, controller in between."""
    from libcosimpy import CosimExecution as _ce
    from libcosimpy._internal import libcosimc
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    # FATAL: FMI Library reports a missing start on outputs whose initial is left at its default
    # ("calculated", which takes no start); the FMUs load and run regardless.
    log_output_level(CosimLogLevel.FATAL)
    v = _vrs(spec)
    h, n = spec.h, spec.steps
    step_ns = round(h * 1e9)
    if abs(step_ns * 1e-9 - h) > 1e-15:
        raise ValueError(f"libcosim needs h in whole nanoseconds, got {h}")
    with _pinned(pin):
        ex = _ce.CosimExecution.from_step_size(step_size=step_ns)
        plant = CosimLocalSlave(fmu_path=str(spec.plant), instance_name="plant")
        ip = ex.add_local_slave(local_slave=plant)
        dist_slave = None
        idist = -1
        if spec.dist is not None:
            dist_slave = CosimLocalSlave(fmu_path=str(spec.dist), instance_name="dist")
            idist = ex.add_local_slave(local_slave=dist_slave)
            for vr, val in v.dist_real.items():
                ex.real_initial_value(idist, vr, val)
            for vr, ival in v.dist_int.items():
                ex.integer_initial_value(idist, vr, ival)
        man = CosimManipulator.create_override()
        ex.add_manipulator(man)
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        ctrl = spec.make_controller() if spec.make_controller else None
        y_sum = 0.0
        y = 0.0
        u = 0.0
        if api == "public":
            how = ("libcosimpy classes: override manipulator slave_real_values, execution.step(), "
                   "last-value observer last_real_values")
            t0 = _now()
            d = 0.0
            for k in range(n):
                t = k * h
                u = ctrl.output(t) if ctrl is not None else d
                man.slave_real_values(ip, [v.u], [u])
                ex.step()
                y = obs.last_real_values(ip, [v.y])[0]
                if idist >= 0:
                    d = obs.last_real_values(idist, [v.d])[0]
                    y += d
                if ctrl is not None:
                    ctrl.update(t + h, y)
                y_sum += y
            wall, cpu = _since(t0)
        else:
            how = ("libcosimc C API via ctypes (prebound, buffers preallocated): "
                   "cosim_manipulator_slave_set_real, cosim_execution_step, cosim_observer_slave_get_real")
            lib = libcosimc()
            c_step = lib.cosim_execution_step
            c_step.argtypes, c_step.restype = [c_void_p, c_int64], c_int
            c_set = lib.cosim_manipulator_slave_set_real
            c_get = lib.cosim_observer_slave_get_real
            for f in (c_set, c_get):
                f.argtypes = [c_void_p, c_int, POINTER(c_uint32), c_size_t, POINTER(c_double)]
                f.restype = c_int
            # libcosimpy keeps its C pointers in name-mangled attributes and has no public accessor.
            exp = ctypes.cast(ex._CosimExecution__ptr, c_void_p)
            mp = ctypes.cast(man._CosimManipulator__ptr, c_void_p)
            op = ctypes.cast(obs._CosimObserver__ptr, c_void_p)
            vu, vy = (c_uint32 * 1)(v.u), (c_uint32 * 1)(v.y)
            vd = (c_uint32 * 1)(v.d if v.d is not None else 0)
            bu, by, bd = (c_double * 1)(), (c_double * 1)(), (c_double * 1)()
            t0 = _now()
            for k in range(n):
                t = k * h
                bu[0] = ctrl.output(t) if ctrl is not None else bd[0]
                c_set(mp, ip, vu, 1, bu)
                if c_step(exp, 1) != 0:
                    raise RuntimeError("cosim_execution_step failed")
                c_get(op, ip, vy, 1, by)
                y = by[0]
                if idist >= 0:
                    c_get(op, idist, vd, 1, bd)
                    y += bd[0]
                if ctrl is not None:
                    ctrl.update(t + h, y)
                y_sum += y
            wall, cpu = _since(t0)
        # Keep Python references alive until the execution is gone.
        del ex, man, obs, plant, dist_slave
    if pin:
        how += "; pinned to one CPU"
    else:
        how += "; not pinned (worker thread on the other core)"
    name = f"libcosim (b), {'C API' if api == 'c' else 'libcosimpy API'}, {'pinned' if pin else 'not pinned'}"
    return PeerResult(name, how, wall, cpu, n, spec.n_fmus, y, y_sum)


# --------------------------------------------------------------------------------------------- ecospy

def _preload_tbb() -> None:
    """ecosc links libtbb.so.12; the ``tbb`` wheel puts it in ``<prefix>/lib``, not on the loader path."""
    for prefix in (sys.prefix, sys.base_prefix):
        lib = Path(prefix) / "lib" / "libtbb.so.12"
        if lib.exists():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            return


def ecospy_available() -> str | None:
    """None if ecospy can be imported here, else the reason."""
    try:
        _preload_tbb()
        import ecospy  # noqa: F401
    except Exception as exc:
        return f"ecospy not usable: {exc}"
    return None


def run_ecospy(spec: LoopSpec, api: str = "c") -> PeerResult:
    """(c) Ecos via ecospy: ``set_real``, ``step(1)``, ``get_real`` per communication step."""
    _preload_tbb()
    from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
    from ecospy.lib import dll

    EcosLib.set_log_level("warn")
    _vrs(spec)  # the same name checks as the other peers, before ecos sees the FMUs
    h, n = spec.h, spec.steps
    ss = EcosSimulationStructure()
    ss.add_model("plant", str(spec.plant))
    params: dict[str, Any] = {}
    if spec.dist is not None:
        ss.add_model("dist", str(spec.dist))
        params = {f"dist::{k}": (float(val) if isinstance(val, float) else int(val))
                  for k, val in spec.dist_params.items()}
        if params:
            ss.add_parameter_set("init", params)
    sim = EcosSimulation(structure=ss, step_size=h)
    try:
        if not sim.init(parameter_set="init" if params else None):
            raise RuntimeError(f"ecos init failed: {EcosLib.get_last_error()}")
        ctrl = spec.make_controller() if spec.make_controller else None
        iu, iy, idd = f"plant::{spec.plant_u}", f"plant::{spec.plant_y}", f"dist::{spec.dist_d}"
        has_d = spec.dist is not None
        y_sum = 0.0
        y = 0.0
        u = 0.0
        if api == "public":
            how = "ecospy EcosSimulation.set_real / step(1) / get_real by 'instance::variable' name"
            t0 = _now()
            d = 0.0
            for k in range(n):
                t = k * h
                u = ctrl.output(t) if ctrl is not None else d
                sim.set_real(iu, u)
                sim.step(1)
                y = sim.get_real(iy)
                if has_d:
                    d = sim.get_real(idd)
                    y += d
                if ctrl is not None:
                    ctrl.update(t + h, y)
                y_sum += y
            wall, cpu = _since(t0)
        else:
            how = ("ecosc C API via ctypes (prebound, names pre-encoded): "
                   "ecos_simulation_set_real, ecos_simulation_step, ecos_simulation_get_real")
            c_set = dll.ecos_simulation_set_real
            c_set.argtypes, c_set.restype = [c_void_p, c_char_p, c_double], c_bool
            c_get = dll.ecos_simulation_get_real
            c_get.argtypes, c_get.restype = [c_void_p, c_char_p, POINTER(c_double)], c_bool
            c_step = dll.ecos_simulation_step
            c_step.argtypes, c_step.restype = [c_void_p, c_size_t], c_double
            p = sim.sim
            bu_name, by_name, bd_name = iu.encode(), iy.encode(), idd.encode()
            by, bd = c_double(), c_double()
            ry, rd = byref(by), byref(bd)
            t0 = _now()
            for k in range(n):
                t = k * h
                u = ctrl.output(t) if ctrl is not None else bd.value
                c_set(p, bu_name, u)
                c_step(p, 1)
                c_get(p, by_name, ry)
                y = by.value
                if has_d:
                    c_get(p, bd_name, rd)
                    y += bd.value
                if ctrl is not None:
                    ctrl.update(t + h, y)
                y_sum += y
            wall, cpu = _since(t0)
        with contextlib.suppress(Exception):
            sim.terminate()
    finally:
        sim.free()
        ss.free()
    name = f"ecospy (c), {'C API' if api == 'c' else 'ecospy API'}"
    return PeerResult(name, how, wall, cpu, n, spec.n_fmus, y, y_sum)


def run_all(spec: LoopSpec, quick: bool = False) -> list[PeerResult | tuple[str, str]]:
    """Every peer on ``spec``; a peer that cannot run here yields ``(name, reason)`` instead."""
    out: list[PeerResult | tuple[str, str]] = [run_raw(spec), run_fmpy(spec)]
    reason = libcosim_available()
    if reason is None:
        out.append(run_libcosim(spec, api="c", pin=True))
        if not quick:
            out.append(run_libcosim(spec, api="c", pin=False))
            out.append(run_libcosim(spec, api="public", pin=True))
    else:
        out.append(("libcosim (b)", reason))
    reason = ecospy_available()
    if reason is None:
        out.append(run_ecospy(spec, api="c"))
        if not quick:
            out.append(run_ecospy(spec, api="public"))
    else:
        out.append(("ecospy (c)", reason))
    return out
