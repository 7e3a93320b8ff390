"""FMU components: one FMI 2.0/3.0 FMU instance, Co-Simulation or Model-Exchange, through fmpy.

The master never calls fmpy's convenience wrappers in its loop.  An
``FMUComponent`` resolves value references once and exposes the raw ctypes
functions (``fmi2SetReal`` / ``fmi3SetFloat64``, ``fmi2GetReal`` /
``fmi3GetFloat64``, ``fmi2DoStep`` / ``fmi3DoStep``) and the instance handle,
so the compiled step plan (``cosim.engine.step.plan``) calls C directly.

The component composes parts with one job each, built from the model description
before any binary is loaded:

* ``ports.Ports``: scenario port names -> variables, array elements, types, dependencies;
* ``values.Values``: the scenario's values checked (type, shape, range, settability);
* ``steppers.CoSimulation`` / ``steppers.ModelExchange``: one selected from the kind, once
  (how a step is taken and what its statuses mean; CVode and events for Model Exchange);
* this module: loading and instantiation (extraction, fmpy, log, initialization), the probe,
  the component's own step and tolerance.
"""

from __future__ import annotations

import collections
import math
import shutil
from ctypes import c_uint, c_uint32
from pathlib import Path
from typing import Any

from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from cosim.engine.errors import SimulationError, UserError, printable
from cosim.engine.fmi import types
from cosim.engine.fmi.archive import ArchiveInfo, extract_checked
from cosim.engine.fmi.ports import Ports
from cosim.engine.fmi.shapes import flatten, n_states, shape_of, shape_text
from cosim.engine.fmi.steppers import (
    ME_ABS_SCALE,
    ME_MAX_EVENT_ITERATIONS,
    ME_RTOL,
    ME_TIME_TOL,
    CoSimulation,
    ModelExchange,
)
from cosim.engine.fmi.types import (
    FLOAT_TYPES,
    INT_RANGE,
    INT_TYPES,
    PORT_TYPES,
    REAL_TYPES,
    STATUS,
)
from cosim.engine.fmi.values import Values, hex_bytes

_LOG_LINES = 50


