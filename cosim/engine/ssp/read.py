"""Read an SSD (with its SSV and SSM files) into a flat system: the engine's scenario tables.

What is read (SSP chapters 5 to 7): FMU components (``source`` relative to
the SSD or absolute), their connectors with kinds and types (checked against
the FMU's variables), connections with linear transformations and unit
conversions, parameter bindings (inline ``ssv:ParameterSet``, SSV files,
``prefix``, SSM mappings with their transformations, the standard's
precedence rules), nested systems (flattened: a component ``plant`` of a
system ``sub`` becomes ``sub.plant``; system connectors are traced through),
and the default experiment.  Everything else that carries meaning (signal
dictionaries, non-FMU components, array or clock connectors, index ranges,
enumeration mappings, ...) is refused with a ``UserError`` naming the element
and its line; geometry, notes and foreign annotations are ignored.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import ArchiveInfo, check_fmu_archive
from cosim.engine.model.suggest import did_you_mean
from cosim.engine.ssp import units as U
from cosim.engine.ssp.package import SSD, Package
from cosim.engine.ssp.safexml import MAX_XML_BYTES, Node, parse

#: our own annotation (SSP's extension mechanism) carrying what SSP 1.0 has no element for
ANNOTATION = "org.jitter-cosim.run"
COSIM_NS = "urn:jitter-cosim:ssp:1"
FMU_TYPE = "application/x-fmu-sharedlibrary"
REAL = ("Real", "Float64", "Float32")
INTEGER = ("Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
TYPES = (*REAL, *INTEGER, "Boolean", "String", "Enumeration", "Binary", "Clock")
#: connector kind -> the FMI causality it must match (SSD "Connectors": kind matches causality)
KIND_CAUSALITY = {
    "input": "input",
    "output": "output",
    "parameter": "parameter",
    "calculatedParameter": "calculatedParameter",
    "structuralParameter": "structuralParameter",
    "local": "local",
}
#: data-flow roles of the Allowed Connections table: (owner, kind) that can be a source / a destination
SOURCE = {("element", k) for k in ("output", "calculatedParameter", "constant", "local", "inout")} | {
    ("system", k) for k in ("input", "parameter", "structuralParameter")
}
DEST = {("element", k) for k in ("input", "parameter", "structuralParameter", "inout")} | {
    ("system", k) for k in ("output", "calculatedParameter", "local", "constant")
}
_IGNORED = {
    "ssd:ElementGeometry",
    "ssd:SystemGeometry",
    "ssd:GraphicalElements",
    "ssd:ConnectorGeometry",
    "ssd:ConnectionGeometry",
    "ssc:Annotations",
    "ssd:Annotations",
}


@dataclass
class Connector:
    name: str
    kind: str
    type: str | None
    unit: U.Unit | None
    node: Node
    owner: Element | None = None


@dataclass
class Element:
    name: str
    path: tuple[str, ...]  # names from the root system's elements down (empty for the root system)
    node: Node
    connectors: dict[str, Connector] = field(default_factory=dict)

    @property
    def flat(self) -> str:
        """The element's dotted name (``sub.plant``)."""
        return ".".join(self.path)


@dataclass
class Component(Element):
    info: ArchiveInfo | None = None
    kind: str | None = None
    variables: dict[str, Any] = field(default_factory=dict)
    fmu_units: dict[str, U.Unit] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass
class System(Element):
    elements: dict[str, Element] = field(default_factory=dict)
    flows: list[tuple[Connector, Connector, Any, Node]] = field(default_factory=list)  # (src, dst, hop, node)


@dataclass
class Imported:
    """An SSP translated into the engine's scenario tables."""

    name: str
    components: dict[str, dict[str, Any]]
    connections: list[dict[str, Any]]
    record: dict[str, str]
    run: dict[str, Any]
    events: list[dict[str, Any]]
    unmatched: list[str]  # parameter values that matched no variable (ignored, as the standard says)
    variant: str
    report: dict[str, Any] = field(default_factory=dict)  # [report] hints of our annotation
    notes: list[str] = field(default_factory=list)  # what was read leniently (one line each, for run.json)


def _bool(text: str | None, node: Node, what: str) -> bool:
    if text in ("true", "1"):
        return True
    if text in ("false", "0"):
        return False
    raise node.refuse(f"{what} must be true or false, got {text!r}.")


def _float(text: str | None, node: Node, what: str) -> float:
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise node.refuse(f"{what} must be a number, got {text!r}.") from None


def _count(text: str | None, node: Node, what: str) -> int:
    """A whole number of steps: ``"10"``, also ``"1e3"``; never inf, nan or a fraction."""
    try:
        return int(text.strip())  # type: ignore[union-attr]  # exact, however large
    except (AttributeError, ValueError):
        x = _float(text, node, what)
    if not math.isfinite(x) or x != int(x):
        raise node.refuse(f"{what} must be a whole number of steps, got {text!r}.")
    return int(x)


