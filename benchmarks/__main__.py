"""``python -m benchmarks [--quick] [--out benchmarks/results.csv] [--only NAME,...]``

Runs every benchmark in this one process, prints one table (absolute figures and ratios side by
side, target and whether it was met) and writes it as CSV. A benchmark that fails, or whose module
is not there yet, becomes a row saying so; the others still run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import inspect
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import pandas as pd

from benchmarks import COLUMNS, ROOT, Row, frame, machine

#: (name, module): run in this order. Ours first; then the other engineers' modules, whose
#: ``main()`` returns a DataFrame that is folded into the same table.
SUITES = (
    ("paper", "benchmarks.bench_paper"),
    ("scaling", "benchmarks.bench_scaling"),
    ("controller", "benchmarks.bench_controller"),
    ("master", "benchmarks.bench_master"),
    ("sweep", "benchmarks.bench_sweep"),
    ("startup", "benchmarks.bench_startup"),
    ("realtime", "benchmarks.bench_realtime"),
)


def _call_main(fn: Any, quick: bool) -> Any:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return fn()
    if "quick" in sig.parameters:
        return fn(quick=quick)
    return fn()


def fold(name: str, table: Any) -> pd.DataFrame:
    """Another module's result in the standard columns.

    A DataFrame that already has ``metric`` and ``value`` keeps its rows; any other DataFrame is
    melted: each numeric column becomes a metric, the non-numeric columns name the case.
    """
    if isinstance(table, list) and all(isinstance(r, Row) for r in table):
        return frame(table)
    if not isinstance(table, pd.DataFrame):
        return frame([Row(name, "result", "unreadable result", float("nan"), "",
                          how=f"main() returned {type(table).__name__}, expected a DataFrame")])
    df = table.reset_index(drop=isinstance(table.index, pd.RangeIndex))
    if {"metric", "value"} <= set(df.columns):
        out = df.copy()
        out["benchmark"] = out["benchmark"] if "benchmark" in out else name
        if "case" not in out:
            extra = [c for c in out.columns if c not in COLUMNS]
            out["case"] = out[extra].astype(str).agg(", ".join, axis=1) if extra else ""
        for c in COLUMNS:
            if c not in out:
                out[c] = None
        return out[COLUMNS]
    numeric = [c for c in df.columns
               if pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])]
    labels = [c for c in df.columns if c not in numeric]
    rows = []
    for _, r in df.iterrows():
        case = ", ".join(f"{c}={r[c]}" for c in labels) if labels else ""
        for c in numeric:
            unit = ""
            for u in ("us", "µs", "ns", "ms", "_s", "mb", "MB", "x", "ratio"):
                if str(c).lower().endswith(u.lower()):
                    unit = u
                    break
            rows.append(Row(name, case, str(c), float(r[c]), unit))
    return frame(rows)


def run(names: list[str] | None, quick: bool) -> pd.DataFrame:
    parts = []
    for name, module in SUITES:
        if names and name not in names:
            continue
        t0 = time.perf_counter()
        print(f"[benchmarks] {name} ...", file=sys.stderr, flush=True)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            parts.append(frame([Row(name, "not run", "module missing", float("nan"), "",
                                    how=f"{module} is not in this tree")]))
            continue
        fn = getattr(mod, "main", None)
        if fn is None:
            parts.append(frame([Row(name, "not run", "no main()", float("nan"), "", how=module)]))
            continue
        try:
            parts.append(fold(name, _call_main(fn, quick)))
        except Exception as exc:
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            msg = " ".join(str(exc).split())
            msg = msg if len(msg) <= 400 else msg[:200] + " ... " + msg[-190:]
            parts.append(frame([Row(name, "not run", "error", float("nan"), "",
                                    how=f"{type(exc).__name__}: {msg} "
                                        f"({Path(tb.filename).name}:{tb.lineno})")]))
        print(f"[benchmarks] {name} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return pd.concat(parts, ignore_index=True) if parts else frame([])


def render(df: pd.DataFrame) -> str:
    """The table for a terminal: figures rounded, ratios as ×, met as yes/NO."""
    show = df.copy()

    def num(v: Any) -> str:
        if v is None or (isinstance(v, float) and v != v):
            return ""
        v = float(v)
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"

    show["value"] = show["value"].map(num)
    show["ratio"] = [("" if r == "" else f"{r}×") for r in show["ratio"].map(num)]
    show["met"] = show["met"].map(lambda m: "" if m is None or m != m else ("yes" if m else "NO"))
    cols = ["benchmark", "case", "metric", "value", "unit", "ratio", "ratio_to", "target", "met"]
    with pd.option_context("display.max_rows", None, "display.max_colwidth", 60, "display.width", 250):
        return show[cols].to_string(index=False)


def render_markdown(df: pd.DataFrame) -> str:
    """The table as GitHub Markdown (for benchmarks/RESULTS.md), with the ``how`` column."""

    def num(v: Any) -> str:
        if v is None or (isinstance(v, float) and v != v):
            return ""
        v = float(v)
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"

    head = "| benchmark | case | metric | value | unit | ratio | to | target | met | how |"
    lines = [head, "|" + "---|" * 10]
    for _, r in df.iterrows():
        met = r["met"]
        met_s = "" if met is None or met != met else ("yes" if bool(met) else "**NO**")
        ratio = num(r["ratio"])
        cells = [r["benchmark"], r["case"], r["metric"], num(r["value"]), r["unit"],
                 f"{ratio}×" if ratio else "", r["ratio_to"], r["target"], met_s, r["how"]]
        lines.append("| " + " | ".join(("" if c is None or c != c else str(c)).replace("|", "/")
                                       for c in cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats (about a minute)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results.csv"), help="CSV file to write")
    ap.add_argument("--markdown", default="", help="also write the table as Markdown to this file")
    ap.add_argument("--only", default="", help="comma-separated: " + ",".join(n for n, _ in SUITES))
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()] or None
    unknown = set(names or ()) - {n for n, _ in SUITES}
    if unknown:
        print(f"--only: unknown benchmark(s) {', '.join(sorted(unknown))}; "
              f"choose from {', '.join(n for n, _ in SUITES)}", file=sys.stderr)
        return 2
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    t0 = time.perf_counter()
    df = run(names, args.quick)
    print(f"# {started}; {machine()}; {'quick' if args.quick else 'full'} run, "
          f"{time.perf_counter() - t0:.0f} s")
    print(render(df))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(out, index=False)
    print(f"# written: {out}")
    if args.markdown:
        md = Path(args.markdown)
        md.parent.mkdir(parents=True, exist_ok=True)
        md.write_text(f"Measured {started} on {machine()} ({'quick' if args.quick else 'full'} run).\n\n"
                      + render_markdown(df))
        print(f"# written: {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
