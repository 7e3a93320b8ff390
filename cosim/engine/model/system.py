"""The system: components, connections, and the evaluation order inside a communication step.

``build_system(scenario)`` loads every component (checking FMU archives
first), validates every connection, event and record reference against the
real variables, checks the communication step against each FMU, and sorts
the output ports by their direct-feedthrough dependencies (FMI
ModelStructure for FMUs, ``feedthrough`` declarations for blocks).  A cycle
is an algebraic loop: it is reported with the variables on it, and an
explicit ``delay = true`` on one of its connections breaks it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import check_fmu_archive
from cosim.engine.fmi.fmu import FLOAT_TYPES, INT_TYPES, FMUComponent
from cosim.engine.model.blocks import (
    EVENT_METHODS,
    add_import_path,
    feedthrough_of,
    make_block,
    settable_names,
)
from cosim.engine.model.paramcheck import expand_fmu_parameters, resolve_fmu_path
from cosim.engine.model.scenario import MAX_STEPS, Scenario, split_ref
from cosim.engine.model.suggest import did_you_mean
from cosim.engine.model.usermodules import user_folders


@dataclass(frozen=True)
class Connection:
    """output ``src`` -> input ``dst`` as SSP's linear transformation: dst = factor * src + offset."""

    src: tuple[str, str]
    dst: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    delay: bool = False
    cast: str | None = None  # Real -> integer: "round" (half away from zero) | "floor" | "ceil" | "trunc"
    src_type: str = "Float64"  # FMI 3 type names; blocks exchange Float64
    dst_type: str = "Float64"


#: the ``cast`` values of a connection into an integer (or Float32) input
CASTS = ("round", "floor", "ceil", "trunc")


def check_types(src_type: str, dst_type: str, con: dict[str, Any], where: str) -> None:
    """The connection rules between port types; a refusal names the rule.

    Same type: always.  Integer, Enumeration, Boolean or Float32 -> Float64: exact (integers beyond
    2**53 round to the nearest double).  Float -> integer types, integer -> another integer type and
    Float64 -> Float32: only with an explicit ``cast`` (range-checked each step).  A factor or offset
    needs a Float64 destination or a cast.  Anything else (String or Binary with another type,
    anything -> Boolean) is refused.
    """
    cast = con.get("cast")
    if cast is not None and cast not in CASTS:
        raise UserError(
            f"{where} key 'cast': {cast!r} is not a cast{did_you_mean(cast, CASTS)} "
            f"(one of {', '.join(CASTS)})."
        )
    numeric = FLOAT_TYPES + INT_TYPES
    flow = f"{con['from']} ({src_type}) -> {con['to']} ({dst_type})"
    if src_type == dst_type:
        ok = cast is None or dst_type in numeric
    elif dst_type == "Float64":
        ok = src_type in numeric + ("Boolean",)
    elif dst_type in INT_TYPES + ("Float32",):
        if src_type in numeric and cast is None:
            raise UserError(
                f"{where}: {flow} converts a number into a {dst_type}; say how with "
                f'cast = "round" | "floor" | "ceil" | "trunc" on this connection.'
            )
        ok = src_type in numeric
    else:
        ok = False
    if not ok:
        raise UserError(
            f"{where}: {flow}: cosim connects equal types, Integer/Enumeration/Boolean/Float32 into "
            "Float64 (exact), and numbers into integer or Float32 inputs with an explicit cast; "
            f"{src_type} into {dst_type} is none of these."
        )
    scaled = con.get("factor", 1.0) != 1.0 or con.get("offset", 0.0) != 0.0
    if scaled and dst_type in ("String", "Binary"):
        raise UserError(f"{where}: a factor or offset applies to numbers; {flow} carries {dst_type} values.")
    if scaled and dst_type != "Float64" and cast is None:
        raise UserError(
            f"{where}: a factor or offset into the {dst_type} input {con['to']} needs a cast "
            '(cast = "round" | "floor" | "ceil" | "trunc").'
        )
    if con.get("delay") and (src_type != "Float64" or dst_type != "Float64"):
        raise UserError(
            f"{where} key 'delay': one-step delays are exchanged as Float64 only; {flow} is not."
        )