class FMUComponent:
    """One FMU in a system.

    Parameters
    ----------
    name
        Component name in the scenario.
    info
        The checked archive (``cosim.engine.fmi.archive.check_fmu_archive``).
    kind
        ``"cs"``, ``"me"`` or ``None`` (Co-Simulation if the archive has it, else Model-Exchange).
    inputs, outputs
        Port alias -> FMU variable name (how a scenario swaps plants with other variable names).
    parameters
        Variable name -> start value, applied before initialization.
    where
        "file: [components.x]" prefix for error messages.
    """

    def __init__(
        self,
        name: str,
        info: ArchiveInfo,
        kind: str | None = None,
        inputs: dict[str, str] | None = None,
        outputs: dict[str, str] | None = None,
        parameters: dict[str, Any] | None = None,
        where: str = "",
    ) -> None:
        self.name = name
        self.info = info
        self.md = info.model_description
        self.fmi3 = info.fmi_version.startswith("3")
        self.where = where or f"[components.{name}]"
        if kind is None:
            kind = info.kinds[0]
        if kind not in info.kinds:
            have = " and ".join(info.kinds)
            raise UserError(
                f"{self.where} key 'kind': FMU {str(info.path)!r} has no {kind.upper()} binary for "
                f"this platform (it offers {have}); remove 'kind' or set it to {info.kinds[0]!r}."
            )
        self.kind = kind
        #: how this FMU steps, chosen once from its kind (Co-Simulation or Model Exchange)
        self.stepper: CoSimulation | ModelExchange = (ModelExchange if kind == "me" else CoSimulation)(self)
        #: Model Exchange: event indicators (their sign changes are state events)
        self.nz = self.stepper.nz
        self.parameters = dict(parameters or {})
        self.values = Values(self.md, self.parameters, self.where)
        self.variables = self.values.variables
        # structural parameters first: the arrays' shapes follow their values (Configuration Mode)
        for pname, value in self.parameters.items():
            if pname in self.values.structural:
                self.values.check_settable(pname, value, f"parameters.{pname}", initial=True)
        #: variable name -> shape of each FMI 3 array variable, after the scenario's structural parameters
        self.shapes = self.values.shapes
        self.shapes.update(
            {v.name: self.values.shape(v) for v in self.md.modelVariables if getattr(v, "dimensions", None)}
        )
        self.log: collections.deque[str] = collections.deque(maxlen=_LOG_LINES)
        self.fmu = None
        self._unzip: Path | None = None
        self.vr_type = c_uint32 if self.fmi3 else c_uint
        #: own communication step (``resolve_step``): every ``every``-th master step, or ``substeps`` per step
        self.step: float | None = None
        self.every, self.substeps = 1, 1
        #: relative tolerance given to the FMU (``resolve_tolerance``) and where it comes from
        self.tolerance: float | None = None
        self.tolerance_from: str | None = None
        self.ports = Ports(self.md, self.shapes, inputs, outputs, self.where, self.vr_type)
        # the step plan and the system read these tables directly
        self.port_var, self.canon = self.ports.port_var, self.ports.canon
        self.whole, self.elem_index = self.ports.whole, self.ports.elem_index
        self.input_ports, self.output_ports = self.ports.input_ports, self.ports.output_ports
        for pname, value in self.parameters.items():
            if pname not in self.values.structural:
                self.values.check_settable(pname, value, f"parameters.{pname}", initial=True)

    # --- ports (cosim.engine.fmi.ports) ------------------------------------------------
    def expand(self, port: str, where: str = "", key: str = "") -> list[str]:
        """The element ports of ``port`` (``Ports.expand``)."""
        return self.ports.expand(port, where, key)

    def array_of(self, port: str) -> str | None:
        """The array variable an element port belongs to (None for a scalar port)."""
        return self.ports.array_of(port)

    def feedthrough(self, out_port: str) -> tuple[str, ...]:
        """Input ports whose current value the output ``out_port`` depends on (direct feedthrough)."""
        return self.ports.feedthrough(out_port)

    def is_real(self, port: str) -> bool:
        """Whether the port is an FMI 2 Real / FMI 3 Float64."""
        return self.ports.is_real(port)

    def port_type(self, port: str, where: str = "") -> str:
        """The port's FMI 3 type name (``Ports.port_type``)."""
        return self.ports.port_type(port, where)

    def unit(self, port: str) -> str | None:
        """The port's declared unit."""
        return self.ports.unit(port)

    def vr(self, port_or_var: str) -> int:
        """The value reference of a port or variable."""
        return self.ports.vr(port_or_var)

    def vr_array(self, ports: list[str]) -> Any:
        """The value references of ``ports`` as a ctypes array (``Ports.vr_array``)."""
        return self.ports.vr_array(ports)

    def whole_arrays(self, ports: list[str]) -> list[str]:
        """``ports`` with every array completed to all its elements (``Ports.whole_arrays``)."""
        return self.ports.whole_arrays(ports)

    def ctype(self, vtype: str) -> Any:
        """The C type of a value of ``vtype`` in this FMU's FMI version."""
        return types.ctype(self.fmi3, vtype)

    def fn_name(self, kind: str, vtype: str) -> str:
        """The FMI function that gets (``kind="get"``) or sets a value of ``vtype``."""
        return types.fn_name(self.fmi3, kind, vtype)

    def raw_fn(self, kind: str, vtype: str) -> Any:
        """The ctypes function of :meth:`fn_name` (after :meth:`instantiate`)."""
        return self.fmu._functions[self.fn_name(kind, vtype)]

    # --- values (cosim.engine.fmi.values) ----------------------------------------------
    def check_event_target(self, vname: str, value: Any, key: str, where: str = "") -> None:
        """A ``set`` event's value for port or variable ``vname`` (a whole array, not one element)."""
        if vname in self.elem_index:
            raise UserError(
                f"{where or self.where} key 'target': {vname!r} is one element of an array; a set event "
                f"sets the whole array {self.port_var[vname]!r} (its value a TOML array)."
            )
        var = self.port_var[self.whole[vname][0]] if vname in self.whole else self.port_var.get(vname, vname)
        self.values.check_settable(var, value, key, initial=False, where=where)

    def start_of(self, port: str) -> float | int | bool:
        """The value an unconnected element of an array input keeps (its parameter or start value)."""
        var = self.variables[self.port_var[port]]
        value = self.parameters.get(var.name)
        k = self.elem_index[port]
        if value is not None:
            x = self.values.flat_value(var, value, var.name, self.where)[k]
        else:
            starts = str(var.start).split() if var.start is not None else []
            x = starts[k] if k < len(starts) else "0"
        if var.type == "Boolean":
            return x in (True, "true", "1") if isinstance(x, str) else bool(x)
        return float(x) if var.type in REAL_TYPES or var.type == "Float32" else int(x)

    # --- the component's step and tolerance --------------------------------------------
    def resolve_step(self, h: float, step: float | None = None, span: float | None = None) -> str | None:
        """This FMU's own communication step (``[components.X] step``) against the master's ``h``.

        A whole multiple m of h: the FMU steps every m-th master step (``every = m``), its inputs and
        outputs held in between.  A whole divisor h/m: it takes m sub-steps per master step
        (``substeps = m``) with its inputs held.  Default: h, or the FMU's ``fixedInternalStepSize``
        when that is coarser than h (the returned one-line note says so).  Its step must be a whole
        multiple of ``fixedInternalStepSize``.  Anything else raises ``UserError`` naming both steps.
        """
        hi = self.stepper.fixed_internal_step()
        note = None
        what = "the component's step"
        if step is None:
            if hi is not None and hi > h * (1 + 1e-9):
                step, what = hi, "the FMU's fixedInternalStepSize (its default step)"
                note = (
                    f"{self.where}: stepped every {hi:g} s, the FMU's fixedInternalStepSize (master step "
                    f"{h:g} s; inputs and outputs held in between); set step = ... to choose"
                )
            else:
                step = h
        step = float(step)
        key = f"{self.where} key 'step'"
        if not step > 0:
            raise UserError(f"{key}: must be a positive number of seconds, got {step!r}.")
        ratio = step / h if step >= h else h / step
        m = round(ratio)
        if m < 1 or abs(m - ratio) > 1e-9 * ratio:
            raise UserError(
                f"{key}: {what} {step:g} s is neither a whole multiple nor a whole divisor "
                f"of the master step [run] step = {h:g} s; choose e.g. {max(1, m) * h:g} s or "
                f"{h / max(1, m):g} s."
            )
        every, substeps = (m, 1) if step >= h else (1, m)
        self.stepper.check_substeps(key, step, h, substeps)
        if span is not None and every > 1:
            n = span / step
            if abs(n - round(n)) > 1e-6 * max(1.0, n):
                raise UserError(
                    f"{key}: stop - start = {span:g} s is not a whole number of this component's steps "
                    f"of {step:g} s."
                )
        if hi is not None:
            k = round(step / hi)
            if k < 1 or abs(k * hi - step) > 1e-9 * step:
                raise UserError(
                    f"{self.where}: the FMU has a fixed internal step of {hi:g} s, so its communication "
                    f"step ({step:g} s; [run] step = {h:g} s) must be a whole multiple of it: set "
                    f"step = {max(1, k) * hi:g} on the component or choose another [run] step."
                )
        self.step, self.every, self.substeps = step, every, substeps
        return note

    def resolve_tolerance(self, given: Any = None, key: str = "") -> None:
        """The relative tolerance this FMU gets: ``given`` (``[components.X] tolerance`` or ``[run]
        tolerance``, named by ``key``), else the ``DefaultExperiment`` tolerance, else none.

        As ``fmpy.simulate_fmu``: with a tolerance, ``fmi2SetupExperiment`` /
        ``fmi3EnterInitializationMode`` get it with toleranceDefined = true, and it is CVode's
        relative tolerance for Model Exchange; without one toleranceDefined is false (the FMU's own
        default) and CVode uses ``ME_RTOL`` (tighter than fmpy's 1e-5: the paper's plants need it).
        """
        if given is not None:
            if isinstance(given, bool) or not isinstance(given, int | float) or not 0 < given < 1:
                raise UserError(f"{key}: the relative tolerance must be a number in (0, 1), got {given!r}.")
            self.tolerance, self.tolerance_from = float(given), key.rpartition(" key ")[0] or key
            return
        de = self.md.defaultExperiment
        tol = getattr(de, "tolerance", None) if de is not None else None
        if tol is not None and float(tol) > 0:
            self.tolerance, self.tolerance_from = float(tol), "DefaultExperiment"
        else:
            self.tolerance, self.tolerance_from = None, None

    @property
    def me_rtol(self) -> float:
        """CVode's relative tolerance for this (Model-Exchange) FMU."""
        return self.tolerance if self.tolerance is not None else ME_RTOL

    # --- stepping (cosim.engine.fmi.steppers) ------------------------------------------
    @property
    def do_step(self) -> Any:
        """The stepper's ``do_step(t, h) -> status`` (bound once by the plan: no extra call per step)."""
        return self.stepper.do_step

    @property
    def input_event(self) -> Any:
        """Model Exchange: the stepper's ``input_event(t) -> status`` after new inputs."""
        return self.stepper.input_event

    def discard_verdict(self) -> str | None:
        """Co-Simulation FMI 2 after ``fmi2Discard``: None if the FMU terminated, else the failure's words."""
        return self.stepper.discard_verdict()

    # --- life cycle ------------------------------------------------------------------
    def instantiate(self, start: float, stop: float, instance_name: str | None = None) -> None:
        """Extract, load, instantiate, apply parameters, initialize (ends in step or continuous-time mode)."""
        try:
            self._unzip = extract_checked(self.info)
            self._load(instance_name)
        except UserError:  # the archive is refused while extracting (a zip bomb): bad input, exit 2
            self.free()
            raise
        except Exception as exc:  # fmpy raises plain Exceptions (missing symbol, instantiate returned NULL)
            msg = self.last_log()
            fmu, self.fmu = self.fmu, None
            if fmu is not None and getattr(fmu, "dll", None) is not None:
                try:
                    fmu.freeLibrary()
                except Exception:
                    pass
            self.free()
            raise SimulationError(
                f"component {self.name!r}: cannot load or instantiate {str(self.info.path)!r}: {exc}{msg}"
            ) from None
        self._initialize(start)
        self._prepare_raw()

    def _load(self, instance_name: str | None) -> None:
        fmu = self.stepper.fmpy_class()(
            guid=self.md.guid,
            unzipDirectory=str(self._unzip),
            modelIdentifier=self.stepper.interface().modelIdentifier,
            instanceName=instance_name or self.name,
        )
        self.fmu = fmu
        if self.fmi3:

            def log3(env, status, category, message):
                self.log.append(f"[{STATUS.get(status, status)}] {_txt(message)}")

            fmu.instantiate(loggingOn=True, logMessage=log3)
        else:

            def log2(env, instance, status, category, message):
                self.log.append(f"[{STATUS.get(status, status)}] {_txt(message)}")

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(log2)
            from fmpy.fmi2 import defaultCallbacks

            cb.allocateMemory = defaultCallbacks.allocateMemory
            cb.freeMemory = defaultCallbacks.freeMemory
            self._callbacks = cb  # keep the ctypes callbacks alive as long as the instance
            fmu.instantiate(callbacks=cb, loggingOn=True)

    def _initialize(self, start: float) -> None:
        fmu = self.fmu
        try:
            if not self.fmi3:
                fmu.setupExperiment(tolerance=self.tolerance, startTime=start)
            structural = [n for n in self.parameters if n in self.values.structural]
            if structural:  # FMI 3 Configuration Mode: the dimensions follow these values
                fmu.enterConfigurationMode()
                for vname in structural:
                    self.set_value(vname, self.parameters[vname])
                fmu.exitConfigurationMode()
            for vname, value in self.parameters.items():
                if vname not in self.values.structural:
                    self.set_value(vname, value)
            if self.fmi3:
                fmu.enterInitializationMode(tolerance=self.tolerance, startTime=start)
            else:
                fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            self.stepper.start(start)
        except Exception as exc:
            msg = self.last_log()
            self.free()
            raise SimulationError(f"component {self.name!r}: initialization failed ({exc}){msg}") from None

    def set_value(self, vname: str, value: Any) -> None:
        """Set a variable by name through fmpy (start values and events, not the hot loop)."""
        if vname in self.whole:
            vname = self.port_var[self.whole[vname][0]]
        var = self.ports.var(vname)
        vr = [var.valueReference]
        # an array takes all its elements at once, row-major (fmi3Set* with nValues = its size)
        values = flatten(value) if var.name in self.shapes else [value]
        fmu = self.fmu
        if var.type in REAL_TYPES:
            (fmu.setFloat64 if self.fmi3 else fmu.setReal)(vr, [float(x) for x in values])
        elif var.type == "Float32":
            fmu.setFloat32(vr, [float(x) for x in values])
        elif var.type in INT_TYPES:
            setter = (
                getattr(fmu, f"set{var.type}")
                if self.fmi3 and var.type != "Enumeration"
                else (fmu.setInt64 if self.fmi3 else fmu.setInteger)
            )
            setter(vr, [int(x) for x in values])
        elif var.type == "Boolean":
            fmu.setBoolean(vr, [bool(x) for x in values])
        elif var.type == "String":
            fmu.setString(vr, [str(x) for x in values])
        elif var.type == "Binary":
            fmu.setBinary(vr, [x if isinstance(x, bytes) else hex_bytes(x) for x in values])
        self.stepper.after_set()  # a `set` event while running (Model Exchange: an event at once?)

    def _prepare_raw(self) -> None:
        f = self.fmu._functions
        if self.fmi3:
            self.raw_set, self.raw_get = f["fmi3SetFloat64"], f["fmi3GetFloat64"]
        else:
            self.raw_set, self.raw_get = f["fmi2SetReal"], f["fmi2GetReal"]
        self.stepper.bind(f)
        self.handle = self.fmu.component

    def probe(self, start: float, stop: float, h: float, ports: list[str]) -> None:
        """Instantiate a throw-away twin with this component's parameters, read ``ports`` once, one step.

        What ``cosim validate`` runs for each FMU (in a child process: see ``cosim.engine.run``): any
        failure a run would hit at its first step is raised here as ``UserError`` (exit 2).
        """
        twin = FMUComponent(self.name, self.info, self.kind, None, None, self.parameters, self.where)
        twin.ports, twin.port_var, twin.canon = self.ports, self.port_var, self.canon
        twin.tolerance = self.tolerance
        h = self.step or h
        try:
            twin.instantiate(start, stop, instance_name=f"{self.name}_probe")
            twin._probe_read(ports, start, self.where)
            s = twin.stepper.probe_step(start, h)  # the model ending the run there is a normal end
            if s > 1:
                raise UserError(
                    f"{self.where}: the FMU refuses the communication step [run] step = {h:g} s "
                    f"(fmiDoStep returned status {s}){twin.last_log()}. Choose a step size it accepts."
                )
            # the run checks every output after its first step: a non-finite one would fail it there
            twin._probe_read(ports, start + h, self.where)
        except SimulationError as exc:
            raise UserError(
                f"{self.where}: the FMU cannot be initialized with these parameters: {exc}"
            ) from None
        finally:
            twin.free()

    def _probe_read(self, ports: list[str], t: float, where: str) -> None:
        """Read each port once with its own FMI function; floats must be finite (the run's check)."""
        for port in ports:
            vtype = self.port_type(port)
            getter = getattr(self.fmu, "g" + self.fn_name("get", vtype)[5:])
            var = self.port_var.get(port, port)
            size = [math.prod(self.shapes[var])] if var in self.shapes else []  # an array: all elements
            try:
                values = getter([self.vr(port)], *size)
            except Exception as exc:
                raise UserError(
                    f"{where}: reading {port!r} ({vtype}) at t = {t:g} s fails: {exc}{self.last_log()}"
                ) from None
            bad = [v for v in values if not math.isfinite(v)] if vtype in FLOAT_TYPES else []
            if bad:  # an array names its first non-finite element's value
                raise UserError(
                    f"{where}: output {port!r} is {bad[0]} at t = {t:g} s; "
                    f"check the FMU's parameters and inputs{self.last_log()}."
                )

    def last_log(self) -> str:
        """The FMU's last log lines, for the end of an error message (empty if it logged nothing)."""
        if not self.log:
            return ""
        return "; the FMU logged: " + " | ".join(list(self.log)[-5:])

    def free(self) -> None:
        """Terminate and free the instance, unload the library, remove the extraction folder."""
        fmu, self.fmu = self.fmu, None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:
                pass  # after an error the FMU may refuse terminate; freeing is what matters
            try:
                fmu.freeInstance()
            except Exception:
                pass
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None


