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
    parser.add_argument("--input", required=True, help="the FMU's input variable the excitation drives")
    parser.add_argument("--output", required=True, help="the FMU's output variable that is measured")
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
    parser.add_argument("--excitation", choices=("multisine", "chirp"), default="multisine")
    parser.add_argument("--rms", type=float, default=1.0, help="excitation RMS (default 1)")
    parser.add_argument("--noise-rms", type=float, default=0.0,
                        help="added measurement noise RMS (default 0)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kind", choices=("cs", "me"), default=None,
                        help="use the Co-Simulation or Model-Exchange binary")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="for built-in FMUs")
    parser.add_argument("--frequencies", default=None,
                        help="disturbance frequencies W1,W2,... (rad/s): check theta* of eq. (7) for them")
    parser.add_argument("--N", type=int, default=50,
                        help="filter order of the checked controller (default 50)")
    parser.add_argument("--lam", type=float, default=None, help="Laguerre pole of the checked controller")
    parser.add_argument("--out", default=None, help="output folder (default runs/identify_<FMU>)")


def run(args: argparse.Namespace) -> int:
    from cosim.study.identify import identify_plant

    if args.rel_degree == "auto":
        rel = None
    else:
        try:
            rel = int(args.rel_degree)
        except ValueError:
            raise UserError(f"--rel-degree: an integer or 'auto', got {args.rel_degree!r}.") from None
    freqs = None
    if args.frequencies:
        try:
            freqs = [float(x) for x in args.frequencies.split(",") if x.strip()]
        except ValueError:
            raise UserError(f"--frequencies: expected W1,W2,... in rad/s, "
                            f"got {args.frequencies!r}.") from None
    comp: dict = {"fmu": args.fmu}
    if not args.fmu.lower().endswith(".fmu"):
        comp["fmi_version"] = args.fmi_version
    elif not Path(args.fmu).is_file():
        raise UserError(f"FMU file {args.fmu!r} does not exist.")
    else:
        comp["fmu"] = str(Path(args.fmu).resolve())
    if args.kind:
        comp["kind"] = args.kind
    out = Path(args.out or f"runs/identify_{Path(args.fmu).stem}")
    ident = identify_plant(comp, args.input, args.output, h=args.step, order=args.order, rel_degree=rel,
                           band=args.band, measure_band=args.measure_band, periods=args.periods,
                           settle_periods=args.settle_periods, n_lines=args.lines, excitation=args.excitation,
                           rms=args.rms, noise_rms=args.noise_rms, seed=args.seed, out_dir=out,
                           base=Path.cwd(), frequencies=freqs, N=args.N, lam=args.lam,
                           source=f"cosim identify {args.fmu}", source_fmu=args.fmu)
    f = ident.fit
    print(f"identified order {f.order} (rel. degree {f.rel_degree}) over {f.band[0]:g}-{f.band[1]:g} rad/s: "
          f"max rel. error {f.fit_error:.3g}; poles {', '.join(f'{p:.5g}' for p in f.poles)}; "
          f"zeros {', '.join(f'{z:.5g}' for z in f.zeros)}; gain {f.gain:.6g}")
    for row in ident.verdict.itertuples():
        verdict = {True: "holds", False: "FAILS", None: "-"}.get(row.holds, "-")
        extra = f" (fails at {row.failing_w} rad/s)" if row.failing_w else ""
        print(f"  eq. {row.equation}: {row.quantity} = {row.value:.4g}: {verdict}{extra}")
    print(f"wrote {ident.paths['model']}, {ident.paths['bode']}, {ident.paths['check_md']}")
    return 0
