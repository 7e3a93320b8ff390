"""FMU components: one FMI 2.0/3.0 FMU instance, Co-Simulation or Model-Exchange, through fmpy.

The master never calls fmpy's convenience wrappers in its loop.  An
``FMUComponent`` resolves value references once and exposes the raw ctypes
functions (``fmi2SetReal`` / ``fmi3SetFloat64``, ``fmi2GetReal`` /
``fmi3GetFloat64``, ``fmi2DoStep`` / ``fmi3DoStep``) and the instance handle,
so the compiled step plan (``cosim.engine.step.plan``) calls C directly.

Model-Exchange FMUs get a ``do_step(t, h)`` that integrates the FMU's
derivatives over one communication step with fmpy's CVode (BDF, error
controlled), inputs held constant (zero-order hold) over the step.

Events of Model-Exchange FMUs (FMI 2 and 3), handled inside ``do_step``, so an
event that falls inside a communication step [t, t + h] never moves the grid:

* **state events**: CVode's root finding on the FMU's event indicators stops the
  integration where an indicator changes sign; an indicator whose sign new inputs
  flipped (the step plan's sets, a ``set`` event) is an event at t, handled right
  after the set, before any output is read (``input_event``);
* **time events**: the ``nextEventTime`` of the last event iteration bounds the
  integration; within 1e-12 max(1, |t|) s of t + h it is handled at t + h;
* **step events**: ``completedIntegratorStep`` (called wherever an integration
  piece ends) asking for event mode.

At an event the inputs stay held (the values set at t), the FMU goes to event
mode, ``newDiscreteStates`` / ``updateDiscreteStates`` is repeated until it needs
no further update (the event iteration), back to continuous-time mode, and
CVode restarts from the FMU's states (new values if
``valuesOfContinuousStatesChanged``, new nominals); the integration resumes to
the next event or t + h.  Outputs are read at the communication points only
(not at the events).  ``terminateSimulation`` from an event iteration or
``completedIntegratorStep`` raises ``cosim.engine.errors.Terminated``: the run
ends with status ``"terminated"``, its rows up to t kept.
"""

from __future__ import annotations

import collections
import ctypes
import math
import re
import shutil
from ctypes import (
    byref,
    c_bool,
    c_char_p,
    c_double,
    c_float,
    c_int,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_uint,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
    c_void_p,
)
from pathlib import Path
from typing import Any

from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Model, FMU3Slave

from cosim.engine.errors import SimulationError, Terminated, UserError
from cosim.engine.fmi.archive import ArchiveInfo, extract_checked
from cosim.engine.model.suggest import did_you_mean