class Reader:
    """One import: the package, the SSD's units and the flattened result."""

    def __init__(self, pkg: Package, ssd_name: str, extra_ssv: list[Path] = (), where: str = "") -> None:
        self.pkg = pkg
        self.ssd_name = ssd_name
        self.extra_ssv = list(extra_ssv)
        self.where = where
        self.units: dict[str, U.Unit] = {}
        self.components: list[Component] = []
        self.assignments: list[tuple[tuple[int, int], Component, str, Any, Node]] = []
        self.unmatched: list[str] = []
        self.notes: list[str] = []
        self._seq = 0

    def note(self, node: Node, what: str) -> None:
        """Record one leniency (first occurrence per kind, with its file and line)."""
        if not any(n.endswith(what) for n in self.notes):
            self.notes.append(f"{node.where()} {what}")

    # --- files -------------------------------------------------------------------------
    def xml(self, name: str, where: str) -> Node:
        """Parse one XML file of the package (expat, no DOCTYPE or entities).

        Parameters
        ----------
        name : str
            Its path in the package.
        where : str
            Who asks, for the message when it is missing.
        """
        if not self.pkg.exists(name):
            raise UserError(f"{where}: the package has no file {name!r}.")
        return parse(self.pkg.read(name, MAX_XML_BYTES), self.pkg.label(name))

    # --- SSD ---------------------------------------------------------------------------
    def read(self) -> Imported:
        """Read the SSD (and its SSV/SSM files) into an :class:`Imported`."""
        root = self.xml(self.ssd_name, self.pkg.label(""))
        if root.tag != "ssd:SystemStructureDescription":
            raise root.refuse("is not an SSD: the root element must be ssd:SystemStructureDescription.")
        if root.get("version") not in ("1.0", "2.0"):
            raise root.refuse(f"version {root.get('version')!r}: cosim reads SSP 1.0 and 2.0.")
        for child in root.children:
            if child.tag == "ssd:Units":
                for u in child.findall("ssc:Unit"):
                    self.units[u.get("name")] = U.from_ssc(u)
            elif child.tag == "ssd:Enumerations":
                pass  # only needed by enumeration connectors, which are refused where they appear
            elif child.tag not in ("ssd:System", "ssd:DefaultExperiment", *_IGNORED):
                raise child.refuse("is not supported by cosim's SSP import.")
        sys_node = root.find("ssd:System")
        if sys_node is None:
            raise root.refuse("has no ssd:System.")
        top = self.system(sys_node, ())
        self.bind(top, 0)
        for f in self.extra_ssv:  # the scenario's SSV files act as the last bindings on the root system
            for name, value, node in read_ssv_file(f, self.where):
                self._seq += 1
                self.assign(top, name, value, node, (-1, self._seq))
        run, record, events = self.experiment(root.find("ssd:DefaultExperiment"))
        report = self.report_hints(root.find("ssd:DefaultExperiment"))
        connections = self.connections(top)
        if "step" not in run:  # SSP has no step size: the smallest default step of the FMUs
            steps = [
                float(c.info.model_description.defaultExperiment.stepSize)
                for c in self.components
                if c.info.model_description.defaultExperiment is not None
                and c.info.model_description.defaultExperiment.stepSize
            ]
            if steps:
                run["step"] = min(steps)
        return Imported(
            name=root.get("name") or top.name,
            components={c.flat: self.component_table(c) for c in self.components},
            connections=connections,
            record=record if record is not None else self.default_record(top),
            run=run,
            events=events,
            unmatched=self.unmatched,
            variant=self.ssd_name,
            report=report,
            notes=self.notes,
        )

    def report_hints(self, node: Node | None) -> dict[str, Any]:
        """The ``[report]`` table an export kept in our annotation (``cosim:Report json=...``).

        Parameters
        ----------
        node : Node or None
            The SSD's ``System`` element.
        """
        if node is None:
            return {}
        for anns in node.findall("ssd:Annotations") + node.findall("ssc:Annotations"):
            for ann in anns.findall("ssc:Annotation"):
                if ann.get("type") != ANNOTATION:
                    continue
                for r in ann.findall("cosim:Run"):
                    for rep in r.findall("cosim:Report"):
                        try:
                            hints = json.loads(rep.get("json") or "{}")
                        except ValueError as exc:
                            raise rep.refuse(f"attribute json is not JSON ({exc}).") from None
                        if not isinstance(hints, dict):
                            raise rep.refuse("attribute json must hold a table of [report] hints.")
                        return hints
        return {}

    def experiment(
        self, node: Node | None
    ) -> tuple[dict[str, Any], dict[str, str] | None, list[dict[str, Any]]]:
        """The DefaultExperiment: ``[run]`` keys, and records and events from our annotation.

        Parameters
        ----------
        node : Node or None
            The ssd:DefaultExperiment element, if any.
        """
        run: dict[str, Any] = {}
        record = None
        events: list[dict[str, Any]] = []
        if node is None:
            return run, record, events
        for key in ("startTime", "stopTime"):
            if node.get(key) is not None:
                run["start" if key == "startTime" else "stop"] = _float(node.get(key), node, key)
        for anns in node.findall("ssd:Annotations") + node.findall("ssc:Annotations"):
            for ann in anns.findall("ssc:Annotation"):
                if ann.get("type") != ANNOTATION:
                    continue
                for r in ann.findall("cosim:Run"):
                    if r.get("step") is not None:
                        run["step"] = _float(r.get("step"), r, "step")
                    if r.get("recordEvery") is not None:
                        run["record_every"] = _count(r.get("recordEvery"), r, "recordEvery")
                    recs = r.findall("cosim:Record")
                    if recs:
                        record = {x.get("alias"): x.get("ref") for x in recs}
                    for e in r.findall("cosim:Event"):
                        ev: dict[str, Any] = {
                            "time": _float(e.get("time"), e, "time"),
                            "action": e.get("action"),
                            "target": e.get("target"),
                        }
                        if e.get("value") is not None:
                            ev["value"] = _typed(e.get("value"), e.get("type", "Real"), e)
                        events.append(ev)
        return run, record, events

    def connector(self, c: Node, owner: Element) -> Connector:
        """One connector: name, kind, type and unit, checked.

        Parameters
        ----------
        c : Node
            The ssd:Connector element.
        owner : Element
            The system or component that declares it.
        """
        name, kind = c.get("name"), c.get("kind")
        if not name:
            raise c.refuse("has no name.")
        typ = unit = None
        for child in c.children:
            local = child.tag.partition(":")[2]
            if child.tag.startswith("ssc:") and local in TYPES:
                typ = local
                if local == "Clock":
                    raise child.refuse(f"clock connector {name!r}: clocks are not supported.")
                if child.get("unit") == "":  # other tools write unit="" for "no unit" (the XSD: omit it)
                    self.note(child, 'unit="" read as no unit (the standard omits the attribute)')
                elif child.get("unit") is not None:
                    if child.get("unit") not in self.units:
                        raise child.refuse(
                            f"connector {name!r}: unit {child.get('unit')!r} is not defined in the SSD's "
                            f"ssd:Units{did_you_mean(child.get('unit'), self.units)}"
                        )
                    unit = self.units[child.get("unit")]
            elif child.tag in ("ssd:Dimension", "ssc:Dimension"):
                raise child.refuse(f"array connector {name!r}: array connectors are not supported.")
            elif child.tag == "ssd:Clock":
                raise child.refuse(f"connector {name!r}: clock associations are not supported.")
            elif child.tag not in _IGNORED:
                raise child.refuse(f"in connector {name!r} is not supported.")
        return Connector(name, kind, typ, unit, c, owner)

    def connectors(self, node: Node, owner: Element) -> None:
        """Read every connector of an element into ``owner.connectors`` (a duplicate is refused).

        Parameters
        ----------
        node : Node
            The element.
        owner : Element
            The system or component.
        """
        for cs in node.findall("ssd:Connectors"):
            for c in cs.findall("ssd:Connector"):
                con = self.connector(c, owner)
                if con.name in owner.connectors:
                    raise c.refuse(f"connector {con.name!r} is declared twice in {owner.name!r}.")
                owner.connectors[con.name] = con

    def system(self, node: Node, path: tuple[str, ...]) -> System:
        """Read a system and everything in it, recursively.

        Parameters
        ----------
        node : Node
            The ssd:System element.
        path : tuple of str
            Names of the enclosing systems.
        """
        s = System(node.get("name") or "", path, node)
        self.connectors(node, s)
        for child in node.children:
            if child.tag == "ssd:SignalDictionaries":
                raise child.refuse("signal dictionaries are not supported; connect the signals directly.")
            if child.tag not in (
                "ssd:Connectors",
                "ssd:Elements",
                "ssd:Connections",
                "ssd:ParameterBindings",
                *_IGNORED,
            ):
                raise child.refuse("is not supported by cosim's SSP import.")
        for els in node.findall("ssd:Elements"):
            for e in els.children:
                name = e.get("name")
                if not name:
                    raise e.refuse("has no name.")
                if name in s.elements:
                    raise e.refuse(f"element name {name!r} is used twice in system {s.name!r}.")
                if e.tag == "ssd:Component":
                    s.elements[name] = self.component(e, (*path, name))
                elif e.tag == "ssd:System":
                    s.elements[name] = self.system(e, (*path, name))
                elif e.tag == "ssd:SignalDictionaryReference":
                    raise e.refuse(
                        f"{name!r}: signal dictionaries are not supported; connect the signals directly."
                    )
                else:
                    raise e.refuse("is not supported by cosim's SSP import.")
        for conns in node.findall("ssd:Connections"):
            for c in conns.findall("ssd:Connection"):
                s.flows.append(self.connection(c, s))
        return s

    def component(self, node: Node, path: tuple[str, ...]) -> Component:
        """Read one FMU component (other component types are refused).

        Parameters
        ----------
        node : Node
            The ssd:Component element.
        path : tuple of str
            Its dotted name as parts.
        """
        name = path[-1]
        comp = Component(name, path, node)
        # the engine knows components by their dotted names: a top-level "sub.plant" and the
        # "plant" of system "sub" would be one component, and one of them lost (issue 24 item 9)
        twin = next((c for c in self.components if c.flat == comp.flat), None)
        if twin is not None:
            raise node.refuse(
                f"component {_dotted(path)} and the component {_dotted(twin.path)} at line "
                f"{twin.node.line} both have the name {comp.flat!r} once systems are flattened; "
                "rename one of them."
            )
        typ = node.get("type", FMU_TYPE)
        if typ != FMU_TYPE:
            raise node.refuse(
                f"component {name!r} has type {typ!r}; cosim imports FMU components only "
                f"({FMU_TYPE}). Nested SSD/SSP or Modelica components are not supported."
            )
        src = node.get("source")
        if src is None:
            raise node.refuse(f"component {name!r} has no source: there is no FMU to run.")
        target = self.pkg.resolve(src, self.ssd_name, node.where())
        if isinstance(target, str):
            if not self.pkg.exists(target):
                raise node.refuse(f"component {name!r}: source {src!r}: the package has no file {target!r}.")
            fmu_path = self.pkg.file(target)
        else:
            fmu_path = target
        comp.info = check_fmu_archive(fmu_path, node.where())
        impl = node.get("implementation", "any")
        want = {"any": None, "CoSimulation": "cs", "ModelExchange": "me"}.get(impl, "?")
        if want == "?":
            raise node.refuse(
                f"component {name!r}: implementation {impl!r} is not supported (CoSimulation, "
                "ModelExchange or any)."
            )
        if want is not None and want not in comp.info.kinds:
            raise node.refuse(
                f"component {name!r}: implementation {impl!r}, but the FMU has no such binary "
                f"for this platform (it offers {', '.join(comp.info.kinds)})."
            )
        comp.kind = want
        md = comp.info.model_description
        comp.variables = {v.name: v for v in md.modelVariables}
        comp.fmu_units = U.from_fmu(md)
        self.connectors(node, comp)
        for con in comp.connectors.values():
            self.check_fmu_connector(comp, con)
        for child in node.children:
            if child.tag not in ("ssd:Connectors", "ssd:ParameterBindings", *_IGNORED):
                raise child.refuse("is not supported by cosim's SSP import.")
        self.components.append(comp)
        return comp

    def check_fmu_connector(self, comp: Component, con: Connector) -> None:
        """Check a component's connector against the FMU's variable (name, causality, type).

        Parameters
        ----------
        comp : Component
            The component.
        con : Connector
            One of its connectors.
        """
        var = comp.variables.get(con.name)
        if var is None:
            raise con.node.refuse(
                f"connector {con.name!r} of component {comp.name!r}: the FMU has no variable of that "
                f"name{did_you_mean(con.name, comp.variables)}"
            )
        want = KIND_CAUSALITY.get(con.kind)
        if want is None:
            raise con.node.refuse(
                f"connector {con.name!r} of component {comp.name!r}: kind {con.kind!r} cannot match an FMI "
                "2.0/3.0 variable (inout and unspecified are not FMI causalities)."
            )
        if var.causality != want:
            raise con.node.refuse(
                f"connector {con.name!r} of component {comp.name!r} is kind {con.kind!r}, but the FMU "
                "variable "
                f"has causality {var.causality!r}; the SSD must match the FMU."
            )
        if con.type is not None and _family(con.type) != _family(var.type):
            raise con.node.refuse(
                f"connector {con.name!r} of component {comp.name!r} is {con.type}, but the FMU variable is "
                f"{var.type}."
            )
        if con.unit is None and var.unit in comp.fmu_units:
            con.unit = comp.fmu_units[var.unit]

    # --- connections -------------------------------------------------------------------
    def endpoint(self, s: System, elem: str | None, conn: str | None, node: Node, side: str) -> Connector:
        """Resolve one end of a connection to its connector.

        Parameters
        ----------
        s : System
            The system holding the connection.
        elem : str or None
            The element's name (None: the system itself).
        conn : str or None
            The connector's name.
        node : Node
            The connection element, for messages.
        side : str
            ``start`` or ``end``.
        """
        if conn is None:
            raise node.refuse(f"has no {side}Connector.")
        if elem == "":  # OMSimulator writes startElement="" for the system's own connector
            self.note(node, f'{side}Element="" read as the system itself (the standard omits the attribute)')
            elem = None
        if elem is None:
            owner: Element = s
        else:
            if elem not in s.elements:
                raise node.refuse(
                    f"{side}Element {elem!r} is not an element of system {s.name!r}"
                    f"{did_you_mean(elem, s.elements)}"
                )
            owner = s.elements[elem]
        if conn not in owner.connectors:
            raise node.refuse(
                f"{side}Connector {conn!r}: {'system' if elem is None else 'element'} {owner.name!r} "
                "declares no "
                f"such connector{did_you_mean(conn, owner.connectors)}"
            )
        return owner.connectors[conn]

    def connection(self, c: Node, s: System) -> tuple[Connector, Connector, Any, Node]:
        """Read one connection: its two connectors, its transformation and the node.

        Parameters
        ----------
        c : Node
            The ssd:Connection element.
        s : System
            The system holding it.
        """
        for key in ("startIndices", "endIndices"):
            if c.get(key) is not None:
                raise c.refuse(f"{key}: connections of array elements are not supported.")
        a = self.endpoint(s, c.get("startElement"), c.get("startConnector"), c, "start")
        b = self.endpoint(s, c.get("endElement"), c.get("endConnector"), c, "end")

        def role(x: Connector) -> tuple[str, str]:
            return ("system" if x.owner is s else "element", x.kind)

        if role(a) in SOURCE and role(b) in DEST:
            src, dst = a, b
        elif role(b) in SOURCE and role(a) in DEST:
            src, dst = b, a
        else:
            raise c.refuse(
                f"connects {_label(a, s)} ({role(a)[0]} {a.kind}) and {_label(b, s)} "
                f"({role(b)[0]} {b.kind}), "
                "which the SSD's Allowed Connections table does not permit."
            )
        if src.kind == "calculatedParameter":
            raise c.refuse(
                "connections from calculated parameters are not supported (they need a propagation "
                "at initialization)."
            )
        # every FMI type flows (Integer, Boolean, Enumeration, String too): the leaf-to-leaf connection
        # gets the scenario connections' type rules and casts (cosim.engine.model.system.check_types)
        suppress = _bool(c.get("suppressUnitConversion", "false"), c, "suppressUnitConversion")
        lt = U.IDENTITY
        for t in c.children:
            if t.tag in ("ssc:LinearTransformation", "ssd:LinearTransformation"):
                typed = [x for x in (src, dst) if x.type is not None and x.type not in REAL]
                if typed:  # SSC: "valid for ... a continuous type"
                    raise t.refuse(
                        f"a linear transformation applies to Real signals; {_label(typed[0], s)} is "
                        f"{typed[0].type}."
                    )
                lt = (
                    _float(t.get("factor", "1.0"), t, "factor"),
                    _float(t.get("offset", "0.0"), t, "offset"),
                )
            elif t.tag.endswith("MappingTransformation"):
                raise t.refuse(
                    "mapping transformations of connections (value tables of Integer, Boolean or "
                    "Enumeration signals) are not supported; connect the signals directly."
                )
            elif t.tag not in _IGNORED:
                raise t.refuse("is not supported by cosim's SSP import.")
        # the unit conversion depends on the whole path through system connectors: see trace()
        return src, dst, (lt, suppress), c

    def connections(self, top: System) -> list[dict[str, Any]]:
        """Leaf-to-leaf connections: flows through system connectors traced and their maps composed."""
        inbound: dict[int, tuple[Connector, Any, Node]] = {}
        flows: list[tuple[Connector, Connector, Any, Node]] = []

        def collect(s: System) -> None:
            for src, dst, m, node in s.flows:
                if id(dst) in inbound:
                    raise node.refuse(
                        f"{dst.name!r} of {dst.owner.name!r} already has an inbound connection (line "
                        f"{inbound[id(dst)][2].line}); the standard allows exactly one."
                    )
                inbound[id(dst)] = (src, m, node)
                flows.append((src, dst, m, node))
            for e in s.elements.values():
                if isinstance(e, System):
                    collect(e)

        collect(top)
        out = []
        for _src, dst, _m, _node in flows:
            if not isinstance(dst.owner, Component) or dst.kind != "input":
                continue  # system connectors are traced through; parameters were bound in bind()
            src, m = self.trace(dst, inbound)
            if src is None:
                continue  # fed by an unconnected system input: stays at the FMU's start value
            con: dict[str, Any] = {
                "from": f"{src.owner.flat}.{src.name}",
                "to": f"{dst.owner.flat}.{dst.name}",
            }
            if m[0] != 1.0:
                con["factor"] = m[0]
            if m[1] != 0.0:
                con["offset"] = m[1]
            out.append(con)
        return out

    def trace(self, dst: Connector, inbound) -> tuple[Connector | None, tuple[float, float]]:
        """The component output feeding ``dst`` and the affine map along the way.

        Each hop converts the value from the unit it carries to the unit of the connector it reaches
        (a connector without a unit passes it on unchanged), unless the hop suppresses unit
        conversion, then applies the hop's linear transformation (SSD: Connection).
        """
        chain = []
        seen = set()
        while True:
            entry = inbound.get(id(dst))
            if entry is None:
                return None, U.IDENTITY
            src, hop, node = entry
            chain.append((src, dst, hop, node))
            if isinstance(src.owner, Component):
                if src.kind not in ("output",):
                    raise node.refuse(
                        f"{src.name!r} of {src.owner.name!r} is {src.kind}: only outputs feed inputs "
                        "during a run in cosim."
                    )
                break
            if id(src) in seen:
                raise node.refuse("is part of a loop of system connectors.")
            seen.add(id(src))
            dst = src
        chain.reverse()
        m, unit = U.IDENTITY, chain[0][0].unit
        for a, b, (lt, suppress), node in chain:
            conv = U.IDENTITY
            if b.unit is not None:
                conv = U.IDENTITY if suppress else U.conversion(unit, b.unit)
                if conv is None:
                    raise node.refuse(
                        f"cannot convert unit {unit.name!r} of {a.owner.name}.{a.name} to {b.unit.name!r} "
                        f"of {b.owner.name}.{b.name}: different base units. Fix the units or set "
                        "suppressUnitConversion."
                    )
                unit = b.unit
            m = U.compose(m, U.compose(conv, lt))
        return chain[0][0], m

    # --- parameters --------------------------------------------------------------------
    def bind(self, e: Element, depth: int) -> None:
        """Collect the parameter assignments of ``e`` and its sub-elements (applied in component_table)."""
        if isinstance(e, System):
            for sub in e.elements.values():
                self.bind(sub, depth + 1)
        for bs in e.node.findall("ssd:ParameterBindings"):
            for b in bs.findall("ssd:ParameterBinding"):
                for name, value, node in self.binding(b, e):
                    self._seq += 1
                    self.assign(e, name, value, node, (depth, self._seq))

    def binding(self, b: Node, e: Element) -> list[tuple[str, tuple[str, Any, U.Unit | None], Node]]:
        """Read one parameter binding (inline or an SSV file, with its SSM mapping).

        Parameters
        ----------
        b : Node
            The ssd:ParameterBinding element.
        e : Element
            The element it binds.
        """
        typ = b.get("type", "application/x-ssp-parameter-set")
        if typ != "application/x-ssp-parameter-set":
            raise b.refuse(
                f"parameter source type {typ!r} is not supported (application/x-ssp-parameter-set)."
            )
        if b.get("sourceBase", "SSD") != "SSD":
            raise b.refuse('sourceBase="component" (parameter files inside an FMU) is not supported.')
        src = b.get("source")
        inline = b.find("ssd:ParameterValues")
        if src is not None and inline is not None:
            raise b.refuse("has both a source and inline ssd:ParameterValues; the standard allows one.")
        if src is not None:
            target = self.pkg.resolve(src, self.ssd_name, b.where())
            if not isinstance(target, str):
                raise b.refuse(f"source {src!r}: parameter files must be inside the SSP package.")
            pset = self.xml(target, b.where())
        elif inline is not None and inline.find("ssv:ParameterSet") is not None:
            pset = inline.find("ssv:ParameterSet")
        else:
            raise b.refuse("has neither a source nor an inline ssv:ParameterSet.")
        values = read_parameter_set(pset)
        prefix = b.get("prefix", "") or ""
        values = [(prefix + n, v, node) for n, v, node in values]
        mapping = b.find("ssd:ParameterMapping")
        if mapping is None:
            return values
        if (
            mapping.get("type", "application/x-ssp-parameter-mapping")
            != "application/x-ssp-parameter-mapping"
        ):
            raise mapping.refuse(
                "parameter mapping types other than application/x-ssp-parameter-mapping are not supported."
            )
        if mapping.get("sourceBase", "SSD") != "SSD":
            raise mapping.refuse('sourceBase="component" is not supported.')
        if mapping.get("source") is not None:
            target = self.pkg.resolve(mapping.get("source"), self.ssd_name, mapping.where())
            if not isinstance(target, str):
                raise mapping.refuse("parameter mapping files must be inside the SSP package.")
            ssm = self.xml(target, mapping.where())
        else:
            ssm = mapping.find("ssm:ParameterMapping")
            if ssm is None:
                raise mapping.refuse("has neither a source nor an inline ssm:ParameterMapping.")
        if ssm.tag != "ssm:ParameterMapping":
            raise ssm.refuse("is not an SSM: the root element must be ssm:ParameterMapping.")
        by_name = {n: (v, node) for n, v, node in values}
        mapped = []
        for entry in ssm.findall("ssm:MappingEntry"):
            source, target_name = entry.get("source"), entry.get("target")
            if not source or not target_name:
                raise entry.refuse("needs both source and target.")
            if source not in by_name:  # the prefix is applied before mapping (SSD: ParameterBinding prefix)
                continue  # maps a parameter the source does not provide
            (typ_, raw, unit), node = by_name[source]
            suppress = _bool(entry.get("suppressUnitConversion", "false"), entry, "suppressUnitConversion")
            value = (typ_, raw, None if suppress else unit)
            for t in entry.children:
                value = _mapping_transform(t, value)
            mapped.append((target_name, value, entry))
        return mapped

    def assign(self, e: Element, name: str, value, node: Node, prio: tuple[int, int]) -> None:
        """Apply one named value at element ``e`` (hierarchical names for systems; punning applies to all)."""
        hits = self._resolve(e, name)
        if not hits:
            self.unmatched.append(f"{node.file}, line {node.line}: {name!r}")
        for comp, var in hits:
            self.assignments.append((prio, comp, var, value, node))

    def _resolve(self, e: Element, name: str) -> list[tuple[Component, str]]:
        if isinstance(e, Component):
            return [(e, name)] if name in e.variables else []
        assert isinstance(e, System)
        hits: list[tuple[Component, str]] = []
        if name in e.connectors:  # a system connector: its value flows to the element connectors it feeds
            con = e.connectors[name]
            for src, dst, _m, _node in e.flows:
                if src is con and isinstance(dst.owner, Component):
                    hits.append((dst.owner, dst.name))
                elif src is con and isinstance(dst.owner, System):
                    hits += self._resolve(dst.owner, dst.name)
        for sub_name, sub in e.elements.items():
            if name.startswith(sub_name + "."):
                hits += self._resolve(sub, name[len(sub_name) + 1 :])
        return hits

    def component_table(self, c: Component) -> dict[str, Any]:
        """The scenario ``[components.<name>]`` table of a component: its FMU file, kind and parameters."""
        params: dict[str, Any] = {}
        # lower hierarchy levels first, so system-level bindings (and later bindings) win
        for _prio, comp, var, value, node in sorted(
            (a for a in self.assignments if a[1] is c), key=lambda a: (-a[0][0], a[0][1])
        ):
            params[var] = _convert(comp, var, value, node)
        table: dict[str, Any] = {"fmu": str(c.info.path), "parameters": params}
        if c.kind is not None:
            table["kind"] = c.kind
        return table

    def default_record(self, top: System) -> dict[str, str]:
        """Without our annotation: every Real output connector of every component (``comp.connector``)."""
        rec = {}
        for c in self.components:
            for con in c.connectors.values():
                if con.kind == "output" and c.variables[con.name].type in REAL:
                    rec[f"{c.flat}.{con.name}"] = f"{c.flat}.{con.name}"
        return rec