def capability(info: ArchiveInfo) -> list[str]:
    """Whether cosim runs the FMU as Co-Simulation and as Model Exchange, and if not, why (one line each)."""
    md = info.model_description
    clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
    out = []
    ifaces = (("cs", "Co-Simulation", md.coSimulation), ("me", "Model Exchange", md.modelExchange))
    for kind, label, iface in ifaces:
        if iface is None:
            why = "the FMU does not offer it"
        elif kind not in info.kinds:
            why = "no binary for this platform"
        elif clocks:
            why = f"it has Clock variables ({', '.join(clocks[:3])}), which cosim does not drive"
        else:
            why = ""
        out.append(f"{label}: {'yes' if not why else 'no, ' + why}")
    return out


def _txt(b: bytes | None) -> str:
    """An FMU's log text, its control characters escaped (it reaches terminals and run.json)."""
    return printable(b.decode("utf-8", "replace")) if b else ""


__all__ = [
    "FLOAT_TYPES", "INT_RANGE", "INT_TYPES", "ME_ABS_SCALE", "ME_MAX_EVENT_ITERATIONS", "ME_RTOL",
    "ME_TIME_TOL", "PORT_TYPES", "REAL_TYPES", "STATUS", "FMUComponent", "capability", "n_states",
    "shape_of", "shape_text",
]  # fmt: skip
