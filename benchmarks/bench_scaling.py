"""Cost per step against the filter order N and the plant order, and memory of a long run.

- N = 10, 25, 50, 100, 200: the controller's ``output`` + ``update`` alone, and the whole paper
  system through the master (difference of two run lengths, as in ``bench_paper``).
- Plant order 3, 19, 60: LTI plants made by ``fmus.lti.build_lti_fmu`` from cascades of sections
  (G0 of eq. (20); G; G with 20 more lightly damped modes and a roll-off), each timed alone in the
  raw ctypes loop and in the paper's closed loop through the master.
- Memory: a 400 s run (4,000,000 steps) with y, u, d recorded every step, in a child process whose
  resident set size is read from ``/proc/<pid>/status`` while it runs. Kept in memory, the recorded
  columns alone would grow by 4 x 8 bytes per step (128 MB); streamed to Parquet it stays flat.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks import ROOT, Row, frame
from benchmarks import bench_paper as BP
from benchmarks import peers as P

NS = (10, 25, 50, 100, 200)
ORDERS = (3, 19, 60)
H = BP.H


def order_sections(order: int) -> list[Any]:
    """A stable plant of the given order (3, 19 or 60) as a cascade of small sections.

    3 is G0 of eq. (20); 19 is the BeamPlant19 G; 60 is G followed by 20 extra second-order modes
    (the mirror modes of G moved by factors 1.15 .. 2.9, unit DC gain) and a first-order roll-off.
    """
    from cosim.fmus.plants import Section, beam_sections, nominal_sections

    if order == 3:
        return nominal_sections()
    secs = beam_sections()
    if order == 19:
        return secs
    if order != 60:
        raise ValueError(f"plant order {order} not defined here (3, 19 or 60)")
    n_modes = (60 - 19 - 1) // 2
    modes = [s for s in beam_sections() if s.name.startswith("M")]
    extra = []
    for k in range(n_modes):
        scale = 1.15 + 0.0921 * k
        base = modes[k % len(modes)]
        w2 = base.den[2] * scale**2
        g = base.num[0]
        wz2 = base.num[2] / g * scale**2
        extra.append(Section((g, base.num[1] * scale, g * wz2), (1.0, base.den[1] * scale, w2), f"X{k + 1}"))
    rolloff = Section((0.0, 2.0e4), (1.0, 2.0e4), "R")
    return secs + extra + [rolloff]


def plant_fmu(order: int) -> Path:
    """The FMI 2.0 Co-Simulation FMU of :func:`order_sections`, built by the project's generator
    (cached by content hash under ``fmus/_build/lti/``)."""
    from cosim.fmus.lti import build_lti_fmu

    secs = order_sections(order)
    if sum(s.order for s in secs) != order:
        raise AssertionError(f"sections add up to order {sum(s.order for s in secs)}, not {order}")
    return Path(build_lti_fmu(secs, name=f"BenchPlant{order}", fmi_version=2))


def n_rows(d: dict[str, Any], quick: bool) -> list[Row]:
    rows = []
    ns = (10, 50, 200) if quick else NS
    steps_ctrl = 5_000 if quick else 20_000
    steps_master = 5_000 if quick else 20_000
    repeats = 1 if quick else 3
    for n in ns:
        c_us = BP.controller_us_per_step(BP.variant(d, t_on=0.0, N=n), steps_ctrl, repeats=repeats)
        rows.append(Row("scaling N", f"N={n}", "controller output+update", c_us, "µs/step",
                        how="AdaptiveController alone, paper-like y"))
        for engine in BP.ENGINES:
            scen = BP.with_engine(BP.variant(d, t_on=0.0, N=n), engine)
            m_us = BP.master_us_per_step(scen, steps_master, repeats=repeats)
            rows.append(Row("scaling N", f"N={n}", f"paper system through the master, {engine}", m_us,
                            "µs/step", how="run_scenario, BeamPlant19 + Disturbance, record y,u,d; "
                                           "difference of two lengths"))
    return rows


def order_rows(d: dict[str, Any], quick: bool) -> list[Row]:
    rows = []
    steps = 10_000 if quick else 40_000
    for order in ORDERS:
        path = plant_fmu(order)
        spec = P.LoopSpec(plant=path, h=H, steps=steps)
        raw = min((P.run_raw(spec) for _ in range(1 if quick else 3)), key=lambda r: r.cpu)
        rows.append(Row("scaling order", f"order {order}", "plant FMU alone, raw ctypes", raw.us_per_step,
                        "µs/step", how="set u, get y, doStep; build_lti_fmu cascade of sections"))
        sc = copy.deepcopy(d)
        sc["components"]["plant"] = {"fmu": str(path)}
        for engine in BP.ENGINES:
            scen = BP.with_engine(BP.variant(sc, t_on=0.0), engine)
            m_us = BP.master_us_per_step(scen, steps // 2, repeats=1 if quick else 3)
            rows.append(Row("scaling order", f"order {order}", f"paper closed loop, master, {engine}", m_us,
                            "µs/step", how="plant replaced; Disturbance + AdaptiveController N=50"))
    return rows


# --------------------------------------------------------------------------------------------- memory

def _status_kb(pid: int | str, key: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _child(arg: str) -> None:
    """Child process body: run one scenario dict (JSON on argv), print its peak RSS as JSON.

    The child reads its own VmHWM after the run: the parent's samples every 0.2 s can miss a peak.
    """
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.run import run_scenario

    spec = json.loads(arg)
    t0 = time.perf_counter()
    res = run_scenario(Scenario.from_dict(spec["scenario"], source="<benchmarks>"), out_dir=Path(spec["out"]))
    print(json.dumps({"status": res.status, "wall": time.perf_counter() - t0,
                      "hwm_kb": _status_kb("self", "VmHWM")}), flush=True)


def _child_run(sc: dict[str, Any]) -> tuple[dict[str, Any], list[tuple[float, int]], float]:
    """Run ``sc`` in a child process; (its JSON report, (t, VmRSS kB) samples, parquet MB)."""
    out = Path(tempfile.mkdtemp(prefix="bench_mem_"))
    try:
        arg = json.dumps({"scenario": sc, "out": str(out / "run")})
        code = "import sys; from benchmarks.bench_scaling import _child; _child(sys.argv[1])"
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        proc = subprocess.Popen([sys.executable, "-c", code, arg], cwd=str(ROOT), env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples: list[tuple[float, int]] = []
        t0 = time.perf_counter()
        while proc.poll() is None:
            rss = _status_kb(proc.pid, "VmRSS")
            if rss is not None:
                samples.append((time.perf_counter() - t0, rss))
            time.sleep(0.2)
        stdout, stderr = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"memory run failed (exit {proc.returncode}): {stderr.strip()[-400:]}")
        info = json.loads(stdout.strip().splitlines()[-1])
        if info["status"] != "ok":
            raise RuntimeError(f"memory run ended {info['status']}")
        parquet = out / "run" / "signals.parquet"
        size_mb = parquet.stat().st_size / 1e6 if parquet.exists() else float("nan")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return info, samples, size_mb


def memory_rows(d: dict[str, Any], quick: bool) -> list[Row]:
    """Peak RSS of a long recorded run against a 1 s run, and its RSS trend while it runs."""
    stop = 40.0 if quick else 400.0
    short, _, _ = _child_run(BP.variant(d, stop=1.0))
    info, samples, size_mb = _child_run(BP.variant(d, stop=stop))
    if len(samples) < 5:
        raise RuntimeError("memory run too short to sample")
    peak, base = info["hwm_kb"] / 1024, short["hwm_kb"] / 1024
    steps = int(round(stop / H))
    # What the extra steps would hold if the recorded columns (t, y, u, d) stayed in memory.
    unstreamed_mb = (steps - 10_000) * 4 * 8 / 1e6
    case = f"{stop:g} s run, {steps:,} steps, record y,u,d every step"
    growth = peak - base
    quart = [samples[min(len(samples) - 1, int(q * len(samples)))][1] / 1024 for q in (0.25, 0.5, 0.75, 1.0)]
    return [
        Row("memory", "1 s run (10,000 steps), same scenario", "peak RSS", base, "MB",
            how="VmHWM of a child process: Python, numpy, scipy, pyarrow, FMUs loaded"),
        Row("memory", case, "peak RSS", peak, "MB", peak / base, "1 s run",
            how=f"VmHWM of the child; wall {info['wall']:.1f} s; signals.parquet {size_mb:.1f} MB"),
        Row("memory", case, "RSS at 75 % of the run minus the 1 s run's peak", quart[2] - base, "MB",
            ratio=(quart[2] - base) / unstreamed_mb, ratio_to="columns kept in memory",
            target="flat while stepping", met=quart[2] - base < 0.1 * unstreamed_mb,
            how="the recorder's memory while the loop runs (before the file is closed)"),
        Row("memory", case, "peak RSS minus the 1 s run's", growth, "MB",
            ratio=growth / unstreamed_mb, ratio_to=f"columns kept in memory ({unstreamed_mb:.0f} MB)",
            target="flat (≪ in-memory columns)", met=growth < 0.1 * unstreamed_mb,
            how="VmRSS (/proc/<pid>/status, every 0.2 s) at 25/50/75/100 % of the run: "
                + ", ".join(f"{q:.0f}" for q in quart) + " MB"),
    ]


def main(quick: bool = False) -> Any:
    d = BP.paper_dict()
    rows: list[Row] = []
    for part in (n_rows, order_rows, memory_rows):
        try:
            rows += part(d, quick)
        except Exception as exc:  # one part failing must not hide the others' figures
            rows.append(Row(f"scaling ({part.__name__})", "not measured", "error", float("nan"), "",
                            how=f"{type(exc).__name__}: {' '.join(str(exc).split())[:400]}"))
    return frame(rows)


if __name__ == "__main__":
    print(main().to_string())
