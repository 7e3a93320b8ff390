"""How an FMU advances one communication step: a Co-Simulation or a Model-Exchange stepper.

``FMUComponent`` selects one stepper from the FMU's kind, once; everything that
differs between the two interfaces lives here: the fmpy class and interface
element, which step sizes make sense, what runs after initialization, the step
itself and what its statuses mean.

Co-Simulation: the FMU steps itself (``fmi2DoStep`` / ``fmi3DoStep``, called from C by
the step plan through ``raw_do``).  FMI 2 says "terminate" as ``fmi2Discard`` with
``fmi2GetBooleanStatus(fmi2Terminated)`` true (``discard_verdict``).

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

import math
from ctypes import byref, c_bool, c_double
from typing import Any

from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave

from cosim.engine.errors import Terminated, UserError
from cosim.engine.fmi.shapes import n_states

#: Model-Exchange integration: CVode (BDF) relative tolerance, and abstol = nominal * ME_RTOL * ME_ABS_SCALE
ME_RTOL = 1e-10
ME_ABS_SCALE = 1e-4
#: an event iteration that needs more discrete-state updates than this is a modelling error (chattering)
ME_MAX_EVENT_ITERATIONS = 100
#: events (time events, integration pieces) this close to a communication point are at it, relative
#: to max(1 s, |t|): CVode cannot step across a gap of rounding size
ME_TIME_TOL = 1e-12
#: Zeno behaviour (events accumulating at a point, as a bouncing mass without a resting condition):
#: this many events in a row, each gap at most ME_ZENO_RATIO of the one before (a geometric
#: approach, not a chirp's slowly shrinking gaps), the last under ME_ZENO_GAP of the step. The
#: bouncing mass with v_min = 0 passed as ok, falling through the floor after 45 bounces, when its
#: gaps fell below the integrator's resolution (issue 24 item 13); it is caught at bounce ~33.
ME_ZENO_EVENTS, ME_ZENO_RATIO, ME_ZENO_GAP = 10, 0.99, 1e-3



class CoSimulation:
    """The stepper of a Co-Simulation FMU: the FMU integrates itself in ``fmiDoStep``."""

    kind = "cs"
    nz = 0  # no event indicators: events stay inside the FMU

    def __init__(self, c: Any) -> None:  # c: the FMUComponent it steps (no import: no cycle)
        self.c = c

    def interface(self) -> Any:
        """The model description's ``CoSimulation`` element."""
        return self.c.md.coSimulation

    def fmpy_class(self) -> type:
        """fmpy's slave class for this FMU: FMU2Slave or FMU3Slave."""
        return FMU3Slave if self.c.fmi3 else FMU2Slave

    def fixed_internal_step(self) -> float | None:
        """The FMU's ``fixedInternalStepSize`` (FMI 3), None if it has none."""
        fixed = getattr(self.c.md.coSimulation, "fixedInternalStepSize", None)
        return float(fixed) if fixed else None

    def check_substeps(self, key: str, step: float, h: float, substeps: int) -> None:
        """Sub-steps of the master step are what a Co-Simulation FMU is stepped with: any is fine."""

    def start(self, start: float) -> None:
        """Nothing after initialization: the FMU is in step mode."""

    def bind(self, functions: dict[str, Any]) -> None:
        """The raw ``fmiDoStep`` and its out-arguments (FMI 3), allocated once for every step."""
        c = self.c
        if c.fmi3:
            c.raw_do = functions.get("fmi3DoStep")
            c.evt, c.term, c.early, c.last_t = c_bool(), c_bool(), c_bool(), c_double()
            c.do_args = (byref(c.evt), byref(c.term), byref(c.early), byref(c.last_t))
        else:
            c.raw_do, c.do_args = functions.get("fmi2DoStep"), ()

    def after_set(self) -> None:
        """A value set while running needs nothing more: the next ``fmiDoStep`` takes it."""

    def do_step(self, t: float, h: float) -> int:
        """One ``fmiDoStep`` from t over h through the raw function; its FMI status."""
        c = self.c
        args = (True, *c.do_args) if c.fmi3 else (1,)
        return c.raw_do(c.handle, t, h, *args)

    def probe_step(self, t: float, h: float) -> int:
        """The first step as ``cosim validate`` takes it: FMI 2 termination counts as OK, as in a run."""
        s = self.do_step(t, h)
        if s == 2 and not self.c.fmi3 and self.discard_verdict() is None:
            s = 0
        return s

    def discard_verdict(self) -> str | None:
        """After an FMI 2 ``fmi2DoStep`` returned ``fmi2Discard``: None if the FMU asks to terminate.

        FMI 2.0.4 section 4.2.3: Discard with ``fmi2GetBooleanStatus(fmi2Terminated)`` true means the
        slave wants to end the simulation (the Reference FMU Stair does so), a normal end; Discard
        otherwise means it refused to complete the step.  pythonfmu's binaries answer Terminated
        true after every ``do_step`` that returned False, which their authors mean as an error, so
        for an FMU generated by PythonFMU a Discard stays a failure.  Returns the failure's words.
        """
        c = self.c
        try:
            terminated = c.fmu.getBooleanStatus(3)  # fmi2Terminated
        except Exception as exc:  # the FMU does not answer (fmpy raises on a status other than OK)
            return (f"fmi2DoStep returned Discard: the FMU refused to complete the step (it does not "
                    f"answer fmi2GetBooleanStatus(fmi2Terminated): {exc})")
        if not terminated:
            return ("fmi2DoStep returned Discard: the FMU refused to complete the step "
                    "(fmi2GetBooleanStatus(fmi2Terminated) is false)")
        if str(c.md.generationTool or "").startswith("PythonFMU"):
            return ("fmi2DoStep returned Discard: the pythonfmu FMU's do_step returned False (pythonfmu "
                    "reports every failed step as Discard with fmi2Terminated; cosim treats it as a failure)")
        return None


