"""A small, safe, line-aware XML reader for SSD, SSV and SSM files (stdlib expat).

SSP files come from vendors and are untrusted.  We parse them with expat and
refuse any document type declaration outright: SSP files never need one,
and it is what XML external entities (XXE) and entity-expansion bombs
("billion laughs") are built from.  Every element keeps the line it starts
on, so a refusal can name the element and its line.
"""

from __future__ import annotations

import xml.parsers.expat
from dataclasses import dataclass, field

from cosim.engine.errors import UserError

#: the SSP 1.0 namespaces (the SSP 2.0 files keep the same SSP1 namespace URIs)
NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "cosim": "urn:jitter-cosim:ssp:1",  # our annotation (cosim.engine.ssp.read.ANNOTATION)
}
_PREFIX = {uri: p for p, uri in NS.items()}
#: largest XML file we read (an SSD with thousands of connectors is a few MB)
MAX_XML_BYTES = 64 << 20
#: deepest element nesting accepted: a system nested in a system is 2 levels, so this allows ~100 levels
#: of systems, and the readers (recursive over systems) stay far from Python's recursion limit
MAX_XML_DEPTH = 200


@dataclass
class Node:
    """One XML element: ``tag`` as ``"ssd:System"`` (prefix of the SSP namespace), attributes, line."""

    tag: str
    attrib: dict[str, str]
    line: int
    file: str
    children: list[Node] = field(default_factory=list)

    def get(self, key: str, default: str | None = None) -> str | None:
        """An attribute's value.

        Parameters
        ----------
        key : str
            The attribute.
        default : str or None
            Returned when it is absent.
        """
        return self.attrib.get(key, default)

    def find(self, tag: str) -> Node | None:
        """The first child with this tag, or None.

        Parameters
        ----------
        tag : str
            A qualified tag, e.g. ``ssd:Connectors``.
        """
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[Node]:
        """Every child with this tag.

        Parameters
        ----------
        tag : str
            A qualified tag.
        """
        return [c for c in self.children if c.tag == tag]

    def where(self) -> str:
        """File, line and tag of the element, for messages."""
        return f"{self.file}, line {self.line}: <{self.tag}>"

    def refuse(self, why: str) -> UserError:
        """A ``UserError`` naming this element, its file and line."""
        return UserError(f"{self.where()} {why}")


def _tag(name: str) -> str:
    uri, sep, local = name.rpartition(" ")
    if not sep:
        return local
    return f"{_PREFIX.get(uri, '{' + uri + '}')}:{local}"


def parse(data: bytes, file: str) -> Node:
    """Parse ``data`` (the bytes of ``file``, for messages) into a :class:`Node` tree.

    Raises ``UserError`` for malformed XML (with the line), any DOCTYPE or
    entity declaration, files over ``MAX_XML_BYTES`` and elements nested over ``MAX_XML_DEPTH``.
    """
    if len(data) > MAX_XML_BYTES:
        raise UserError(
            f"{file}: {len(data)} bytes is over the {MAX_XML_BYTES >> 20} MiB limit for SSP XML files."
        )
    p = xml.parsers.expat.ParserCreate(namespace_separator=" ")
    stack: list[Node] = []
    root: list[Node] = []

    def refuse_dtd(*args) -> None:
        raise UserError(
            f"{file}, line {p.CurrentLineNumber}: refusing a document type declaration (<!DOCTYPE>); SSP "
            "files need none, and entity declarations are how XML external-entity and entity-expansion "
            "attacks work."
        )

    def start(name: str, attrs: dict[str, str]) -> None:
        if len(stack) >= MAX_XML_DEPTH:
            raise UserError(f"{file}, line {p.CurrentLineNumber}: elements nested over {MAX_XML_DEPTH} deep "
                            "(systems inside systems); flatten the system hierarchy.")
        node = Node(_tag(name), {_tag(k): v for k, v in attrs.items()}, p.CurrentLineNumber, file)
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)

    def end(name: str) -> None:
        stack.pop()

    p.StartDoctypeDeclHandler = refuse_dtd
    p.EntityDeclHandler = refuse_dtd
    p.ExternalEntityRefHandler = refuse_dtd
    p.StartElementHandler = start
    p.EndElementHandler = end
    try:
        p.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise UserError(
            f"{file}, line {exc.lineno}: not well-formed XML ({xml.parsers.expat.errors.messages[exc.code]})."
        ) from None
    return root[0]


__all__ = ["MAX_XML_BYTES", "MAX_XML_DEPTH", "NS", "Node", "parse"]
