"""Malformed, unsafe and unsupported SSPs: exit 2 with a message naming the element and its line.

Each case changes the hand-written SSP of ssp_handmade.py in one place and
runs ``cosim validate`` on it (in process: the refusal happens before any FMU
binary is loaded); one case also goes through a real ``cosim run`` process.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import ssp_handmade as hand

from cosim import fmus
from cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent
SSD = hand.SSD_TEXT


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


def _insert_after(needle: str, text: str) -> str:
    i = SSD.index(needle) + len(needle)
    return SSD[:i] + text + SSD[i:]


SIGDICT = _insert_after(
    "</ssd:Connections>\n  </ssd:System>",
    "",
).replace(
    "  </ssd:System>\n  <ssd:Units>",
    '    <ssd:SignalDictionaries>\n      <ssd:SignalDictionary name="bus" source="resources/bus.ssb"/>\n'
    "    </ssd:SignalDictionaries>\n  </ssd:System>\n  <ssd:Units>",
)
SIGREF = SSD.replace(
    '    </ssd:Elements>\n    <ssd:Connections>\n      <ssd:Connection startElement="dist"',
    '      <ssd:SignalDictionaryReference name="busref" dictionary="bus"/>\n'
    '    </ssd:Elements>\n    <ssd:Connections>\n      <ssd:Connection startElement="dist"',
)
NON_FMU = SSD.replace(
    'name="plant" source="resources/NominalPlant3.fmu"',
    'name="plant" type="application/x-ssp-definition" source="resources/NominalPlant3.fmu"',
)
BAD_KIND = SSD.replace(
    '<ssd:Connector name="y" kind="output"><ssc:Real/>', '<ssd:Connector name="y" kind="input"><ssc:Real/>'
)
BAD_CONN = SSD.replace('endElement="plant" endConnector="u"/>', 'endElement="plant" endConnector="uu"/>')
BAD_UNIT = SSD.replace('<ssc:BaseUnit rad="1" factor="0.001"/>', '<ssc:BaseUnit m="1" factor="0.001"/>')
TRAVERSAL_SRC = SSD.replace('source="resources/Disturbance.fmu"', 'source="../Disturbance.fmu"')
MALFORMED = SSD.replace(
    '</ssd:Elements>\n    <ssd:Connections>\n      <ssd:Connection startElement="dist"',
    '<ssd:Elements>\n    <ssd:Connections>\n      <ssd:Connection startElement="dist"',
)
BOMB = SSD.replace(
    '<?xml version="1.0" encoding="UTF-8"?>\n',
    '<?xml version="1.0" encoding="UTF-8"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
    ' <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">\n]>\n',
).replace('name="handmade"', 'name="&lol2;"')
XXE = SSD.replace(
    '<?xml version="1.0" encoding="UTF-8"?>\n',
    '<?xml version="1.0" encoding="UTF-8"?>\n<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>\n',
).replace('name="handmade"', 'name="&e;"')
STRING_PARAM = SSD.replace(
    '<ssv:Parameter name="phi_1"><ssv:Real value="0.25"/>',
    '<ssv:Parameter name="phi_1"><ssv:String value="quarter"/>',
)

#: case -> (SSD text, text that must be in the message, the line it must name or None)
CASES = {
    "signal_dictionary": (
        SIGDICT,
        "ssd:SignalDictionaries",
        hand.line_of(SIGDICT, "<ssd:SignalDictionaries>"),
    ),
    "signal_dictionary_reference": (
        SIGREF,
        "ssd:SignalDictionaryReference",
        hand.line_of(SIGREF, "<ssd:SignalDictionaryReference"),
    ),
    "non_fmu_component": (
        NON_FMU,
        "application/x-ssp-definition",
        hand.line_of(NON_FMU, '<ssd:Component name="plant"'),
    ),
    "connector_kind": (
        BAD_KIND,
        "causality 'output'",
        hand.line_of(BAD_KIND, '<ssd:Connector name="y" kind="input"'),
    ),
    "unknown_connector": (BAD_CONN, "endConnector 'uu'", hand.line_of(BAD_CONN, 'endConnector="uu"')),
    "incompatible_units": (
        BAD_UNIT,
        "different base units",
        hand.line_of(BAD_UNIT, '<ssd:Connection startElement="dist"'),
    ),
    "source_leaves_package": (
        TRAVERSAL_SRC,
        "leaves the SSP package",
        hand.line_of(TRAVERSAL_SRC, '<ssd:Component name="dist"'),
    ),
    "malformed_xml": (MALFORMED, "not well-formed", None),
    "billion_laughs": (BOMB, "document type declaration", 2),
    "external_entity": (XXE, "document type declaration", 2),
    "string_parameter": (STRING_PARAM, "String", hand.line_of(STRING_PARAM, '<ssv:String value="quarter"/>')),
}


def _validate(capsys, path: Path) -> tuple[int, str]:
    rc = main(["validate", str(path)])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("case", sorted(CASES))
def test_refused_with_element_and_line(tmp_path, capsys, case):
    ssd, expect, line = CASES[case]
    rc, err = _validate(capsys, hand.write_ssp(tmp_path / f"{case}.ssp", ssd=ssd))
    assert rc == 2, err
    assert err.startswith("error: ") and "Traceback" not in err
    assert expect in err, err
    assert f"{case}.ssp" in err  # names the file
    if line is not None:
        assert f"line {line}:" in err, err


@pytest.mark.process
def test_the_refused_cases_differ_from_a_valid_ssp(tmp_path, capsys):
    """The unchanged SSP validates, so each case above fails for the change it makes."""
    rc, err = _validate(capsys, hand.write_ssp(tmp_path / "ok.ssp"))
    assert rc == 0, err


def _zip_with(path: Path, entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in hand.files().items():
            z.writestr(name, data)
        for info, data in entries:
            z.writestr(info, data)
    return path


def test_archive_traversal_entry_refused(tmp_path, capsys):
    rc, err = _validate(capsys, _zip_with(tmp_path / "trav.ssp", [("../evil.txt", b"escaped")]))
    assert rc == 2 and "'../evil.txt'" in err and "leaving the archive" in err, err
    assert not (tmp_path / "evil.txt").exists()


def test_archive_symlink_entry_refused(tmp_path, capsys):
    link = zipfile.ZipInfo("resources/passwd")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    rc, err = _validate(capsys, _zip_with(tmp_path / "link.ssp", [(link, b"/etc/passwd")]))
    assert rc == 2 and "symbolic link" in err, err


def test_archive_zip_bomb_refused(tmp_path, capsys):
    rc, err = _validate(capsys, _zip_with(tmp_path / "bomb.ssp", [("resources/zeros.bin", bytes(8 << 20))]))
    assert rc == 2 and "compressed over" in err, err


def test_archive_without_ssd_refused(tmp_path, capsys):
    path = hand.write_ssp(tmp_path / "nossd.ssp", drop=("SystemStructure.ssd",))
    rc, err = _validate(capsys, path)
    assert rc == 2 and "no SystemStructure.ssd" in err, err


def test_not_a_zip_refused(tmp_path, capsys):
    (tmp_path / "text.ssp").write_text("hello")
    rc, err = _validate(capsys, tmp_path / "text.ssp")
    assert rc == 2 and "not a zip archive" in err, err


@pytest.mark.process
def test_cosim_run_process_refuses_with_exit_2(tmp_path):
    """Through a real ``cosim run`` process: exit 2, the message, no traceback, no run folder."""
    ssp = hand.write_ssp(tmp_path / "sig.ssp", ssd=SIGDICT)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COSIM_CACHE": str(tmp_path / "cache")}
    p = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert "ssd:SignalDictionaries" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "r").exists()


def test_fmu_archives_get_the_same_zip_bomb_limit(tmp_path):
    """The limits live in cosim.engine.fmi.archive and apply to FMUs as to SSPs (one implementation)."""
    from cosim.engine.errors import UserError
    from cosim.engine.fmi.archive import check_fmu_archive

    bomb = tmp_path / "bomb.fmu"
    with zipfile.ZipFile(fmus.fmu_path("NominalPlant3", 2, "cs")) as zin, zipfile.ZipFile(
        bomb, "w", zipfile.ZIP_DEFLATED
    ) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        zout.writestr("resources/zeros.bin", bytes(8 << 20))
    with pytest.raises(UserError, match="refusing FMU .* compressed over 200:1"):
        check_fmu_archive(bomb)