class System:
    """Loaded components + validated connections, events, records and the evaluation order."""

    def __init__(
        self,
        scenario: Scenario,
        components: dict[str, Any],
        connections: list[Connection],
        order: list[tuple[str, str]],
    ) -> None:
        self.scenario = scenario
        self.components = components
        self.connections = connections
        self.order = order  # output ports in evaluation order
        self.inbound = {c.dst: c for c in connections}
        #: (alias, component, port) of the [record] table, ports in canonical form; a whole array
        #: is one column per element, ``alias[1]``, ``alias[2]``, ...
        self.records = [
            rec for a, r in scenario.data["record"].items() for rec in record_columns_of(components, a, r)
        ]

    def read_order(self) -> list[tuple[str, str]]:
        """``order`` without the FMU outputs that no connection or record uses: what a step reads.

        An FMI 3 array output is read whole (one get of its value reference gives every element),
        its elements together where the first one is in ``order``.
        """
        used = {con.src for con in self.connections} | {(c, p) for _, c, p in self.records}
        fmus = self.fmus()
        arrays = {(c, fmus[c].array_of(p)) for c, p in used if c in fmus and fmus[c].array_of(p)}
        out: list[tuple[str, str]] = []
        done: set[tuple[str, str]] = set()
        for c, p in self.order:
            if c not in fmus:
                out.append((c, p))
                continue
            var = fmus[c].array_of(p)
            if var is None:
                if (c, p) in used:
                    out.append((c, p))
            elif (c, var) in arrays and (c, var) not in done:
                done.add((c, var))
                out += [(c, q) for q in fmus[c].whole_arrays([p])]
        return out

    def port_type(self, cname: str, port: str) -> str:
        """The FMI 3 type name of a port or signal (blocks and controller signals: Float64)."""
        c = self.components[cname]
        if isinstance(c, FMUComponent):
            return c.port_type(port)
        return "Float64"

    def record_columns(self) -> list[tuple[str, str, str | None]]:
        """(alias, port type, unit) of each recorded signal, for the recorder's column types."""
        out = []
        for alias, cname, port in self.records:
            c = self.components[cname]
            unit = c.unit(port) if isinstance(c, FMUComponent) else None
            out.append((alias, self.port_type(cname, port), unit))
        return out

    def fmus(self) -> dict[str, FMUComponent]:
        """The FMU components of the system, name -> FMUComponent."""
        return {n: c for n, c in self.components.items() if isinstance(c, FMUComponent)}

    def free(self) -> None:
        """Free every FMU instance of the system."""
        for c in self.fmus().values():
            c.free()


