"""SSP systems as other tools write them (issue 23): typed signals, lenient reading, defaults, schemas.

The systems are written here by hand from the standard's text around the project's own test FMU
TypedPorts (fmus/c/test_types.c, FMI 2 CS: a port of every FMI 2 type) and the hand-made SSP of
ssp_handmade.py.  Each typed system runs against the same system written as a TOML scenario (whose
connections' type rules and casts test_cosim_types.py checks against fmpy), bit for bit.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import ssp_handmade as hand
import testfmus

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent

#: a's outputs -> b's inputs: Integer, Boolean, String, Enumeration, and Integer into Real (exact)
LINKS = (("k_out", "k_in"), ("flag", "b_in"), ("label", "s_in"), ("mode", "e_in"), ("count", "u"))
TYPES = {"k_out": "Integer", "k_in": "Integer", "flag": "Boolean", "b_in": "Boolean", "label": "String",
         "s_in": "String", "mode": "Enumeration", "e_in": "Enumeration", "count": "Integer", "u": "Real",
         "y": "Real", "e_out": "Enumeration"}
KIND = {"k_out": "output", "flag": "output", "label": "output", "mode": "output", "count": "output",
        "y": "output", "e_out": "output", "k_in": "input", "b_in": "input", "s_in": "input", "e_in": "input",
        "u": "input"}


def _connector(name: str, unit: str | None = None) -> str:
    t = TYPES[name]
    attrs = ' name="Mode"' if t == "Enumeration" else (f' unit="{unit}"' if unit is not None else "")
    return f'<ssd:Connector name="{name}" kind="{KIND[name]}"><ssc:{t}{attrs}/></ssd:Connector>'


def typed_ssd(links=LINKS, experiment: str = '<ssd:DefaultExperiment startTime="0.0" stopTime="1.0"/>',
              extra_connection: str = "", y_unit: str | None = None) -> str:
    a = sorted({x for x, _ in links} | {"y"})
    b = sorted({y for _, y in links} | {"y", "e_out"})
    cons = "\n".join(f'      <ssd:Connection startElement="a" startConnector="{x}" endElement="b" '
                     f'endConnector="{y}"/>' for x, y in links)

    def comp(name: str, ports: list[str]) -> str:
        return (f'      <ssd:Component name="{name}" source="resources/TypedPorts.fmu">\n'
                '        <ssd:Connectors>'
                + "".join(_connector(p, y_unit if p == "y" else None) for p in ports)
                + "</ssd:Connectors>\n      </ssd:Component>")

    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="{hand.SSC}" xmlns:ssd="{hand.SSD_NS}" version="1.0" name="typed">
  <ssd:System name="top">
    <ssd:Elements>
{comp("a", a)}
{comp("b", b)}
    </ssd:Elements>
    <ssd:Connections>
{cons}
{extra_connection}
    </ssd:Connections>
  </ssd:System>
  <ssd:Enumerations>
    <ssc:Enumeration name="Mode"><ssc:Item name="low" value="1"/><ssc:Item name="mid" value="2"/>"""\
        """<ssc:Item name="high" value="3"/></ssc:Enumeration>
  </ssd:Enumerations>
  {experiment}
</ssd:SystemStructureDescription>
"""


def write(path: Path, ssd: str, fmu: bytes | None = None) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/TypedPorts.fmu", fmu or testfmus.types_fmu(2).read_bytes())
    return path


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COSIM_CACHE": str(cwd / "cache")}
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


def test_typed_connections_run_as_the_same_toml_scenario(tmp_path):
    """Integer, Boolean, String, Enumeration connections and Integer -> Real (refused before: 'cosim
    exchanges only Real signals between components'): the same samples as the TOML scenario."""
    ssp = write(tmp_path / "typed.ssp", typed_ssd())
    params = {"k0": 1, "gain": 0.5}
    toml = {
        "run": {"name": "toml", "stop": 1.0, "step": 0.1, "output": str(tmp_path / "toml")},
        "components": {n: {"fmu": str(testfmus.types_fmu(2)), "parameters": params} for n in ("a", "b")},
        "connections": [{"from": f"a.{x}", "to": f"b.{y}"} for x, y in LINKS],
        "record": {"b.k_out": "b.k_out", "b.b_out": "b.b_out", "b.label": "b.label", "b.e_out": "b.e_out",
                   "b.y": "b.y"},
    }
    ref = run_scenario(Scenario.from_dict(toml))
    assert ref.status == "ok", ref.message
    sc = Scenario({"run": {"name": "ssp", "output": str(tmp_path / "ssp")}, "system": {"ssp": str(ssp)},
                   "components": {n: {"parameters": params} for n in ("a", "b")},
                   "record": toml["record"]}, str(tmp_path / "x.toml"), tmp_path)
    assert sc.run["step"] == 0.1  # the FMU's default step
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    got, want = res.signals(), ref.signals()
    for col in want.columns:
        assert got[col].tolist() == want[col].tolist(), col
    assert got["b.e_out"].iloc[-1] in (1, 2, 3) and got["b.label"].iloc[-1].startswith("TT")


