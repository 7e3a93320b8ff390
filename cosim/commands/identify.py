"""``cosim identify FMU --input NAME --output NAME [--order 3] [--band 1:1000] [--out DIR]``.

Runs a multisine (or chirp) experiment on a plant FMU through the master,
fits a low-order continuous-time model (``controller.identify``) and writes
``model.json`` (usable as a controller's ``G0``), ``bode.png`` and the
robustness check (``check.csv``, ``check.md``) into ``DIR``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.engine.errors import UserError


def _band(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        b = (float(lo), float(hi))
    except ValueError:
        raise argparse.ArgumentTypeError(f"band {text!r}: expected LOW:HIGH in rad/s, e.g. 1:600") from None
    if not sep or not 0 < b[0] < b[1]:
        raise argparse.ArgumentTypeError(f"band {text!r}: expected LOW:HIGH with 0 < LOW < HIGH")
    return b


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fmu", help="a built-in FMU name (BeamPlant19, NominalPlant3) or a .fmu file")
    parser.add_argument("--input", required=True, action="append",
                        help="the FMU's input variable the excitation drives (repeat for a MIMO plant: "
                             "each input is excited in turn)")
    parser.add_argument("--output", required=True, action="append",
                        help="the FMU's output variable that is measured (repeat for a MIMO plant)")
    parser.add_argument("--order", type=int, default=3, help="denominator degree of the model (default 3)")
    parser.add_argument("--rel-degree", default="0",
                        help="numerator degree = order - REL (default 0: proper, like eq. (20)); "
                        "'auto' finds it")
    parser.add_argument("--band", type=_band, default=(1.0, 1000.0), help="fit band LOW:HIGH in rad/s")
    parser.add_argument("--measure-band", type=_band, default=None,
                        help="excited band LOW:HIGH (default: LOW of --band up to half the Nyquist "
                        "frequency, 0.5 pi/h)")
    parser.add_argument("--step", type=float, default=1e-4, help="communication step h in s (default 1e-4)")
    parser.add_argument("--periods", type=int, default=4, help="periods averaged (default 4)")
    parser.add_argument("--settle-periods", type=int, default=1, help="periods discarded first (default 1)")
    parser.add_argument("--lines", type=int, default=600, help="excited frequency lines (default 600)")
    parser.add_argument("--excitation", choices=("multisine", "chirp"), default="multisine",
                        help="the input signal: a low-crest-factor multisine (default; exact lines, "
                        "periods averaged) or a linear chirp over the band")
    parser.add_argument("--rms", type=float, default=1.0, help="excitation RMS (default 1)")
    parser.add_argument("--noise-rms", type=float, default=0.0,
                        help="added measurement noise RMS (default 0)")
    parser.add_argument("--seed", type=int, default=0,
                        help="random seed of the multisine phases and the measurement noise (default 0)")
    parser.add_argument("--kind", choices=("cs", "me"), default=None,
                        help="use the Co-Simulation or Model-Exchange binary")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="for built-in FMUs")
    parser.add_argument("--frequencies", default=None,
                        help="disturbance frequencies W1,W2,... (rad/s) theta* of eq. (7) is designed for in "
                        "the check (default: the paper's 37.3,75.6,111.9,303.5; 'none': Delta_m only)")
    parser.add_argument("--N", type=int, default=50,
                        help="filter order of the checked controller (default 50)")
    parser.add_argument("--lam", type=float, default=None,
                        help="Laguerre pole of the checked controller (default: the controller's, 300 rad/s)")
    parser.add_argument("--out", default=None, help="output folder (default runs/identify_<FMU>)")
    parser.add_argument("--param", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help="set an FMU parameter for the experiment (TOML value syntax; repeatable), "
                             "e.g. --param c=0.15 for BeamPlant2x2")


def run(args: argparse.Namespace) -> int:
    if args.rel_degree == "auto":
        rel = None
    else:
        try:
            rel = int(args.rel_degree)
        except ValueError:
            raise UserError(f"--rel-degree: an integer or 'auto', got {args.rel_degree!r}.") from None
    freqs = None
    if args.frequencies and args.frequencies.strip().lower() == "none":
        freqs = []
    elif args.frequencies:
        try:
            freqs = [float(x) for x in args.frequencies.split(",") if x.strip()]
        except ValueError:
            raise UserError(f"--frequencies: expected W1,W2,... in rad/s, "
                            f"got {args.frequencies!r}.") from None
    params = {}
    for item in args.params:
        from cosim.commands.run import parse_value

        name, eq, value = item.partition("=")
        if not eq or not name.strip():
            raise UserError(f"--param {item!r}: expected NAME=VALUE (an FMU parameter).")
        params[name.strip()] = parse_value(value.strip())
    if len(args.input) > 1 or len(args.output) > 1:
        from cosim.study.identify import plant_component

        comp = plant_component(args.fmu, args.fmi_version, args.kind, params)
        return _run_mimo(args, comp, rel, Path(args.out or f"runs/identify_{Path(args.fmu).stem}"))
    import cosim

    ident = cosim.identify(args.fmu, args.input[0], args.output[0], out_dir=args.out, order=args.order,
                           band=args.band, frequencies=freqs, N=args.N, lam=args.lam, h=args.step,
                           fmi_version=args.fmi_version, kind=args.kind, parameters=params or None,
                           rel_degree=rel, measure_band=args.measure_band, periods=args.periods,
                           settle_periods=args.settle_periods, n_lines=args.lines,
                           excitation=args.excitation, rms=args.rms, noise_rms=args.noise_rms, seed=args.seed)
    f = ident.fit
    print(f"identified order {f.order} (rel. degree {f.rel_degree}) over {f.band[0]:g}-{f.band[1]:g} rad/s: "
          f"max rel. error {f.fit_error:.3g}; poles {', '.join(f'{p:.5g}' for p in f.poles)}; "
          f"zeros {', '.join(f'{z:.5g}' for z in f.zeros)}; gain {f.gain:.6g}")
    for w in f.warnings:
        print(f"warning: {w}")
    for row in ident.verdict.itertuples():
        verdict = {True: "holds", False: "FAILS", None: "-"}.get(row.holds, "-")
        extra = f" (fails at {row.failing_w} rad/s)" if row.failing_w else ""
        print(f"  eq. {row.equation}: {row.quantity} = {row.value:.4g}: {verdict}{extra}")
    print(f"wrote {ident.paths['model']}, {ident.paths['bode']}, {ident.paths['check_md']}")
    return 0


def _run_mimo(args: argparse.Namespace, comp: dict, rel: int | None, out: Path) -> int:
    """Several inputs/outputs: one experiment per channel, a fit per channel, the measured coupling."""
    from cosim.study.identify_mimo import identify_plant_mimo

    doc = identify_plant_mimo(comp, args.input, args.output, h=args.step, order=args.order, rel_degree=rel,
                              band=args.band, out_dir=out, source=f"cosim identify {args.fmu}",
                              source_fmu=args.fmu, measure_band=args.measure_band, periods=args.periods,
                              settle_periods=args.settle_periods, n_lines=args.lines,
                              excitation=args.excitation, rms=args.rms, noise_rms=args.noise_rms,
                              seed=args.seed, base=Path.cwd())
    for i, row in enumerate(doc["fits"]):
        for j, f in enumerate(row):
            what = "no measurable response" if f is None else (
                f"order {f.order}, max rel. error {f.fit_error:.3g}, gain {f.gain:.6g}")
            print(f"{args.input[j]} -> {args.output[i]}: {what}")
            for w in [] if f is None else f.warnings:
                print(f"warning: {args.input[j]} -> {args.output[i]}: {w}")
    for c in doc["coupling"]:
        print(f"coupling {c['input']} -> {c['output']}: |G/G({c['reference']})| = {c['coupling']:.5g} "
              f"(range {c['min']:.5g}-{c['max']:.5g} over the fit band)")
    print(f"wrote {doc['paths']['model']}, {doc['paths']['coupling']}")
    return 0