class ModelExchange:
    """The stepper of a Model-Exchange FMU: CVode integrates its derivatives, events handled in the step."""

    kind = "me"

    def __init__(self, c: Any) -> None:  # c: the FMUComponent it steps (no import: no cycle)
        self.c = c
        #: event indicators (their sign changes are state events)
        self.nz = int(c.md.numberOfEventIndicators or 0)
        self.solver: Any = None

    def interface(self) -> Any:
        """The model description's ``ModelExchange`` element."""
        return self.c.md.modelExchange

    def fmpy_class(self) -> type:
        """fmpy's model class for this FMU: FMU2Model or FMU3Model."""
        return FMU3Model if self.c.fmi3 else FMU2Model

    def fixed_internal_step(self) -> float | None:
        """None: a Model-Exchange FMU has no internal step (the master integrates it)."""
        return None

    def check_substeps(self, key: str, step: float, h: float, substeps: int) -> None:
        """A step finer than the master's means nothing for CVode's own error-controlled steps."""
        if substeps > 1:
            raise UserError(
                f"{key}: a Model-Exchange FMU is integrated by CVode with its own error-controlled steps; "
                f"a step {step:g} s finer than the master's {h:g} s means nothing for it (remove 'step')."
            )

    def bind(self, functions: dict[str, Any]) -> None:
        """No raw step function: the plan calls :meth:`do_step`."""
        self.c.raw_do, self.c.do_args = None, ()

    def after_set(self) -> None:
        """A ``set`` event while running: an indicator the new value moved across zero is an event now."""
        if self.nz and self.solver is not None:
            self._input_event(self.t_now)

    def probe_step(self, t: float, h: float) -> int:
        """The first step as ``cosim validate`` takes it: the model ending the run there is a normal end."""
        try:
            return self.do_step(t, h)
        except Terminated:
            return 0

    def start(self, start: float) -> None:
        """After initialization: the initial event iteration, continuous-time mode, CVode set up."""
        from fmpy.sundials import CVodeSolver

        class _Solver(CVodeSolver):
            """fmpy's CVodeSolver, freed only if its constructor got as far as creating the solver."""

            def __del__(self) -> None:
                # an initialization that fails before CVodeCreate leaves no cvode_mem: fmpy's __del__
                # would print an AttributeError after cosim's own message
                if getattr(self, "cvode_mem", None) is not None:
                    super().__del__()

        c = self.c
        fmu, md = c.fmu, c.md
        self.next_event: float | None = None  # nextEventTime of the last event iteration
        if self._event_iteration():
            raise RuntimeError("the model requested terminateSimulation during its initial event iteration")
        fmu.enterContinuousTimeMode()
        nx = n_states(md, c.values.structural_values())  # array states count with their dimensions
        self.nx = nx

        class _NoInput:
            @staticmethod
            def apply(t):
                return None

        get_dx = fmu.getContinuousStateDerivatives if c.fmi3 else fmu.getDerivatives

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
            relativeTolerance=c.me_rtol,
            maxNumSteps=100000,
        )
        self.t_now = start  # the FMU's time between steps (``set`` events happen there)
        # the last event's time, the gap before it, and how many gaps in a row shrank (Zeno check)
        self._event_t, self._gap, self._shrinking = -math.inf, math.inf, 0
        if self.nz:  # the indicators at the end of the last step: their signs, to see input events
            self._z = (c_double * self.nz)()
            fmu.getEventIndicators(self._z, self.nz)
            self._z_end = [z > 0 for z in self._z]

    def _event_iteration(self) -> bool:
        """Update the discrete states until the FMU needs no further update (FMU in event mode).

        Keeps ``nextEventTime`` in ``self.next_event``; returns whether the FMU asked to terminate.
        """
        fmu = self.c.fmu
        update = fmu.updateDiscreteStates if self.c.fmi3 else fmu.newDiscreteStates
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
        fmu = self.c.fmu
        fmu.enterEventMode()
        if self._event_iteration():
            raise Terminated(self.c.name, t)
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
            self.c.log.append(f"[Error] integration failed: {exc}")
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
            self.c.log.append(f"[Error] event at new inputs failed: {exc}")
            return 3
        return 0

    def _input_event(self, t: float) -> None:
        fmu = self.c.fmu
        fmu.getEventIndicators(self._z, self.nz)
        signs = [z > 0 for z in self._z]
        if signs != self._z_end:
            self._handle_event(t)
            fmu.getEventIndicators(self._z, self.nz)  # the event may move the indicators (hysteresis)
            signs = [z > 0 for z in self._z]
        self._z_end = signs

    def _zeno_check(self, t: float) -> None:
        """After an event at t: fail when events accumulate at a point (see ``ME_ZENO_EVENTS``).

        Past the accumulation point no integrator can go (the gaps fall below its resolution and
        the model then runs on wrongly, as the bouncing mass falling through its floor).
        """
        gap = t - self._event_t
        if gap <= ME_ZENO_RATIO * self._gap:
            self._shrinking += 1
        else:
            self._shrinking = 0
        ratio = gap / self._gap if self._gap > 0 else 0.0
        self._event_t, self._gap = t, gap
        if self._shrinking >= ME_ZENO_EVENTS and gap < ME_ZENO_GAP * self._step:
            meet = t + gap * ratio / (1.0 - ratio) if ratio < 1.0 else t
            raise RuntimeError(
                f"events accumulate (Zeno behaviour): {self._shrinking} events in a row, each gap at most "
                f"{ME_ZENO_RATIO:g} of the one before, the last {gap:.3g} s apart at t = {t:.9g} s (under "
                f"{ME_ZENO_GAP:g} of the step {self._step:g} s); they would meet near t = {meet:.9g} s, "
                "where the model cannot be integrated past. Give the model a condition that ends the "
                "events there (a bouncing mass: a resting velocity v_min > 0)."
            )

    def _integrate(self, t: float, end: float) -> None:
        fmu, solver = self.c.fmu, self.solver
        if self.nz:  # inputs set since the plan's check (typed ports through the executor)
            self._input_event(t)
        # the inputs jumped at t: restart the multistep method instead of extrapolating across the jump
        solver.reset(t)
        at_t = 0  # events in a row without time moving on
        self._step = end - t  # the step the Zeno check's gaps are measured against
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
                raise Terminated(self.c.name, t)
            if state_event or step_event or (timed and t >= stop - tol):
                self._handle_event(t)
                self._zeno_check(t)
            if t >= end - tol:
                break
        if t != end:
            fmu.setTime(end)
        self.t_now = end
        if self.nz:
            fmu.getEventIndicators(self._z, self.nz)
            self._z_end = [z > 0 for z in self._z]