def test_typed_connection_follows_the_scenario_type_rules(tmp_path):
    """A String output into an Integer input: refused with the scenario connections' rule."""
    ssp = write(tmp_path / "bad.ssp", typed_ssd(links=(("label", "k_in"),)).replace(
        '<ssd:Connector name="k_in" kind="input"><ssc:Integer/>', '<ssd:Connector name="k_in" kind="input">'
        "<ssc:Integer/>"))
    with pytest.raises(UserError, match="cosim connects equal types"):
        run_scenario(load_scenario(ssp), tmp_path / "r")


def test_linear_transformation_on_an_integer_connection_is_refused(tmp_path):
    ssd = typed_ssd(links=()).replace(
        "\n\n    </ssd:Connections>",
        '\n      <ssd:Connection startElement="a" startConnector="k_out" endElement="b" endConnector="k_in">'
        '<ssc:LinearTransformation factor="2.0"/></ssd:Connection>\n    </ssd:Connections>')
    ssd = ssd.replace('<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>\n'
                      '      </ssd:Component>\n      <ssd:Component name="b"',
                      '<ssd:Connector name="k_out" kind="output"><ssc:Integer/></ssd:Connector>'
                      '<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>\n'
                      '      </ssd:Component>\n      <ssd:Component name="b"')
    ssd = ssd.replace('<ssd:Connector name="e_out"', _connector("k_in") + '<ssd:Connector name="e_out"')
    ssp = write(tmp_path / "lt.ssp", ssd)
    with pytest.raises(UserError, match=r"line \d+: <ssc:LinearTransformation> a linear transformation "
                       r"applies to Real signals; a.k_out is Integer"):
        load_scenario(ssp)


def test_empty_unit_and_start_element_are_read_with_a_note(tmp_path):
    """unit="" (no unit) and startElement="" (the system itself, as OMSimulator writes it): the run
    is the hand-made SSP's, with one note each in run.json (both were refused before)."""
    ssd = hand.SSD_TEXT.replace('<ssd:Connector name="y_out" kind="output"><ssc:Real/>',
                                '<ssd:Connector name="y_out" kind="output"><ssc:Real unit=""/>').replace(
        '<ssd:Connection startConnector="u_in" endElement="plant"',
        '<ssd:Connection startElement="" startConnector="u_in" endElement="plant"')
    lenient = hand.write_ssp(tmp_path / "lenient.ssp", ssd)
    strict = hand.write_ssp(tmp_path / "strict.ssp")
    runs = {}
    for p in (lenient, strict):
        sc = load_scenario(p)
        sc = sc.set("run.stop", 0.05)
        runs[p.stem] = run_scenario(sc, tmp_path / p.stem)
        assert runs[p.stem].status == "ok", runs[p.stem].message
    for col in runs["strict"].signals().columns:
        np.testing.assert_array_equal(runs["lenient"].signals()[col], runs["strict"].signals()[col])
    notes = json.loads((tmp_path / "lenient" / "run.json").read_text())["scenario"]["system"]["notes"]
    assert len(notes) == 2, notes
    assert re.search(r"SystemStructure.ssd, line \d+: <ssc:Real> unit=\"\" read as no unit", notes[0]), notes
    assert 'startElement="" read as the system itself' in notes[1], notes
    assert json.loads((tmp_path / "strict" / "run.json").read_text())["scenario"]["system"]["notes"] == []