REAL_TYPES = ("Real", "Float64")
_INT_TYPES = (
    "Integer",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Enumeration",
)
#: FMI 2 type names fmpy reports -> the FMI 3 name cosim uses for every port type
_CANON = {"Real": "Float64", "Integer": "Int32"}
FLOAT_TYPES = ("Float64", "Float32")
INT_TYPES = _INT_TYPES
#: the types a port can have; Clock is refused with a reason (``port_type``)
PORT_TYPES = FLOAT_TYPES + INT_TYPES + ("Boolean", "String", "Binary")
#: C type of each port type in the FMI 3 API (Enumeration is read and written as Int64)
_CTYPES3 = {
    "Float64": c_double, "Float32": c_float, "Int8": c_int8, "UInt8": c_uint8, "Int16": c_int16,
    "UInt16": c_uint16, "Int32": c_int32, "UInt32": c_uint32, "Int64": c_int64, "UInt64": c_uint64,
    "Enumeration": c_int64, "Boolean": c_bool, "String": c_char_p, "Binary": c_void_p,
}  # fmt: skip
#: FMI 2: Real, Integer (also Enumeration), Boolean (an int), String
_CTYPES2 = {
    "Float64": c_double, "Int32": c_int32, "Enumeration": c_int32, "Boolean": c_int, "String": c_char_p,
}  # fmt: skip
#: value range of each integer type (FMI 2 Enumeration is an Integer, FMI 3's an Int64)
INT_RANGE = {
    "Int8": (-(2**7), 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-(2**15), 2**15 - 1),
    "UInt16": (0, 2**16 - 1), "Int32": (-(2**31), 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-(2**63), 2**63 - 1), "UInt64": (0, 2**64 - 1), "Enumeration": (-(2**63), 2**63 - 1),
}  # fmt: skip
_REFUSED_TYPES = {
    "Clock": "Clock variables activate model partitions (FMI 3 Scheduled Execution and clocked "
    "Co-Simulation), which cosim does not run: the master has no clock ticks to give or take",
}
STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_LOG_LINES = 50
#: Model-Exchange integration: CVode (BDF) relative tolerance, and abstol = nominal * ME_RTOL * ME_ABS_SCALE
ME_RTOL = 1e-10
ME_ABS_SCALE = 1e-4
#: an event iteration that needs more discrete-state updates than this is a modelling error (chattering)
ME_MAX_EVENT_ITERATIONS = 100
#: events (time events, integration pieces) this close to a communication point are at it, relative
#: to max(1 s, |t|): CVode cannot step across a gap of rounding size
ME_TIME_TOL = 1e-12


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
        #: Model Exchange: event indicators (their sign changes are state events)
        self.nz = int(self.md.numberOfEventIndicators or 0) if kind == "me" else 0
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.parameters = dict(parameters or {})
        # structural parameters first: the arrays' shapes follow their values (Configuration Mode)
        self.structural = {v.name for v in self.md.modelVariables if v.causality == "structuralParameter"}
        self.shapes: dict[str, tuple[int, ...]] = {}
        for pname in sorted(self.parameters, key=lambda n: n not in self.structural):
            if pname in self.structural:
                self._check_settable(pname, self.parameters[pname], f"parameters.{pname}", initial=True)
        #: variable name -> shape of each FMI 3 array variable, after the scenario's structural parameters
        self.shapes = {
            v.name: self._shape(v) for v in self.md.modelVariables if getattr(v, "dimensions", None)
        }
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

        in_vars = [v.name for v in self.md.modelVariables if v.causality == "input"]
        out_vars = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.port_var: dict[str, str] = {}  # port name (alias or variable name) -> variable name
        for n in in_vars + out_vars:
            self.port_var[n] = n
        #: an array port's element (``y[2]``, ``A[1,3]``) -> its 0-based row-major index in the array
        self.elem_index: dict[str, int] = {}
        #: array port name (alias or variable name) -> its element ports, row-major
        self.whole: dict[str, list[str]] = {}
        for table, mapping, allowed in (
            ("inputs", inputs or {}, in_vars),
            ("outputs", outputs or {}, out_vars),
        ):
            for alias, var in mapping.items():
                if var not in allowed:
                    raise UserError(
                        f"{self.where} key '{table}.{alias}': the FMU has no {table[:-1]} variable "
                        f"{var!r}{did_you_mean(var, allowed)}"
                    )
                self.port_var[alias] = var
        # one port per variable (its alias if it has one), so a variable is exchanged once per step;
        # ``canon`` maps every accepted name (alias or variable name) to that port
        alias_of: dict[str, str] = {}
        for alias, var in list((inputs or {}).items()) + list((outputs or {}).items()):
            alias_of.setdefault(var, alias)
        self.canon = {p: alias_of.get(v, v) for p, v in self.port_var.items()}
        # an array variable is exchanged as its elements, each one port (1-based, as FMI writes them)
        for p, v in list(self.port_var.items()):
            if v in self.shapes:
                del self.port_var[p]
                names = _element_names(p, self.shapes[v])
                self.whole[p] = [f"{self.canon[p]}{e[len(p):]}" for e in names]
                for k, e in enumerate(names):
                    self.port_var[e], self.elem_index[e] = v, k
                    self.canon[e] = self.whole[p][k]
                del self.canon[p]

        def expanded(vs: list[str]) -> tuple[str, ...]:
            out: list[str] = []
            for v in vs:
                p = alias_of.get(v, v)
                out += self.whole.get(p, [p])
            return tuple(out)

        self.input_ports = expanded(in_vars)
        self.output_ports = expanded(out_vars)
        # FMI ModelStructure: an output without a dependencies list depends on every input.
        deps: dict[str, set[str]] = {}
        for u in self.md.outputs:
            if u.dependencies is None:
                deps[u.variable.name] = set(in_vars)
            else:
                deps[u.variable.name] = {d.name for d in u.dependencies if d.causality == "input"}
        self._deps = deps
        for pname, value in self.parameters.items():
            if pname not in self.structural:
                self._check_settable(pname, value, f"parameters.{pname}", initial=True)

    def _structural_values(self) -> dict[int, int]:
        """Value reference -> the scenario's value of each structural parameter it sets."""
        given = self.parameters.items()
        return {self.variables[n].valueReference: v for n, v in given if n in self.structural}

    def _shape(self, var: Any) -> tuple[int, ...]:
        """``shape_of`` with the scenario's structural parameter values."""
        shape = shape_of(self.md, var, self._structural_values())
        for d, k in zip(var.dimensions, shape, strict=True):
            if k < 1:
                ref = self.md.modelVariables and next(
                    (v.name for v in self.md.modelVariables if v.valueReference == d.valueReference), None)
                key = f" key 'parameters.{ref}'" if d.start is None and ref in self.parameters else ""
                raise UserError(
                    f"{self.where}{key}: array variable {var.name!r} would have shape {_shape_str(shape)}; "
                    f"every dimension must be at least 1{f' ({ref} = {k})' if d.start is None else ''}."
                )
        return shape

    def expand(self, port: str, where: str = "", key: str = "") -> list[str]:
        """The element ports of ``port``: an array's all (row-major), an element or a scalar itself.

        An element outside the array (``y[0]``, ``y[r + 1]``) is a ``UserError`` naming ``key``.
        """
        if port in self.whole:
            return list(self.whole[port])
        m = _ELEMENT.match(port)
        if m and m["base"] in self.whole and port not in self.port_var:
            var = self.port_var[self.whole[m["base"]][0]]
            shape = self.shapes[var]
            raise UserError(
                f"{where or self.where} key {key!r}: {port!r} is not an element of array {m['base']!r} "
                f"of shape {_shape_str(shape)}: elements are 1-based, {m['base']}[1] .. "
                f"{m['base']}[{','.join(str(k) for k in shape)}]."
            )
        return [self.canon.get(port, port)]

    def array_of(self, port: str) -> str | None:
        """The array variable an element port belongs to (None for a scalar port)."""
        return self.port_var.get(port) if port in self.elem_index else None

    # --- structure -------------------------------------------------------------------
    def feedthrough(self, out_port: str) -> tuple[str, ...]:
        """Input ports whose current value the output ``out_port`` depends on (direct feedthrough)."""
        ins = self._deps.get(self.port_var[out_port], set())
        return tuple(p for p in self.input_ports if self.port_var[p] in ins)

    def is_real(self, port: str) -> bool:
        return self.variables[self.port_var[port]].type in REAL_TYPES

    def port_type(self, port: str, where: str = "") -> str:
        """The port's FMI 3 type name (FMI 2 Real/Integer as Float64/Int32); Clock, Binary arrays refused."""
        var = self.variables[self.port_var.get(port, port)]
        t = _CANON.get(var.type, var.type)
        if t in _REFUSED_TYPES:
            raise UserError(f"{where or self.where}: {port!r} is a {t} variable: {_REFUSED_TYPES[t]}.")
        if t == "String" and getattr(var, "dimensions", None):
            raise UserError(
                f"{where or self.where}: {port!r} is an element of a String array: cosim exchanges String "
                "scalars and numeric arrays (set a String array as a parameter instead)."
            )
        if t == "Binary" and getattr(var, "dimensions", None):
            raise UserError(
                f"{where or self.where}: {port!r} is an element of a Binary array: cosim exchanges Binary "
                "scalars only (each value has its own size)."
            )
        return t

    def ctype(self, vtype: str) -> Any:
        """The C type of a value of ``vtype`` in this FMU's FMI version."""
        return (_CTYPES3 if self.fmi3 else _CTYPES2)[vtype]

    def fn_name(self, kind: str, vtype: str) -> str:
        """The FMI function that gets (``kind="get"``) or sets a value of ``vtype``."""
        verb = "Get" if kind == "get" else "Set"
        if self.fmi3:
            return f"fmi3{verb}{'Int64' if vtype == 'Enumeration' else vtype}"
        suffix = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Integer"}.get(vtype, vtype)
        return f"fmi2{verb}{suffix}"

    def raw_fn(self, kind: str, vtype: str) -> Any:
        """The ctypes function of :meth:`fn_name` (after :meth:`instantiate`)."""
        return self.fmu._functions[self.fn_name(kind, vtype)]

    def unit(self, port: str) -> str | None:
        return getattr(self.variables[self.port_var.get(port, port)], "unit", None)

    def vr(self, port_or_var: str) -> int:
        return self.variables[self.port_var.get(port_or_var, port_or_var)].valueReference

    def _check_settable(self, vname: str, value: Any, key: str, initial: bool, where: str = "") -> None:
        where = where or self.where
        var = self.variables.get(vname)
        if var is None:
            raise UserError(
                f"{where} key {key!r}: the FMU has no variable {vname!r}"
                f"{did_you_mean(vname, list(self.variables))}"
            )
        if vname in self.shapes:  # an FMI 3 array: a TOML array, nested or flat (row-major)
            for k, x in enumerate(self._flat_value(var, value, key, where)):
                self._check_scalar(var, x, f"{key}[{k + 1}]", where)
        else:
            self._check_scalar(var, value, key, where)
        if initial:
            settable = var.causality in ("parameter", "input", "structuralParameter") or (
                var.variability != "constant"
                and var.initial in (None, "exact", "approx")
                and var.start is not None
            )
        else:
            settable = var.causality == "input" or (
                var.causality == "parameter" and var.variability == "tunable"
            )
        if not settable:
            when = "before the run" if initial else "during the run (needs an input or a tunable parameter)"
            raise UserError(
                f"{where} key {key!r}: variable {vname!r} (causality {var.causality}, variability "
                f"{var.variability}) cannot be set {when}."
            )

    def _flat_value(self, var: Any, value: Any, key: str, where: str) -> list[Any]:
        """An array parameter's value as its elements, row-major; a wrong shape names both shapes."""
        shape = self.shapes[var.name]
        dims = " x ".join(
            str(d.start) if d.start is not None else (d.variable.name if d.variable is not None else "?")
            for d in var.dimensions
        )

        def shape_of_value(x: Any) -> tuple[int, ...] | None:
            if not isinstance(x, list | tuple):
                return ()
            subs = [shape_of_value(e) for e in x]
            if not subs:
                return (0,)
            return (len(x), *subs[0]) if all(sh == subs[0] for sh in subs) and subs[0] is not None else None

        got = shape_of_value(value)
        n = math.prod(shape)
        if got == shape:
            flat = _flatten(value)
        elif got is not None and len(got) == 1 and got[0] == n:
            flat = list(value)
        else:
            what = "a ragged array" if got is None else (
                f"a scalar {value!r}" if got == () else f"an array of shape {_shape_str(got)}")
            raise UserError(
                f"{where} key {key!r}: variable {var.name!r} is a {var.type} array of shape "
                f"{_shape_str(shape)} ({dims}), got {what}; give a TOML array of that shape or its "
                f"{n} elements flat in row-major order."
            )
        return flat

    def _check_scalar(self, var: Any, value: Any, key: str, where: str) -> None:
        """One value (or array element) against the variable's type, range and enumeration items."""
        vname = var.name
        if var.type in REAL_TYPES or var.type == "Float32":
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            want = "a number"
        elif var.type in _INT_TYPES:
            ok = isinstance(value, int) and not isinstance(value, bool)
            want = "an integer"
        elif var.type == "Boolean":
            ok = isinstance(value, bool)
            want = "true or false"
        elif var.type == "String":
            ok = isinstance(value, str)
            want = "a string"
        elif var.type == "Binary":
            ok = isinstance(value, bytes) or (isinstance(value, str) and _hex_bytes(value) is not None)
            want = 'hexadecimal digits in a string, two per byte, as FMI writes Binary values (e.g. "cafe")'
        else:
            ok, want = False, f"a supported type (cosim sets numbers and booleans, not {var.type})"
        if not ok:
            raise UserError(
                f"{where} key {key!r}: variable {vname!r} is {var.type}, so the value must be "
                f"{want}, got {value!r}."
            )
        ct = _CANON.get(var.type, var.type)
        if ct in INT_RANGE and ct != "Enumeration":
            lo, hi = INT_RANGE[ct]
            if not lo <= value <= hi:
                raise UserError(
                    f"{where} key {key!r}: {value} is outside the range of {var.type} "
                    f"variable {vname!r} [{lo}, {hi}]."
                )
        if ct in INT_RANGE or var.type in REAL_TYPES or var.type == "Float32":
            _check_declared_range(var, value, f"{where} key {key!r}")
        dt = getattr(var, "declaredType", None)
        items = getattr(dt, "items", None) if var.type == "Enumeration" else None
        if items and value not in [int(it.value) for it in items]:
            named = ", ".join(f"{it.value} ({it.name})" for it in items)
            raise UserError(
                f"{where} key {key!r}: {value} is not an item of enumeration {dt.name!r} "
                f"of variable {vname!r}: one of {named}."
            )

    def check_event_target(self, vname: str, value: Any, key: str, where: str = "") -> None:
        if vname in self.elem_index:
            raise UserError(
                f"{where or self.where} key 'target': {vname!r} is one element of an array; a set event "
                f"sets the whole array {self.port_var[vname]!r} (its value a TOML array)."
            )
        var = self.port_var[self.whole[vname][0]] if vname in self.whole else self.port_var.get(vname, vname)
        self._check_settable(var, value, key, initial=False, where=where)

    def resolve_step(self, h: float, step: float | None = None, span: float | None = None) -> str | None:
        """This FMU's own communication step (``[components.X] step``) against the master's ``h``.

        A whole multiple m of h: the FMU steps every m-th master step (``every = m``), its inputs and
        outputs held in between.  A whole divisor h/m: it takes m sub-steps per master step
        (``substeps = m``) with its inputs held.  Default: h, or the FMU's ``fixedInternalStepSize``
        when that is coarser than h (the returned one-line note says so).  Its step must be a whole
        multiple of ``fixedInternalStepSize``.  Anything else raises ``UserError`` naming both steps.
        """
        cs = self.md.coSimulation if self.kind == "cs" else None
        fixed = getattr(cs, "fixedInternalStepSize", None) if cs is not None else None
        hi = float(fixed) if fixed else None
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
        if self.kind == "me" and substeps > 1:
            raise UserError(
                f"{key}: a Model-Exchange FMU is integrated by CVode with its own error-controlled steps; "
                f"a step {step:g} s finer than the master's {h:g} s means nothing for it (remove 'step')."
            )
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
        iface = self.md.coSimulation if self.kind == "cs" else self.md.modelExchange
        cls = {
            (False, "cs"): FMU2Slave,
            (False, "me"): FMU2Model,
            (True, "cs"): FMU3Slave,
            (True, "me"): FMU3Model,
        }[(self.fmi3, self.kind)]
        fmu = cls(
            guid=self.md.guid,
            unzipDirectory=str(self._unzip),
            modelIdentifier=iface.modelIdentifier,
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
            structural = [n for n in self.parameters if n in self.structural]
            if structural:  # FMI 3 Configuration Mode: the dimensions follow these values
                fmu.enterConfigurationMode()
                for vname in structural:
                    self.set_value(vname, self.parameters[vname])
                fmu.exitConfigurationMode()
            for vname, value in self.parameters.items():
                if vname not in self.structural:
                    self.set_value(vname, value)
            if self.fmi3:
                fmu.enterInitializationMode(tolerance=self.tolerance, startTime=start)
            else:
                fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            if self.kind == "me":
                self._init_me(start)
        except Exception as exc:
            msg = self.last_log()
            self.free()
            raise SimulationError(f"component {self.name!r}: initialization failed ({exc}){msg}") from None

    def set_value(self, vname: str, value: Any) -> None:
        """Set a variable by name through fmpy (start values and events, not the hot loop)."""
        if vname in self.whole:
            vname = self.port_var[self.whole[vname][0]]
        var = self.variables[self.port_var.get(vname, vname)]
        vr = [var.valueReference]
        # an array takes all its elements at once, row-major (fmi3Set* with nValues = its size)
        values = _flatten(value) if var.name in self.shapes else [value]
        fmu = self.fmu
        if var.type in REAL_TYPES:
            (fmu.setFloat64 if self.fmi3 else fmu.setReal)(vr, [float(x) for x in values])
        elif var.type == "Float32":
            fmu.setFloat32(vr, [float(x) for x in values])
        elif var.type in _INT_TYPES:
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
            fmu.setBinary(vr, [x if isinstance(x, bytes) else _hex_bytes(x) for x in values])
        if self.nz and getattr(self, "solver", None) is not None:  # a `set` event while running
            self._input_event(self.t_now)

    def _prepare_raw(self) -> None:
        f = self.fmu._functions
        if self.fmi3:
            self.raw_set, self.raw_get, self.raw_do = (
                f["fmi3SetFloat64"],
                f["fmi3GetFloat64"],
                f.get("fmi3DoStep"),
            )
            # fmi3DoStep's out-arguments, allocated once and passed by reference every step
            self.evt, self.term, self.early, self.last_t = c_bool(), c_bool(), c_bool(), c_double()
            self.do_args = (byref(self.evt), byref(self.term), byref(self.early), byref(self.last_t))
        else:
            self.raw_set, self.raw_get, self.raw_do = f["fmi2SetReal"], f["fmi2GetReal"], f.get("fmi2DoStep")
            self.do_args = ()
        self.handle = self.fmu.component

    def discard_verdict(self) -> str | None:
        """After an FMI 2 ``fmi2DoStep`` returned ``fmi2Discard``: None if the FMU asks to terminate.

        FMI 2.0.4 section 4.2.3: Discard with ``fmi2GetBooleanStatus(fmi2Terminated)`` true means the
        slave wants to end the simulation (the Reference FMU Stair does so), a normal end; Discard
        otherwise means it refused to complete the step.  pythonfmu's binaries answer Terminated
        true after every ``do_step`` that returned False, which their authors mean as an error, so
        for an FMU generated by PythonFMU a Discard stays a failure.  Returns the failure's words.
        """
        try:
            terminated = self.fmu.getBooleanStatus(3)  # fmi2Terminated
        except Exception as exc:  # the FMU does not answer (fmpy raises on a status other than OK)
            return (f"fmi2DoStep returned Discard: the FMU refused to complete the step (it does not "
                    f"answer fmi2GetBooleanStatus(fmi2Terminated): {exc})")
        if not terminated:
            return ("fmi2DoStep returned Discard: the FMU refused to complete the step "
                    "(fmi2GetBooleanStatus(fmi2Terminated) is false)")
        if str(self.md.generationTool or "").startswith("PythonFMU"):
            return ("fmi2DoStep returned Discard: the pythonfmu FMU's do_step returned False (pythonfmu "
                    "reports every failed step as Discard with fmi2Terminated; cosim treats it as a failure)")
        return None

    def probe(self, start: float, stop: float, h: float, ports: list[str]) -> None:
        """Instantiate a throw-away twin with this component's parameters, read ``ports`` once, one step.

        What ``cosim validate`` runs for each FMU (in a child process: see ``cosim.engine.run``): any
        failure a run would hit at its first step is raised here as ``UserError`` (exit 2).
        """
        twin = FMUComponent(self.name, self.info, self.kind, None, None, self.parameters, self.where)
        twin.port_var, twin.canon = self.port_var, self.canon
        twin.tolerance = self.tolerance
        h = self.step or h
        try:
            twin.instantiate(start, stop, instance_name=f"{self.name}_probe")
            twin._probe_read(ports, start, self.where)
            if twin.kind == "cs":
                args = (True, *twin.do_args) if twin.fmi3 else (1,)
                s = twin.raw_do(twin.handle, start, h, *args)
                if s == 2 and not twin.fmi3 and twin.discard_verdict() is None:
                    s = 0  # FMI 2 termination in the first step: a normal end, as in the run
            else:
                try:
                    s = twin.do_step(start, h)
                except Terminated:  # the model ends the run in its first step: a normal end
                    s = 0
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

    def vr_array(self, ports: list[str]) -> ctypes.Array:
        """The value references of ``ports``, an array's elements as its one value reference.

        The elements of an array must be listed all, in row-major order (``whole_arrays``): an FMI 3
        get/set of an array's value reference moves all its elements; ``len()`` of the result is
        then the call's nValueReferences, ``len(ports)`` its nValues.
        """
        vrs: list[int] = []
        k = 0
        while k < len(ports):
            p = ports[k]
            var = self.array_of(p)
            if var is not None:
                n = math.prod(self.shapes[var])
                if [self.elem_index.get(q) for q in ports[k : k + n]] != list(range(n)) or any(
                    self.port_var[q] != var for q in ports[k : k + n]
                ):
                    raise RuntimeError(f"{self.name}: array {var!r} not whole and in order: {ports}")
                k += n
            else:
                k += 1
            vrs.append(self.vr(p))
        arr = (self.vr_type * max(1, len(vrs)))()
        for i, v in enumerate(vrs):
            arr[i] = v
        return arr

    def whole_arrays(self, ports: list[str]) -> list[str]:
        """``ports`` with every array any element of which is listed completed to all its elements
        (in row-major order, where its first element was listed)."""
        out: list[str] = []
        done: set[str] = set()
        for p in ports:
            var = self.array_of(p)
            if var is None:
                out.append(p)
            elif var not in done:
                done.add(var)
                base = next(b for b, es in self.whole.items() if p in es)
                out += self.whole[base]
        return out

    def start_of(self, port: str) -> float | int | bool:
        """The value an unconnected element of an array input keeps (its parameter or start value)."""
        var = self.variables[self.port_var[port]]
        value = self.parameters.get(var.name)
        k = self.elem_index[port]
        if value is not None:
            x = self._flat_value(var, value, var.name, self.where)[k]
        else:
            starts = str(var.start).split() if var.start is not None else []
            x = starts[k] if k < len(starts) else "0"
        if var.type == "Boolean":
            return x in (True, "true", "1") if isinstance(x, str) else bool(x)
        return float(x) if var.type in REAL_TYPES or var.type == "Float32" else int(x)

    def last_log(self) -> str:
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

    # --- Model Exchange --------------------------------------------------------------
    def _init_me(self, start: float) -> None:
        from fmpy.sundials import CVodeSolver

        class _Solver(CVodeSolver):
            """fmpy's CVodeSolver, freed only if its constructor got as far as creating the solver."""

            def __del__(self) -> None:
                # an initialization that fails before CVodeCreate leaves no cvode_mem: fmpy's __del__
                # would print an AttributeError after cosim's own message
                if getattr(self, "cvode_mem", None) is not None:
                    super().__del__()

        fmu, md = self.fmu, self.md
        self.next_event: float | None = None  # nextEventTime of the last event iteration
        if self._event_iteration():
            raise RuntimeError("the model requested terminateSimulation during its initial event iteration")
        fmu.enterContinuousTimeMode()
        nx = n_states(md, self._structural_values())  # array states count with their dimensions
        self.nx = nx

        class _NoInput:
            @staticmethod
            def apply(t):
                return None

        get_dx = fmu.getContinuousStateDerivatives if self.fmi3 else fmu.getDerivatives

        def get_nominals(px, n):
            # CVodeSolver sets abstol = nominal * reltol; the plants' states are O(1e-3) with
            # O(100) output gains, so scale the absolute tolerance down (1e-14 * nominal by default).
            fmu.getNominalsOfContinuousStates(px, n)
            for j in range(n):
                px[j] *= ME_ABS_SCALE

        self.solver = _Solver(
            nx=nx,
            nz=self.nz,
            get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates,
            get_dx=get_dx,
            get_z=fmu.getEventIndicators,
            get_nominals=get_nominals,
            set_time=fmu.setTime,
            input=_NoInput(),
            startTime=start,
            relativeTolerance=self.me_rtol,
            maxNumSteps=100000,
        )
        self.t_now = start  # the FMU's time between steps (``set`` events happen there)
        if self.nz:  # the indicators at the end of the last step: their signs, to see input events
            self._z = (c_double * self.nz)()
            fmu.getEventIndicators(self._z, self.nz)
            self._z_end = [z > 0 for z in self._z]

    def _event_iteration(self) -> bool:
        """Update the discrete states until the FMU needs no further update (FMU in event mode).

        Keeps ``nextEventTime`` in ``self.next_event``; returns whether the FMU asked to terminate.
        """
        update = self.fmu.updateDiscreteStates if self.fmi3 else self.fmu.newDiscreteStates
        for _ in range(ME_MAX_EVENT_ITERATIONS):
            need, terminate, _nominals, _values, defined, t_next = update()
            if terminate:
                return True
            if not need:
                self.next_event = float(t_next) if defined else None
                return False
        raise RuntimeError(
            f"the event iteration did not converge: newDiscreteStatesNeeded after "
            f"{ME_MAX_EVENT_ITERATIONS} updates (a chattering model?)"
        )

    def _handle_event(self, t: float) -> None:
        """One event at t: event mode, the event iteration, continuous-time mode, CVode restarted at t.

        The restart re-reads the states and their nominals in any case, which is what
        ``valuesOfContinuousStatesChanged`` / ``nominalsOfContinuousStatesChanged`` ask for (and
        the derivatives may jump at any event, so a multistep method must not extrapolate across).
        """
        fmu = self.fmu
        fmu.enterEventMode()
        if self._event_iteration():
            raise Terminated(self.name, t)
        fmu.enterContinuousTimeMode()
        self.solver.reset(t)

    def do_step(self, t: float, h: float) -> int:
        """One communication step of a Model-Exchange FMU: inputs held (ZOH), CVode integrates t -> t+h,
        stopping at each event inside the step to handle it (see the module docstring)."""
        try:
            self._integrate(t, t + h)
        except Terminated:
            raise
        except Exception as exc:
            self.log.append(f"[Error] integration failed: {exc}")
            return 3
        return 0

    def input_event(self, t: float) -> int:
        """After new inputs at t (the step plan's sets, a ``set`` event): an indicator they moved
        across zero is an event at t, handled now, so that outputs read next are after it.

        Returns an FMI status like ``do_step`` (``Terminated`` propagates).
        """
        try:
            self._input_event(t)
        except Terminated:
            raise
        except Exception as exc:
            self.log.append(f"[Error] event at new inputs failed: {exc}")
            return 3
        return 0

    def _input_event(self, t: float) -> None:
        fmu = self.fmu
        fmu.getEventIndicators(self._z, self.nz)
        signs = [z > 0 for z in self._z]
        if signs != self._z_end:
            self._handle_event(t)
            fmu.getEventIndicators(self._z, self.nz)  # the event may move the indicators (hysteresis)
            signs = [z > 0 for z in self._z]
        self._z_end = signs

    def _integrate(self, t: float, end: float) -> None:
        fmu, solver = self.fmu, self.solver
        if self.nz:  # inputs set since the plan's check (typed ports through the executor)
            self._input_event(t)
        # the inputs jumped at t: restart the multistep method instead of extrapolating across the jump
        solver.reset(t)
        at_t = 0  # events in a row without time moving on
        tol = ME_TIME_TOL * max(1.0, abs(end))  # relative for long runs: a double's spacing grows with t
        while True:
            te = self.next_event
            if te is not None and te < t - tol:
                raise RuntimeError(f"the FMU's nextEventTime {te:.17g} s is before its time {t:.17g} s")
            timed = te is not None and te <= end + tol
            stop = te if timed and te < end - tol else end
            state_event, t0 = False, t
            if stop - t > tol:
                state_event, _, t = solver.step(t, stop)
            else:  # a gap of rounding size (a time event just before the communication point)
                t = max(stop, t)
            at_t = at_t + 1 if t - t0 <= tol else 0
            if at_t > ME_MAX_EVENT_ITERATIONS:
                raise RuntimeError(f"{at_t} events at t = {t:.17g} s without time moving on (chattering?)")
            fmu.setTime(t)
            step_event, terminate = fmu.completedIntegratorStep()
            if terminate:
                raise Terminated(self.name, t)
            if state_event or step_event or (timed and t >= stop - tol):
                self._handle_event(t)
            if t >= end - tol:
                break
        if t != end:
            fmu.setTime(end)
        self.t_now = end
        if self.nz:
            fmu.getEventIndicators(self._z, self.nz)
            self._z_end = [z > 0 for z in self._z]


def shape_of(md: Any, var: Any, structural: dict[int, int] | None = None) -> tuple[int, ...]:
    """The shape of an FMI 3 array variable from its Dimensions: a fixed start, or a structural
    parameter's value (``structural``: value reference -> the scenario's value) or start value."""
    by_vr = {v.valueReference: v for v in md.modelVariables}
    dims = []
    for d in getattr(var, "dimensions", None) or ():
        if d.start is not None:
            dims.append(int(d.start))
        elif structural and d.valueReference in structural:
            dims.append(int(structural[d.valueReference]))
        else:
            ref = d.variable or by_vr.get(d.valueReference)
            dims.append(int(ref.start) if ref is not None and ref.start is not None else 0)
    return tuple(dims)


_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>[0-9, ]*)\]$")