def _dotted(path: tuple[str, ...]) -> str:
    """An element's place for messages: ``'plant' of system 'sub'`` or ``'sub.plant'`` at the top."""
    if len(path) == 1:
        return repr(path[0])
    return f"{path[-1]!r} of system {'.'.join(path[:-1])!r}"


def _family(t: str) -> str:
    if t in REAL:
        return "real"
    if t in INTEGER or t == "Enumeration":
        return "integer" if t != "Enumeration" else "enumeration"
    return t.lower()


def _label(x: Connector, s: System) -> str:
    return x.name if x.owner is s else f"{x.owner.name}.{x.name}"


def read_parameter_set(pset: Node) -> list[tuple[str, tuple[str, Any, U.Unit | None], Node]]:
    """The parameters of an ``ssv:ParameterSet``: (name, (type, raw value, unit), element)."""
    if pset.tag != "ssv:ParameterSet":
        raise pset.refuse("is not an SSV: the root element must be ssv:ParameterSet.")
    ssv_units = {}
    for us in pset.findall("ssv:Units"):
        for u in us.findall("ssc:Unit"):
            ssv_units[u.get("name")] = U.from_ssc(u)
    out = []
    seen = set()
    for ps in pset.findall("ssv:Parameters"):
        for p in ps.findall("ssv:Parameter"):
            name = p.get("name")
            if not name:
                raise p.refuse("has no name.")
            if name in seen:
                raise p.refuse(f"parameter {name!r} appears twice; names must be unique in a parameter set.")
            seen.add(name)
            typed = [c for c in p.children if c.tag.startswith("ssv:") and c.tag[4:] in TYPES]
            if len(typed) != 1:
                raise p.refuse(
                    f"parameter {name!r} needs exactly one type element (ssv:Real, ssv:Integer, ...)."
                )
            t = typed[0]
            if p.find("ssv:Dimension") is not None:
                raise p.refuse(f"parameter {name!r}: array parameters are not supported.")
            unit = None
            if t.get("unit") is not None:
                if t.get("unit") not in ssv_units:
                    raise t.refuse(f"unit {t.get('unit')!r} is not defined in the parameter set's ssv:Units.")
                unit = ssv_units[t.get("unit")]
            out.append((name, (t.tag[4:], t.get("value"), unit), t))
    return out