def test_missing_default_experiment_uses_fmpy_defaults_with_a_note(tmp_path):
    """No DefaultExperiment: stop = start + 1 s as fmpy's simulate_ssp; no step anywhere (the FMU's
    stepSize removed): step = stop / 100 as fmpy; a note each (the run was refused before)."""
    with zipfile.ZipFile(testfmus.types_fmu(2)) as z:
        fmu_files = {n: z.read(n) for n in z.namelist()}
    fmu_files["modelDescription.xml"] = re.sub(rb' stepSize="[^"]*"', b"", fmu_files["modelDescription.xml"])
    fmu = tmp_path / "nostep.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        for n, data in fmu_files.items():
            z.writestr(n, data)
    ssp = write(tmp_path / "noexp.ssp", typed_ssd(experiment=""), fmu.read_bytes())
    sc = load_scenario(ssp)
    assert (sc.run["start"], sc.run["stop"], sc.run["step"]) == (0.0, 1.0, 0.01)
    notes = sc.data["system"]["notes"]
    assert "no DefaultExperiment stopTime: stop = start + 1 s (fmpy's default)" in notes[0]
    assert "step = (stop - start) / 100 = 0.01 s" in notes[1]
    res = run_scenario(sc, tmp_path / "r")
    assert res.status == "ok", res.message
    assert len(res.signals()) == 101


@pytest.mark.process
def test_validate_reports_schema_violations_as_warnings_when_the_system_runs(tmp_path):
    """An attribute the SSD schema does not allow (the import ignores it): exit 0, a warning naming
    the file and line (before: no word)."""
    ssd = hand.SSD_TEXT.replace('<ssd:Connection startConnector="u_in" endElement="plant"',
                                '<ssd:Connection colour="red" startConnector="u_in" endElement="plant"')
    hand.write_ssp(tmp_path / "warn.ssp", ssd)
    p = _cli("validate", "warn.ssp", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    line = hand.line_of(ssd, 'colour="red"')
    assert (f"warning: warn.ssp!SystemStructure.ssd, line {line}: Element 'ssd:Connection', attribute "
            "'colour': The attribute 'colour' is not allowed.") in p.stderr
    assert p.stdout.startswith("ok: warn.ssp")


@pytest.mark.process
def test_validate_reports_schema_violations_of_ssv_files_and_of_a_toml_system(tmp_path):
    """An attribute the SSV schema does not allow, through a scenario's [system]: a warning with the file."""
    bad_ssv = hand.SSV_TEXT.replace('name="not_a_variable">', 'name="not_a_variable" colour="red">')
    hand.write_ssp(tmp_path / "hand.ssp", extra={"resources/dist.ssv": bad_ssv.encode()})
    (tmp_path / "s.toml").write_text('[system]\nssp = "hand.ssp"\n[run]\nstop = 0.01\n')
    p = _cli("validate", "s.toml", cwd=tmp_path)
    line = hand.line_of(bad_ssv, "not_a_variable")
    assert p.returncode == 0, p.stderr
    where = f"hand.ssp!resources/dist.ssv, line {line}: Element 'ssv:Parameter', attribute 'colour'"
    assert where in p.stderr, p.stderr
    assert p.stderr.startswith("warning: ")


@pytest.mark.process
def test_validate_reports_schema_violations_as_errors_when_it_cannot_run(tmp_path):
    """A connection without its required startConnector: exit 2, the schema's error then the import's."""
    ssd = hand.SSD_TEXT.replace('startElement="plant" startConnector="y" endConnector="y_out"/>',
                                'startElement="plant" endConnector="y_out"/>')
    hand.write_ssp(tmp_path / "err.ssp", ssd)
    p = _cli("validate", "err.ssp", cwd=tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    line = hand.line_of(ssd, '<ssd:Connection startElement="plant" endConnector')
    assert (f"error: err.ssp!SystemStructure.ssd, line {line}: Element 'ssd:Connection': The attribute "
            "'startConnector' is required but missing.") in p.stderr
    assert "has no startConnector" in p.stderr and "Traceback" not in p.stderr


def test_schema_check_keeps_the_untrusted_xml_rules(tmp_path):
    """A DOCTYPE in an SSV file is refused by the schema check too (safexml), never expanded."""
    from cosim.engine.ssp.schema import violations

    evil = b'<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY a "aaaa">]>\n<ssv:ParameterSet/>'
    with pytest.raises(UserError, match="refusing a document type declaration"):
        violations(evil, "evil.ssv")