def ports(comp: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """A component's (input ports, output ports).

    Parameters
    ----------
    comp : FMUComponent or block
        The component.
    """
    if isinstance(comp, FMUComponent):
        return comp.input_ports, comp.output_ports
    return tuple(comp.inputs), tuple(comp.outputs)


def canonical(components: dict[str, Any], ref: str) -> tuple[str, str]:
    """``component.port`` with an FMU variable name replaced by its port alias (if it has one)."""
    cname, port = split_ref(ref, components)
    c = components.get(cname)
    if isinstance(c, FMUComponent):
        port = c.canon.get(port, port)
    return cname, port


def record_columns_of(components: dict[str, Any], alias: str, ref: str) -> list[tuple[str, str, str]]:
    """The (column, component, port) of one ``[record]`` entry: an array is a column per element."""
    cname, port = canonical(components, ref)
    c = components.get(cname)
    if isinstance(c, FMUComponent) and port in c.whole:
        return [(f"{alias}{e[len(port):]}", cname, e) for e in c.whole[port]]
    return [(alias, cname, port)]


def expand_ref(components: dict[str, Any], ref: str, where: str, key: str) -> list[tuple[str, str]]:
    """A connection end as element ports: a whole array all its elements, an element or scalar one."""
    cname, port = split_ref(ref, components)
    c = components.get(cname)
    if isinstance(c, FMUComponent):
        return [(cname, p) for p in c.expand(port, where, key)]
    return [(cname, port)]


def feedthrough(comp: Any, out_port: str) -> tuple[str, ...]:
    """The inputs an output depends on within the step (direct feedthrough).

    Parameters
    ----------
    comp : FMUComponent or block
        The component.
    out_port : str
        One of its output ports.
    """
    if isinstance(comp, FMUComponent):
        return comp.feedthrough(out_port)
    return tuple(feedthrough_of(comp).get(out_port, ()))


#: most sub-steps per master step: the compiled loop counts them in a C int
MAX_SUBSTEPS = 2**31 - 1


def _check_substeps(c: FMUComponent, run: dict[str, Any], where: str) -> None:
    """A component step finer than the master's: its sub-step count and the run's total are bounded.

    The count per master step must fit the compiled loop's C ``int``, and the sub-steps of the whole
    run count against ``MAX_STEPS`` (``[run] allow_long``) as master steps do.
    """
    if c.substeps <= 1:
        return
    total = (run["stop"] - run["start"]) / run["step"] * c.substeps
    what = f"{where} key 'step': {c.step:g} s makes {c.substeps} sub-steps per master step"
    if c.substeps > MAX_SUBSTEPS:
        raise UserError(f"{what} ([run] step = {run['step']:g} s), more than {MAX_SUBSTEPS}; "
                        "choose a coarser step.")
    if not (total <= MAX_STEPS or run.get("allow_long", False)):
        raise UserError(f"{what}, {total:.3g} in the run, more than {MAX_STEPS:.0e}; choose a coarser step "
                        "or set [run] allow_long = true.")


def build_system(scenario: Scenario, context: dict[str, Any] | None = None) -> System:
    """Load and validate everything a run needs; raise ``UserError`` naming the file/table/key at fault.

    ``context`` holds what the scenario's extra tables prepared (``cosim.engine.model.plugins``),
    handed to the block factories.  The steps, in order: the run's step count, the components, the
    connections, the events, the records, the evaluation order.
    """
    check_whole_steps(scenario)
    add_import_path(scenario)  # "module:Class" blocks next to the scenario, in any process
    components = {name: load_component(scenario, name, comp, context)
                  for name, comp in scenario.components.items()}
    connections = make_connections(scenario, components)
    driven = {con.dst for con in connections}
    for i, ev in enumerate(scenario.data["events"]):
        check_event(components, ev, driven, f"{scenario.source}: [[events]] #{i + 1}")
    if not scenario.data["record"]:
        scenario = record_everything(scenario, components)
    for alias, ref in scenario.data["record"].items():
        check_record(components, alias, ref, driven, f"{scenario.source}: [record]")
    check_columns(components, scenario.data["record"], f"{scenario.source}: [record]")
    order = evaluation_order(components, connections, scenario.source)
    return System(scenario, components, connections, order)


def check_whole_steps(scenario: Scenario) -> None:
    """``stop - start`` must be a whole number of communication steps (t_n = start + n h).

    Parameters
    ----------
    scenario : Scenario
        The scenario; its ``[run]`` start, stop and step are checked (``UserError`` if not whole).
    """
    run = scenario.run
    h = run["step"]
    n_steps = (run["stop"] - run["start"]) / h
    if abs(n_steps - round(n_steps)) > 1e-6 * max(1.0, n_steps):
        raise UserError(
            f"{scenario.source}: [run] key 'step': stop - start = {run['stop'] - run['start']:g} s is not a "
            f"whole number of communication steps of {h:g} s."
        )


def load_component(
    scenario: Scenario, name: str, comp: dict[str, Any], context: dict[str, Any] | None
) -> Any:
    """``[components.<name>]`` loaded: an FMU (archive checked, its step resolved) or a block.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its ``[run]`` step, stop and tolerance, its folder for relative paths).
    name : str
        The component's name.
    comp : dict
        The component's table (``fmu`` or ``block``, ``parameters`` and the FMU keys).
    context : dict or None
        What the scenario's extra tables prepared, handed to the block factory.
    """
    where = f"{scenario.source}: [components.{name}]"
    run = scenario.run
    h = run["step"]
    if "fmu" in comp:
        path = resolve_fmu_path(comp["fmu"], comp, scenario.base, where)
        info = check_fmu_archive(path, where)
        params = expand_fmu_parameters(comp, scenario.base, where, {} if context is None else context)
        c = FMUComponent(name, info, comp.get("kind"), comp.get("inputs"), comp.get("outputs"), params, where)
        if "tolerance" in comp:
            c.resolve_tolerance(comp["tolerance"], f"{where} key 'tolerance'")
        elif "tolerance" in run:
            c.resolve_tolerance(run["tolerance"], f"{scenario.source}: [run] key 'tolerance'")
        else:
            c.resolve_tolerance()
        note = c.resolve_step(h, comp.get("step"), run["stop"] - run["start"])
        _check_substeps(c, run, where)
        if note:
            print(f"note: {note}", file=sys.stderr)
        return c
    for key in ("inputs", "outputs", "fmi_version", "kind", "step", "tolerance"):
        if key in comp:
            raise UserError(f"{where} key {key!r}: only FMU components take {key!r}.")
    return make_block(comp["block"], comp["parameters"], h, scenario.base, where, context,
                      user_folders(scenario))


def port_ref(components: dict[str, Any], ref: str, where: str, key: str, want: str) -> tuple[str, str]:
    """``ref`` as (component, port), checked to be an ``want`` ("input" / "output") port.

    Parameters
    ----------
    components : dict of str to FMUComponent or block
        The loaded components by name.
    ref : str
        ``"component.port"`` (an FMU variable name is replaced by its port alias).
    where : str
        The file and entry, for messages.
    key : str
        The entry's key that holds ``ref`` (``"from"``, ``"to"``), for messages.
    want : str
        ``"input"`` or ``"output"``.
    """
    cname, port = canonical(components, ref)
    if cname not in components:
        raise UserError(f"{where} key {key!r}: no component {cname!r}{did_you_mean(cname, components)}")
    ins, outs = ports(components[cname])
    valid = outs if want == "output" else ins
    if port not in valid:
        other = ins if want == "output" else outs
        hint = f" ({port!r} is an {'input' if want == 'output' else 'output'})" if port in other else ""
        raise UserError(
            f"{where} key {key!r}: component {cname!r} has no {want} {port!r}{hint}"
            f"{did_you_mean(port, valid)}"
        )
    c = components[cname]
    if isinstance(c, FMUComponent):
        c.port_type(port, f"{where} key {key!r}")  # Clock refused with the reason
    return cname, port


def type_of(components: dict[str, Any], ref: tuple[str, str]) -> str:
    """The FMI 3 type name of a port (blocks exchange Float64).

    Parameters
    ----------
    components : dict of str to FMUComponent or block
        The loaded components by name.
    ref : tuple of (str, str)
        The (component, port), already checked.
    """
    c = components[ref[0]]
    return c.port_type(ref[1]) if isinstance(c, FMUComponent) else "Float64"


def connection_pairs(
    scenario: Scenario, components: dict[str, Any]
) -> list[tuple[int, dict[str, Any], tuple[str, str], tuple[str, str]]]:
    """Every ``[[connections]]`` entry expanded to (index, entry, source element, destination element).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose ``[[connections]]`` are expanded.
    components : dict of str to FMUComponent or block
        The loaded components by name.
    """
    pairs = []
    for i, con in enumerate(scenario.data["connections"]):
        where = f"{scenario.source}: [[connections]] #{i + 1}"
        ss = expand_ref(components, con["from"], where, "from")
        ds = expand_ref(components, con["to"], where, "to")
        if len(ss) != len(ds):  # whole -> whole of equal size, element or scalar -> element or scalar
            raise UserError(
                f"{where}: {con['from']} has {len(ss)} element(s) but {con['to']} has {len(ds)}; "
                "connect arrays of equal size, or one element (y[k], 1-based) to a scalar or element."
            )
        pairs += [(i, con, s_ref, d_ref) for s_ref, d_ref in zip(ss, ds, strict=True)]
    return pairs


def make_connections(scenario: Scenario, components: dict[str, Any]) -> list[Connection]:
    """The checked connections: ports, one connection per input, types, the schedule's rules.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its ``[[connections]]`` and ``[run] schedule``).
    components : dict of str to FMUComponent or block
        The loaded components by name.
    """
    # Jacobi: every connection exchanges at the communication points (cosim.engine.step.plan), so none
    # feeds through within a step: the plan treats each as a one-step delay slot, no algebraic loops
    jacobi = scenario.run.get("schedule") == "jacobi"
    connections: list[Connection] = []
    seen: dict[tuple[str, str], int] = {}
    for i, con, s_ref, d_ref in connection_pairs(scenario, components):
        where = f"{scenario.source}: [[connections]] #{i + 1}"
        s = port_ref(components, f"{s_ref[0]}.{s_ref[1]}", where, "from", "output")
        d = port_ref(components, f"{d_ref[0]}.{d_ref[1]}", where, "to", "input")
        if d in seen:
            raise UserError(
                f"{where} key 'to': input {con['to']} is already connected by [[connections]] "
                f"#{seen[d] + 1}; an input takes exactly one connection (add a Sum block to combine)."
            )
        seen[d] = i
        st, dt = type_of(components, s), type_of(components, d)
        check_types(st, dt, con, where)
        if jacobi:
            check_jacobi(con, st, dt, where)
        connections.append(Connection(s, d, float(con.get("factor", 1.0)), float(con.get("offset", 0.0)),
                                      bool(con.get("delay", False)) or jacobi, con.get("cast"), st, dt))
    return connections


def check_jacobi(con: dict[str, Any], st: str, dt: str, where: str) -> None:
    """Under the Jacobi schedule a connection is Float64 -> Float64 and takes no ``delay``.

    Parameters
    ----------
    con : dict
        The ``[[connections]]`` entry.
    st, dt : str
        The FMI 3 type names of its source and destination ports.
    where : str
        The file and entry, for messages.
    """
    if con.get("delay") or st != "Float64" or dt != "Float64":
        why = (
            'delay = true has no meaning of its own there: remove it, or use schedule = "gauss-seidel".'
            if con.get("delay")
            else f"{con['from']} ({st}) -> {con['to']} ({dt}) is not Float64 -> Float64."
        )
        raise UserError(
            f'{where}: with [run] schedule = "jacobi" every connection already exchanges its value at '
            f"the communication points, as Float64; {why}"
        )


def check_event(
    components: dict[str, Any], ev: dict[str, Any], driven: set[tuple[str, str]], where: str
) -> None:
    """One ``[[events]]`` entry against the components: its target exists and can take the action.

    Parameters
    ----------
    components : dict of str to FMUComponent or block
        The loaded components by name.
    ev : dict
        The event (``action``, ``target``, and ``value`` for a ``set``).
    driven : set of (str, str)
        The (component, port) inputs a connection drives.
    where : str
        The file and entry, for messages.
    """
    if ev["action"] == "set":
        cname, var = split_ref(ev["target"], components)
        if cname not in components:
            raise UserError(f"{where} key 'target': no component {cname!r}{did_you_mean(cname, components)}")
        c = components[cname]
        if isinstance(c, FMUComponent):
            if any((cname, p) in driven for p in c.expand(var, where, "target")):
                raise UserError(
                    f"{where} key 'target': input {ev['target']} is driven by a connection; "
                    "setting it would be overwritten at the next step."
                )
            c.check_event_target(var, ev["value"], "value", where)
        elif var not in settable_names(c):
            can = settable_names(c)
            raise UserError(
                f"{where} key 'target': block {cname!r} cannot set {var!r}; "
                + (f"settable: {', '.join(can)}{did_you_mean(var, can)}" if can else
                   "it declares nothing settable (a block lists what set events may change in "
                   "settable = (...))")
            )
        return
    cname = ev["target"]
    if cname not in components:
        raise UserError(f"{where} key 'target': no component {cname!r}{did_you_mean(cname, components)}")
    if not hasattr(components[cname], ev["action"]):
        able = [n for n, c in components.items() if all(hasattr(c, m) for m in EVENT_METHODS)]
        raise UserError(
            f"{where} key 'action': component {cname!r} cannot {ev['action']} "
            f"(components that can: {', '.join(able) or 'none'})."
        )


def check_record(components: dict[str, Any], alias: str, ref: str, driven: set[tuple[str, str]],
                 where: str) -> None:
    """One ``[record]`` entry: a port or signal of a component; an array input element only if driven.

    Parameters
    ----------
    components : dict of str to FMUComponent or block
        The loaded components by name.
    alias : str
        The column name (the entry's key).
    ref : str
        ``"component.port"`` or ``"component.signal"`` recorded.
    driven : set of (str, str)
        The (component, port) inputs a connection drives.
    where : str
        The file and table of the entry, for messages.
    """
    cname, port = canonical(components, ref)
    if cname not in components:
        raise UserError(f"{where} key {alias!r}: no component {cname!r}{did_you_mean(cname, components)}")
    c = components[cname]
    ins, outs = ports(c)
    valid = list(outs) + list(ins) + list(getattr(c, "signal_names", ()))
    if isinstance(c, FMUComponent):
        valid += list(c.whole)
        c.expand(port, where, alias)  # an element outside its array is named
    if port not in valid:
        raise UserError(
            f"{where} key {alias!r}: component {cname!r} has no port or signal {port!r}"
            f"{did_you_mean(port, valid)}"
        )
    if isinstance(c, FMUComponent):
        for _, _, p in record_columns_of(components, alias, ref):
            c.port_type(p, f"{where} key {alias!r}")
            if c.array_of(p) and p in c.input_ports and (cname, p) not in driven:
                raise UserError(
                    f"{where} key {alias!r}: {ref} is an element of an array input that no connection "
                    "drives; record array inputs that are connected (or record their source)."
                )


def check_columns(components: dict[str, Any], record: dict[str, str], where: str) -> None:
    """No two ``[record]`` entries make one column: an array's element columns (``y[1]``, ...)
    and an alias of that name would be two Parquet columns of one name, which no reader opens.

    Parameters
    ----------
    components : dict of str to FMUComponent or block
        The loaded components by name.
    record : dict of str to str
        The ``[record]`` table, alias -> ``"component.port"`` (each entry already checked).
    where : str
        The file and table, for the message.
    """
    made: dict[str, str] = {}
    for alias, ref in record.items():
        for column, _, _ in record_columns_of(components, alias, ref):
            if column in made:
                raise UserError(
                    f"{where} keys {made[column]!r} and {alias!r} both make column {column!r} (an array is "
                    "recorded as a column per element, alias[1], alias[2], ...); rename one."
                )
            made[column] = alias


def record_everything(scenario: Scenario, components: dict[str, Any]) -> Scenario:
    """The scenario with a ``[record]`` of every output of every component, as ``component.port``.

    What fmpy's ``simulate_fmu`` does without an output list: a scenario that names nothing to
    record still leaves its signals on disk (run.json shows the table it got).  The aliases keep
    the component's name, so ``plant.y`` (G[u]) is never mistaken for the measured y of eq. (1).

    Parameters
    ----------
    scenario : Scenario
        A scenario without ``[record]``.
    components : dict
        Its loaded components, name -> component.
    """
    d = scenario.to_dict()
    for cname, c in components.items():
        for p in ports(c)[1]:  # an FMU's array output: its element ports, a column each
            d["record"][f"{cname}.{p}"] = f"{cname}.{p}"
    return Scenario(d, scenario.source, scenario.base)


def evaluation_order(
    components: dict[str, Any], connections: list[Connection], src: str = ""
) -> list[tuple[str, str]]:
    """Output ports sorted so each is evaluated after the outputs it feeds through from.

    Deterministic (Kahn's algorithm, ties broken by component declaration and
    port order).  Raises ``UserError`` naming the ports of an algebraic loop.
    """
    inbound = {c.dst: c for c in connections}
    rank = {}
    for ci, (name, comp) in enumerate(components.items()):
        for pi, p in enumerate(ports(comp)[1]):
            rank[(name, p)] = (ci, pi)
    deps: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for node in rank:
        cname, port = node
        d = []
        for inp in feedthrough(components[cname], port):
            con = inbound.get((cname, inp))
            if con is not None and not con.delay:
                d.append(con.src)
        deps[node] = d
    users: dict[tuple[str, str], list[tuple[str, str]]] = {n: [] for n in rank}
    for n, ds in deps.items():
        for s in ds:
            users[s].append(n)
    indeg = {n: len(ds) for n, ds in deps.items()}
    ready = sorted((n for n, k in indeg.items() if k == 0), key=rank.__getitem__)
    order: list[tuple[str, str]] = []
    while ready:
        # stay on the same component while it has ready outputs: one getReal per group, not per port
        same = [m for m in ready if order and m[0] == order[-1][0]]
        n = same[0] if same else ready[0]
        ready.remove(n)
        order.append(n)
        for u in users[n]:
            indeg[u] -= 1
            if indeg[u] == 0:
                ready.append(u)
        ready.sort(key=rank.__getitem__)
    if len(order) < len(rank):
        cycle = _find_cycle({n: ds for n, ds in deps.items() if indeg[n] > 0})
        chain = []
        for a, b in zip(cycle, cycle[1:], strict=False):
            con = next(
                c
                for c in connections
                if c.src == a
                and c.dst[0] == b[0]
                and not c.delay
                and c.dst[1] in feedthrough(components[b[0]], b[1])
            )
            chain.append(f"{a[0]}.{a[1]} -> {con.dst[0]}.{con.dst[1]}")
        names = " -> ".join(chain) + f" -> {cycle[-1][0]}.{cycle[-1][1]}"
        raise UserError(
            f"{src}: algebraic loop: {names} (each output feeds through from the input before it). "
            "Break it with delay = true on one of these [[connections]] (a one-step delay), or use a "
            "component without direct feedthrough."
        )
    return order


def _find_cycle(deps: dict[tuple[str, str], list[tuple[str, str]]]) -> list[tuple[str, str]]:
    """One cycle in the (dependency) graph, as [n0, n1, ..., n0] in signal-flow order."""
    color: dict[tuple[str, str], int] = {}
    stack: list[tuple[str, str]] = []

    def visit(n):
        color[n] = 1
        stack.append(n)
        for m in deps.get(n, []):
            if m not in deps:
                continue
            if color.get(m) == 1:
                return stack[stack.index(m) :] + [m]
            if m not in color:
                r = visit(m)
                if r:
                    return r
        stack.pop()
        color[n] = 2
        return None

    for n in deps:
        if n not in color:
            r = visit(n)
            if r:
                # deps point from a node to what it depends on; reverse for signal flow
                return r[::-1]
    return []


__all__ = ["Connection", "System", "build_system", "evaluation_order"]