def _mapping_transform(t: Node, value):
    typ, raw, unit = value
    if t.tag == "ssc:LinearTransformation":
        if typ not in REAL:
            raise t.refuse(f"a linear transformation applies to Real parameters, not {typ}.")
        f, o = _float(t.get("factor", "1.0"), t, "factor"), _float(t.get("offset", "0.0"), t, "offset")
        return ("Real", ("linear", raw, f, o), unit)
    if t.tag in ("ssc:IntegerMappingTransformation", "ssc:BooleanMappingTransformation"):
        table = {e.get("source"): e.get("target") for e in t.findall("ssc:MapEntry")}
        if raw in table:
            raw = table[raw]
        return (typ, raw, unit)
    if t.tag == "ssc:EnumerationMappingTransformation":
        raise t.refuse("enumeration parameters are not supported.")
    if t.tag in _IGNORED:
        return value
    raise t.refuse("is not supported in a mapping entry.")


def _typed(raw: str | None, typ: str, node: Node) -> Any:
    if typ in REAL:
        return _float(raw, node, "value")
    if typ in INTEGER:
        try:
            return int(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise node.refuse(f"value must be an integer, got {raw!r}.") from None
    if typ == "Boolean":
        return _bool(raw, node, "value")
    if typ == "String":
        return raw
    raise node.refuse(f"{typ} values are not supported.")


def _convert(comp: Component, var_name: str, value, node: Node) -> Any:
    """A parameter value for FMU variable ``var_name``: type checked, unit converted, transformed."""
    typ, raw, unit = value
    var = comp.variables[var_name]
    where = f"parameter {var_name!r} of component {comp.flat!r}"
    settable = var.causality in ("parameter", "input") or (
        var.variability != "constant" and var.initial in ("exact", "approx", None) and var.start is not None
    )
    if not settable or var.variability == "constant":
        raise node.refuse(
            f"{where}: the FMU variable (causality {var.causality}, variability {var.variability}) "
            "cannot be parameterized (SSD ParameterBindings: variability != constant and "
            "initial exact or approx)."
        )
    fam = _family(var.type)
    lin = None
    if isinstance(raw, tuple) and raw and raw[0] == "linear":
        _, raw, *lin = raw
    if fam == "real":
        if typ not in REAL and typ not in INTEGER:
            raise node.refuse(f"{where}: the FMU variable is {var.type}; a {typ} value cannot be applied.")
        v = _typed(raw, "Real", node)
        conv = U.conversion(unit, comp.fmu_units.get(var.unit)) if unit is not None else U.IDENTITY
        if conv is None:
            raise node.refuse(
                f"{where}: unit {unit.name!r} cannot be converted to the variable's unit {var.unit!r}."
            )
        if conv != U.IDENTITY:
            v = conv[0] * v + conv[1]
        if lin:
            v = lin[0] * v + lin[1]
        return v
    if lin:
        raise node.refuse(f"{where}: a linear transformation applies to Real parameters only.")
    if fam == "integer":
        if typ not in INTEGER:
            raise node.refuse(
                f"{where}: the FMU variable is {var.type}; give an integer (ssv:Integer), not {typ}."
            )
        return _typed(raw, "Integer", node)
    if fam == "boolean":
        if typ != "Boolean":
            raise node.refuse(f"{where}: the FMU variable is Boolean; give ssv:Boolean, not {typ}.")
        return _typed(raw, "Boolean", node)
    raise node.refuse(
        f"{where}: {var.type} variables cannot be parameterized by cosim (numbers and booleans only)."
    )


def read_ssv_file(path: Path, where: str) -> list[tuple[str, tuple[str, Any, U.Unit | None], Node]]:
    """An SSV file given next to a scenario (``[system] ssv = [...]``)."""
    if not path.is_file():
        raise UserError(f"{where}: SSV file {str(path)!r} does not exist.")
    if path.stat().st_size > MAX_XML_BYTES:
        raise UserError(f"{path}: larger than the {MAX_XML_BYTES >> 20} MiB limit.")
    return read_parameter_set(parse(path.read_bytes(), str(path)))


def import_ssp(
    path: str | Path, ssv: list[Path] | tuple[Path, ...] = (), variant: str | None = None, where: str = ""
) -> Imported:
    """Import an .ssp archive or unpacked SSP folder (``UserError`` naming element and line on refusal).

    Parameters
    ----------
    path
        The .ssp file or a folder with ``SystemStructure.ssd``.
    ssv
        Extra SSV files, applied after every binding of the SSD with hierarchical names from the root
        system (so they take precedence, like a binding on the root system placed last).
    variant
        Another SSD of the package (SSP chapter 3): its file name (``VarB.ssd`` or ``VarB``) or its
        ``name`` attribute.
    """
    from cosim.engine.ssp.package import open_package

    pkg = open_package(path)
    ssd_name = SSD
    if variant:
        names = pkg.ssd_names()
        cands = [n for n in names if n in (variant, f"{variant}.ssd")]
        if not cands:
            for n in names:
                root = parse(pkg.read(n, MAX_XML_BYTES), pkg.label(n))
                if root.get("name") == variant:
                    cands.append(n)
                    break
        if not cands:
            raise UserError(
                f"{where or path}: no SSD variant {variant!r} in {path}{did_you_mean(variant, names)}"
            )
        ssd_name = cands[0]
    return Reader(pkg, ssd_name, [Path(f) for f in ssv], where or str(path)).read()