def _element_names(base: str, shape: tuple[int, ...]) -> list[str]:
    """``base[i]`` / ``base[i,j]`` for every element, 1-based, row-major."""
    import itertools

    return [f"{base}[{','.join(str(i + 1) for i in idx)}]" for idx in itertools.product(*map(range, shape))]


def _shape_str(shape: tuple[int, ...]) -> str:
    return "[" + "x".join(str(n) for n in shape) + "]"


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, list | tuple):
        return [x for e in value for x in _flatten(e)]
    return [value]


def shape_text(md: Any, var: Any) -> str:
    return "[" + "x".join(str(n) for n in shape_of(md, var)) + "]"


def n_states(md: Any, structural: dict[int, int] | None = None) -> int:
    """Number of continuous states: the derivatives' elements (an array derivative counts all of them,
    its shape after the ``structural`` parameter values, value reference -> value, if given)."""
    n = 0
    for d in md.derivatives:
        k = 1
        for m in shape_of(md, d.variable, structural):
            k *= m
        n += k
    return n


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


def _check_declared_range(var: Any, value: float | int, where: str) -> None:
    """Refuse a value outside the variable's declared ``min``/``max`` (``UserError``, exit 2)."""
    for attr, word in (("min", "below"), ("max", "above")):
        text = getattr(var, attr, None)
        if text is None:
            dt = getattr(var, "declaredType", None)
            text = getattr(dt, attr, None) if dt is not None else None
        if text is None:
            continue
        try:
            bound = float(text)
        except (TypeError, ValueError):
            continue
        if (value < bound) if attr == "min" else (value > bound):
            raise UserError(
                f"{where}: {value} is {word} its declared {attr} {text} (variable {var.name!r}); "
                f"choose a value within the FMU's range."
            )


def _hex_bytes(text: str) -> bytes | None:
    """The bytes of a Binary value written in hexadecimal (``"cafe"``, ``"0xCAFE"``); None if it is not."""
    digits = text[2:] if text[:2] in ("0x", "0X") else text
    try:
        return bytes.fromhex(digits) if " " not in digits else None
    except ValueError:
        return None


def _txt(b: bytes | None) -> str:
    return b.decode("utf-8", "replace") if b else ""
