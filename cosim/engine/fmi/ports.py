"""The ports of one FMU: its inputs and outputs by scenario name, array elements, types, dependencies.

Built from the model description alone (no binary is loaded).  A scenario may
name a variable by an alias (``[components.X] inputs/outputs``); every accepted
name maps to one canonical port (``canon``), so a variable is exchanged once per
step.  An FMI 3 array variable is exchanged as its elements, each a port named
as FMI writes elements (``y[2]``, ``A[1,3]``: 1-based, row-major).
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.fmi.shapes import ELEMENT, element_names, shape_str
from cosim.engine.fmi.types import CANON, REAL_TYPES, REFUSED_TYPES
from cosim.engine.model.suggest import did_you_mean


class Ports:
    """Port names -> FMU variables of one FMU.

    Parameters
    ----------
    md
        The FMU's model description (fmpy).
    shapes
        Variable name -> shape of each FMI 3 array variable.
    inputs, outputs
        Port alias -> FMU variable name (``[components.X] inputs/outputs``).
    where
        "file: [components.x]" prefix for error messages.
    vr_type
        The ctypes type of a value reference (``c_uint`` in FMI 2, ``c_uint32`` in FMI 3).
    """

    def __init__(
        self,
        md: Any,
        shapes: dict[str, tuple[int, ...]],
        inputs: dict[str, str] | None,
        outputs: dict[str, str] | None,
        where: str,
        vr_type: Any,
    ) -> None:
        self.variables = {v.name: v for v in md.modelVariables}
        self.shapes, self.where, self.vr_type = shapes, where, vr_type
        in_vars = [v.name for v in md.modelVariables if v.causality == "input"]
        out_vars = [v.name for v in md.modelVariables if v.causality == "output"]
        #: port name (alias or variable name) -> variable name
        self.port_var: dict[str, str] = {n: n for n in in_vars + out_vars}
        #: an array port's element (``y[2]``, ``A[1,3]``) -> its 0-based row-major index in the array
        self.elem_index: dict[str, int] = {}
        #: array port name (alias or variable name) -> its element ports, row-major
        self.whole: dict[str, list[str]] = {}
        tables = (("inputs", inputs or {}, in_vars), ("outputs", outputs or {}, out_vars))
        for table, mapping, allowed in tables:
            for alias, var in mapping.items():
                if var not in allowed:
                    raise UserError(
                        f"{where} key '{table}.{alias}': the FMU has no {table[:-1]} variable "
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
            if v in shapes:
                del self.port_var[p]
                names = element_names(p, shapes[v])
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
        self.deps: dict[str, set[str]] = {}
        for u in md.outputs:
            if u.dependencies is None:
                self.deps[u.variable.name] = set(in_vars)
            else:
                self.deps[u.variable.name] = {d.name for d in u.dependencies if d.causality == "input"}

    def var(self, port_or_var: str) -> Any:
        """The model variable of a port (or of a variable name)."""
        return self.variables[self.port_var.get(port_or_var, port_or_var)]

    def expand(self, port: str, where: str = "", key: str = "") -> list[str]:
        """The element ports of ``port``: an array's all (row-major), an element or a scalar itself.

        An element outside the array (``y[0]``, ``y[r + 1]``) is a ``UserError`` naming ``key``.
        """
        if port in self.whole:
            return list(self.whole[port])
        m = ELEMENT.match(port)
        if m and m["base"] in self.whole and port not in self.port_var:
            var = self.port_var[self.whole[m["base"]][0]]
            shape = self.shapes[var]
            raise UserError(
                f"{where or self.where} key {key!r}: {port!r} is not an element of array {m['base']!r} "
                f"of shape {shape_str(shape)}: elements are 1-based, {m['base']}[1] .. "
                f"{m['base']}[{','.join(str(k) for k in shape)}]."
            )
        return [self.canon.get(port, port)]

    def array_of(self, port: str) -> str | None:
        """The array variable an element port belongs to (None for a scalar port)."""
        return self.port_var.get(port) if port in self.elem_index else None

    def feedthrough(self, out_port: str) -> tuple[str, ...]:
        """Input ports whose current value the output ``out_port`` depends on (direct feedthrough)."""
        ins = self.deps.get(self.port_var[out_port], set())
        return tuple(p for p in self.input_ports if self.port_var[p] in ins)

    def is_real(self, port: str) -> bool:
        """Whether the port is an FMI 2 Real / FMI 3 Float64."""
        return self.var(port).type in REAL_TYPES

    def port_type(self, port: str, where: str = "") -> str:
        """The port's FMI 3 type name (FMI 2 Real/Integer as Float64/Int32); Clock, Binary arrays refused."""
        var = self.var(port)
        t = CANON.get(var.type, var.type)
        if t in REFUSED_TYPES:
            raise UserError(f"{where or self.where}: {port!r} is a {t} variable: {REFUSED_TYPES[t]}.")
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

    def unit(self, port: str) -> str | None:
        """The port's declared unit (None without one)."""
        return getattr(self.var(port), "unit", None)

    def vr(self, port_or_var: str) -> int:
        """The value reference of a port or variable."""
        return self.var(port_or_var).valueReference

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
                    raise RuntimeError(f"{self.where}: array {var!r} not whole and in order: {ports}")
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
