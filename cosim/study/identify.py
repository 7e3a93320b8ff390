"""Identify a nominal model G0 from any plant FMU: the experiment, run through the master.

A periodic excitation (``controller.identify.multisine`` or ``chirp``) is produced
by a Python source block (:class:`ExcitationSource`) connected to the plant
FMU's input; the FMU output is recorded.  Because the run goes through
``cosim.engine.run.run_scenario``, Co-Simulation and Model-Exchange FMUs, FMI 2 and 3,
and mapped variable names all work as in any scenario.  The mathematics
(FRF estimate, ZOH-exact fit, robustness check) is ``controller.identify``;
this module only runs the experiment and writes files:

``model.json``
    the identified model: ``{"sections": [...], "poles", "zeros", "gain", "band",
    "order", "fit_error", "source_fmu", ...}``; a controller's ``G0`` can point
    at it.
``bode.png``
    measured (with 2-sigma bars) vs fitted.
``frf.csv``, ``fit.csv``
    the measured response per line, the fit quality per frequency.
``check.csv``, ``check.md``
    Delta_m = G_measured / G0 - 1 (eq. (1)) over the whole measured band and
    the conditions of eq. (3)/(8)/(19) that can be evaluated.
``experiment/``
    the experiment's own run folder (``signals.parquet``, ``run.json``).

Bad plants get a ``UserError``, not a fit: an output that grows from period to
period (unstable plant, or not settled) and an output that does not respond to
the input.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.controller import identify as ci
from cosim.engine.errors import SimulationError, UserError

if TYPE_CHECKING:   # pandas once an experiment's signals are read: a bad port is reported before it
    import pandas as pd

#: Keys of a scenario's ``[identify]`` table -> (type, default).
IDENTIFY_KEYS: dict[str, tuple[tuple[type, ...], Any]] = {
    "plant": ((str,), None),
    "input": ((str,), "u"),
    "output": ((str,), "y"),
    "order": ((int,), 3),
    "rel_degree": ((int, str), 0),          # an integer, or "auto"
    "band": ((list,), [1.0, 600.0]),        # fit band (rad/s)
    "measure_band": ((list,), None),        # excited band; default [band[0], 0.5 pi/h]
    "periods": ((int,), 4),
    "settle_periods": ((int,), 1),
    "n_lines": ((int,), 600),
    "excitation": ((str,), "multisine"),
    "rms": ((int, float), 1.0),
    "noise_rms": ((int, float), 0.0),
    "seed": ((int,), 0),
    "step": ((int, float), None),           # communication step of the experiment; default the scenario's
    "frequencies": ((list,), None),         # disturbance frequencies for the theta* check; default [report]
    "N": ((int,), None),                    # filter order of the check; default the controller's, else 50
    "lam": ((int, float), None),            # Laguerre pole of the check; default the controller's
    "v0": ((int, float), 0.05),             # noise bound of eq. (9) in the check
}


class ExcitationSource:
    """Python source block: the periodic excitation, no inputs, output ``out``.

    Parameters are the excitation's design (so ``run.json`` records how to
    rebuild it); ``u(t_n) = u[n mod M]``, ``n = round((t - start) / h)``.
    """

    inputs: tuple[str, ...] = ()
    outputs = ("out",)
    feedthrough: dict[str, tuple[str, ...]] = {}

    def __init__(self, h: float, band: list[float], kind: str = "multisine", w_min: float | None = None,
                 n_lines: int | None = 200, rms: float = 1.0, start: float = 0.0) -> None:
        self.excitation = make_excitation(h, band, kind, w_min, n_lines, rms)
        self.u = self.excitation.u
        self.M = self.excitation.M
        self.h = float(h)
        self.start = float(start)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        """The periodic excitation at t: ``u[n mod M]``.

        Parameters
        ----------
        t : float
            Time (s).
        u : list of float
            No inputs (empty).
        """
        n = int(round((t - self.start) / self.h))
        return (float(self.u[n % self.M]),)

    def update(self, t: float, u: list[float]) -> None:
        """Nothing: the excitation is a table.

        Parameters
        ----------
        t : float
            Time (s).
        u : list of float
            No inputs (empty).
        """
        return None


def make_excitation(h: float, band: list[float] | tuple[float, float], kind: str = "multisine",
                    w_min: float | None = None, n_lines: int | None = 200, rms: float = 1.0) -> ci.Excitation:
    """The identification excitation of one period.

    Parameters
    ----------
    h : float
        Sample time (s).
    band : pair of float
        Excited band (rad/s).
    kind : str
        ``multisine`` (low crest factor) or ``chirp``.
    w_min : float, optional
        Lowest line (rad/s); sets the period.
    n_lines : int, optional
        Number of lines of the multisine.
    rms : float
        RMS of the signal.
    """
    band_t = (float(band[0]), float(band[1]))
    if kind == "multisine":
        return ci.multisine(h, band_t, w_min=w_min, n_lines=n_lines, rms=rms)
    if kind == "chirp":
        return ci.chirp(h, band_t, w_min=w_min, n_lines=n_lines, rms=rms)
    raise UserError(f"excitation must be \"multisine\" or \"chirp\", got {kind!r}.")


@dataclass
class Identification:
    """Everything one identification produced."""

    fit: ci.FitResult
    frf: ci.FRF
    excitation: ci.Excitation
    per_frequency: pd.DataFrame
    verdict: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)

    def model_dict(self) -> dict[str, Any]:
        """The model JSON: the fit's sections, poles, zeros, gain and the experiment's metadata."""
        d = self.fit.to_dict()
        d.update(self.meta)
        return d


def _default_measure_band(band: tuple[float, float], h: float) -> tuple[float, float]:
    # up to half the Nyquist frequency: the structural modes above the fit band are what the check is about
    return band[0], float(max(0.5 * math.pi / h, band[1]))


def run_experiment(component: dict[str, Any], input: str, output: str, *, h: float,
                   band: tuple[float, float], measure_band: tuple[float, float] | None = None,
                   periods: int = 4, settle_periods: int = 1, n_lines: int | None = 600,
                   excitation: str = "multisine", rms: float = 1.0, noise_rms: float = 0.0, seed: int = 0,
                   out_dir: Path, base: Path | None = None,
                   source: str = "identify") -> tuple[ci.Excitation, ci.FRF]:
    """Drive ``component`` (a scenario component table of an FMU) with the excitation; estimate its FRF.

    ``input`` / ``output`` are ports of that component (aliases from its
    ``inputs``/``outputs`` mapping, or FMU variable names).  ``noise_rms`` adds
    seeded white measurement noise to the recorded output.
    """
    exc, frfs = run_experiments(component, input, [output], h=h, band=band, measure_band=measure_band,
                                periods=periods, settle_periods=settle_periods, n_lines=n_lines,
                                excitation=excitation, rms=rms, noise_rms=noise_rms, seed=seed,
                                out_dir=out_dir, base=base, sources=[source])
    if isinstance(frfs[0], UserError):
        raise frfs[0]
    return exc, frfs[0]


def run_experiments(component: dict[str, Any], input: str, outputs: list[str], *, h: float,
                    band: tuple[float, float], measure_band: tuple[float, float] | None = None,
                    periods: int = 4, settle_periods: int = 1, n_lines: int | None = 600,
                    excitation: str = "multisine", rms: float = 1.0, noise_rms: float = 0.0, seed: int = 0,
                    out_dir: Path, base: Path | None = None,
                    sources: list[str] | None = None) -> tuple[ci.Excitation, list[ci.FRF | UserError]]:
    """One experiment driving ``input``, every output in ``outputs`` recorded: their FRFs, in that order.

    The same run as :func:`run_experiment` for each output alone (the plant does not know what is
    recorded), so each FRF is bit-identical to that output's own experiment, and a p x m plant costs m
    runs instead of p m.  ``sources[i]`` names output ``i`` in messages (default ``"identify"``).  An
    output that cannot be identified (not finite, grows, does not respond) is its ``UserError`` in the
    list, for the caller to raise or skip; a failed run raises as for the first output.

    Parameters
    ----------
    component : dict
        The scenario component table of the plant FMU.
    input : str
        The port the excitation drives.
    outputs : list of str
        The ports recorded (recorded as ``y`` if one, else ``y0``, ``y1``, ...).
    h : float
        Communication step of the experiment (s).
    band : pair of float
        Fit band (rad/s); its low end is the lowest line and sets the period.
    measure_band : pair of float, optional
        Excited band (rad/s); default ``band[0]`` up to ``0.5 pi / h``.
    periods, settle_periods : int
        Periods averaged, and discarded first.
    n_lines : int, optional
        Lines of the multisine.
    excitation : str
        ``multisine`` or ``chirp``.
    rms : float
        Excitation RMS.
    noise_rms : float
        RMS of the seeded white noise added to each recorded output.
    seed : int
        Seed of that noise.
    out_dir : pathlib.Path
        The experiment's run folder.
    base : pathlib.Path, optional
        Folder relative FMU paths are resolved against.
    sources : list of str, optional
        One name per output for messages.
    """
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.process.isolate import run_isolated

    names = sources or ["identify"] * len(outputs)
    source = names[0]
    if periods < 1 or settle_periods < 0:
        raise UserError(f"{source}: need periods >= 1 and settle_periods >= 0, "
                        f"got {periods}, {settle_periods}.")
    mband = measure_band or _default_measure_band(band, h)
    try:
        exc = make_excitation(h, mband, excitation, band[0], n_lines, rms)
    except ValueError as e:
        raise UserError(f"{source}: cannot design the excitation: {e}.") from None
    n_total = (settle_periods + periods) * exc.M
    plant = {k: v for k, v in component.items() if k != "parameters"}
    plant["parameters"] = dict(component.get("parameters", {}))
    # one output records as "y" (the columns of a single-output experiment); several as y0, y1, ...
    cols = ["y"] if len(outputs) == 1 else [f"y{i}" for i in range(len(outputs))]
    scen = {
        "run": {"name": "identify", "start": 0.0, "stop": n_total * h, "step": h, "record_every": 1,
                "output": str(out_dir)},
        "components": {
            "plant": plant,
            "exc": {"block": "cosim.study.identify:ExcitationSource",
                    "parameters": {"band": list(mband), "kind": excitation, "w_min": band[0],
                                   "n_lines": n_lines, "rms": rms}},
        },
        "connections": [{"from": "exc.out", "to": f"plant.{input}"}],
        "record": {"u": "exc.out", **{c: f"plant.{o}" for c, o in zip(cols, outputs, strict=True)}},
    }
    scenario = Scenario.from_dict(scen, source=source, base=base)
    # the plant's native code runs in the supervised child of every run (issue 24 item 19: in this
    # process a hung FMU ignored Ctrl-C, a segfault killed `cosim identify` without a word)
    result = run_isolated(scenario, out_dir=out_dir)
    import pandas as pd  # noqa: PLC0415

    sig_path = Path(result.out_dir) / "signals.parquet"
    df = (pd.read_parquet(sig_path) if sig_path.is_file()
          else pd.DataFrame({"time": [], "u": [], **{c: [] for c in cols}}))
    if result.status == "interrupted":  # Ctrl-C: exit 130 as every command, not a failed experiment
        raise KeyboardInterrupt(f"{source}: identification interrupted")
    if result.status == "crashed":
        raise SimulationError(f"{source}: the identification experiment crashed: {result.message}")
    if result.status != "ok":
        y_all = df[cols[0]].to_numpy(float)
        if y_all.size and (not np.all(np.isfinite(y_all)) or np.abs(y_all).max() > 1e100):
            raise UserError(f"{source}: the output {outputs[0]!r} of the plant grew without bound during "
                            f"the identification experiment (unstable plant?): {result.message}")
        raise SimulationError(f"{source}: the identification experiment failed: {result.message}")
    n = np.round(df["time"].to_numpy(float) / h).astype(np.int64)
    keep = (n >= 0) & (n < n_total)
    order_ = np.argsort(n[keep], kind="stable")
    u = df["u"].to_numpy(float)[keep][order_]
    if u.size != n_total:
        raise SimulationError(f"{source}: expected {n_total} recorded samples, got {u.size}.")
    frfs: list[ci.FRF | UserError] = []
    for col, output, where in zip(cols, outputs, names, strict=True):
        y = df[col].to_numpy(float)[keep][order_]
        if not np.all(np.isfinite(y)):
            frfs.append(UserError(f"{where}: the output {output!r} is not finite during the experiment "
                                  "(unstable plant?)."))
            continue
        if noise_rms > 0:  # the same seeded noise on each output, as in its own experiment
            y = y + noise_rms * np.random.default_rng(seed).standard_normal(y.size)
        # growth over the whole record, settling included: an unstable mode shows up here first
        rms_p = np.sqrt(np.mean(y.reshape(-1, exc.M) ** 2, axis=1))
        frf = ci.estimate_frf(u, y, exc, periods)
        try:
            check_plant(frf, rms_p, output, where)
        except UserError as e:
            frfs.append(e)
            continue
        frfs.append(frf)
    return exc, frfs


def check_plant(frf: ci.FRF, rms_per_period: np.ndarray, output: str, source: str) -> None:
    """Refuse to fit an unstable or non-responsive plant (``UserError`` with what to do)."""
    r = np.asarray(rms_per_period, float)
    grow = r[-1] / r[-2] if r.size >= 2 and r[-2] > 0 else 1.0
    if frf.growth > 1.25 or grow > 1.25:
        raise UserError(f"{source}: the output {output!r} grows from period to period "
                        f"(RMS x{max(grow, frf.growth):.3g} per period): the plant is unstable or has not "
                        "settled. Identification needs a stable plant (eq. (1) assumes a stable G): "
                        "stabilize it first, or give more settle_periods.")
    if not np.any(r > 0) or frf.line_power_fraction < 0.5:
        raise UserError(f"{source}: the output {output!r} does not respond to the input (only "
                        f"{100 * frf.line_power_fraction:.3g} % of its variation is at the excited "
                        "frequencies). Check the input/output names, or raise the excitation rms.")


def plant_component(fmu: str, fmi_version: int = 2, kind: str | None = None,
                    parameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """The scenario component of a plant named on the command line or in Python: a built-in name, or a
    ``.fmu`` file relative to the current folder (made absolute; ``UserError`` naming the path tried).

    Parameters
    ----------
    fmu : str
        A built-in FMU name or a ``.fmu`` path.
    fmi_version : int
        2 or 3 (built-in names only).
    kind : str, optional
        ``"cs"`` or ``"me"``.
    parameters : dict, optional
        Start values for the FMU's parameters.
    """
    comp: dict[str, Any] = {"fmu": fmu}
    if not fmu.lower().endswith(".fmu"):
        comp["fmi_version"] = fmi_version
    elif not Path(fmu).is_file():
        raise UserError(f"FMU file {fmu!r} does not exist ({Path(fmu).absolute()}).")
    else:
        comp["fmu"] = str(Path(fmu).resolve())
    if kind:
        comp["kind"] = kind
    if parameters:
        comp["parameters"] = dict(parameters)
    return comp


#: The disturbance frequencies theta* is checked for when neither the caller nor the scenario names any:
#: the four sinusoids of the paper's Section IV (rad/s).
DEFAULT_CHECK_FREQUENCIES = (37.3, 75.6, 111.9, 303.5)


def identify_plant(component: dict[str, Any], input: str, output: str, *, h: float = 1e-4,
                   order: int = 3, rel_degree: int | None = 0, band: tuple[float, float] = (1.0, 600.0),
                   measure_band: tuple[float, float] | None = None, periods: int = 4, settle_periods: int = 1,
                   n_lines: int | None = 600, excitation: str = "multisine", rms: float = 1.0,
                   noise_rms: float = 0.0, seed: int = 0, out_dir: str | Path,
                   base: Path | None = None, frequencies: list[float] | None = None, N: int = 50,
                   lam: float | None = None, v0: float = 0.05, source: str = "identify",
                   source_fmu: str = "") -> Identification:
    """Run the experiment, fit, check; write model.json, bode.png, frf/fit/check tables into ``out_dir``.

    The check designs theta* of eq. (7) (``controller.design.theta_star``,
    order ``N``, pole ``lam``, default the controller's) for the disturbance
    ``frequencies`` (default :data:`DEFAULT_CHECK_FREQUENCIES`; an empty list:
    Delta_m only) on the identified model and evaluates (3)/(8), (4), (9), (19)
    for that K on the measured Delta_m: what the adaptive law converges to if
    it finds theta*.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    band = (float(band[0]), float(band[1]))
    exc, frf = run_experiment(component, input, output, h=h, band=band, measure_band=measure_band,
                              periods=periods, settle_periods=settle_periods, n_lines=n_lines,
                              excitation=excitation, rms=rms, noise_rms=noise_rms, seed=seed,
                              out_dir=out / "experiment", base=base, source=source)
    try:
        fit = ci.fit_model(frf.w, frf.G, order=order, rel_degree=rel_degree, band=band, h=h,
                           sigma=frf.sigma if noise_rms > 0 else None)
    except ValueError as e:
        raise UserError(f"{source}: cannot fit order {order} over {band}: {e}.") from None
    ctrl = None
    asked = frequencies is not None
    check_note = ""
    if not asked:
        frequencies = list(DEFAULT_CHECK_FREQUENCIES)
    from cosim.controller.adaptive import DEFAULT_LAM

    lam = DEFAULT_LAM if lam is None else float(lam)
    if frequencies:
        from cosim.controller.design import theta_star

        try:
            ctrl = theta_star(fit.ss(), list(frequencies), N=N, lam=lam)
        except Exception as e:  # noqa: BLE001 - the default check must not cost the user the model
            if asked:
                raise UserError(f"{source}: cannot design theta* for the check on the identified model: "
                                f"{e}.") from None
            check_note = f"theta* of the default check could not be designed on this model ({e})"
            frequencies = []
    per, verdict = ci.robustness_check(frf, fit.sections, ctrl, omegas=frequencies or None, v0=v0)
    meta = {"source_fmu": source_fmu, "input": input, "output": output, "h": h, "periods": periods,
            "settle_periods": settle_periods, "excitation": exc.kind, "n_lines": int(exc.lines.size),
            "measure_band": [float(frf.w.min()), float(frf.w.max())], "rms": rms, "noise_rms": noise_rms,
            "seed": seed, "crest_factor": exc.crest_factor,
            "check": {"frequencies": list(frequencies or []), "N": N, "lam": lam, "v0": v0,
                      "note": check_note, "verdict": verdict.to_dict(orient="records")},
            "max_abs_Delta_m_measured_band": float(per["abs_Delta_m"].max()),
            "note": "continuous-time model; fitted to the ZOH-sampled response at h (controller.identify)"}
    ident = Identification(fit=fit, frf=frf, excitation=exc, per_frequency=per, verdict=verdict, meta=meta)
    write_outputs(ident, out)
    return ident


def write_outputs(ident: Identification, out: Path) -> dict[str, Path]:
    """Write model.json, frf.csv, fit.csv, check.csv, check.md and bode.png.

    Parameters
    ----------
    ident : Identification
        The identification.
    out : pathlib.Path
        The output folder.
    """
    paths = {"model": out / "model.json", "bode": out / "bode.png", "frf": out / "frf.csv",
             "fit": out / "fit.csv", "check_csv": out / "check.csv", "check_md": out / "check.md"}
    paths["model"].write_text(json.dumps(ident.model_dict(), indent=2))
    ident.frf.table().to_csv(paths["frf"], index=False)
    ident.fit.table().to_csv(paths["fit"], index=False)
    ident.per_frequency.to_csv(paths["check_csv"], index=False)
    md = ["# Identification check", "",
          f"Model order {ident.fit.order}, relative degree {ident.fit.rel_degree}, fit band "
          f"{ident.fit.band[0]:g}-{ident.fit.band[1]:g} rad/s, max relative fit error "
          f"{ident.fit.fit_error:.3g}; condition {ident.fit.info.get('condition', float('nan')):.3g} "
          "(relative change of poles/zeros/gain per relative change of the measured response).", ""]
    if ident.fit.warnings:
        md += ["**Warning: the data may not determine this model.**", ""]
        md += [f"- {w}" for w in ident.fit.warnings] + [""]
    md += [
          "Delta_m = G_measured / G0 - 1 (eq. (1)), G0 = the identified model, both ZOH-sampled at h, "
          f"over the measured band {ident.frf.w.min():.4g}-{ident.frf.w.max():.4g} rad/s: "
          f"max |Delta_m| = {ident.per_frequency['abs_Delta_m'].max():.3g} at "
          f"{ident.frf.w[int(np.argmax(ident.per_frequency['abs_Delta_m']))]:.4g} rad/s.", ""]
    if ident.meta.get("check", {}).get("note"):
        md += [f"Note: {ident.meta['check']['note']}; Delta_m only.", ""]
    if len(ident.verdict) > 1:
        chk = ident.meta.get("check", {})
        md += [f"Checked controller: theta* of eq. (7) designed on the identified model for the disturbance "
               f"frequencies {chk.get('frequencies')} rad/s (N = {chk.get('N')}, lambda = {chk.get('lam'):g} "
               "rad/s); the H-infinity figures are "
               "maxima over the measured lines (a lower bound between lines).", ""]
        for row in ident.verdict.itertuples():
            if not np.isfinite(row.value):
                continue
            judged = row.holds is not None and not (isinstance(row.holds, float) and np.isnan(row.holds))
            verdict = f" -> {'holds' if row.holds else 'FAILS'}" if judged else ""
            where_ = f" (fails at {row.failing_w} rad/s)" if row.failing_w else ""
            md.append(f"- eq. {row.equation}: {row.quantity} = {row.value:.4g}{verdict}{where_}")
        md.append("")
    if len(ident.verdict):
        v = ident.verdict
        md += [v.to_markdown(index=False) if _has_tabulate() else v.to_string(index=False), ""]
    paths["check_md"].write_text("\n".join(md))
    _bode(ident, paths["bode"])
    ident.paths = paths
    return paths


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401
    except ImportError:
        return False
    return True


def _bode(ident: Identification, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frf, fit = ident.frf, ident.fit
    w = frf.w
    wd = np.geomspace(w.min(), w.max(), 800)
    fit_d = ci.zoh_freqresp(fit.sections, wd, frf.h)
    fit_c = fit.freqresp(wd)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.errorbar(w, 20 * np.log10(np.abs(frf.G)), yerr=20 / np.log(10) * 2 * frf.sigma / np.abs(frf.G),
                 fmt=".", ms=3, label="measured (ZOH-sampled)")
    ax1.semilogx(wd, 20 * np.log10(np.abs(fit_d)), label=f"fit, order {fit.order}, ZOH at h")
    ax1.semilogx(wd, 20 * np.log10(np.abs(fit_c)), "--", lw=0.8, label="fit, continuous G(jw)")
    for x in fit.band:
        ax1.axvline(x, color="0.7", lw=0.6)
        ax2.axvline(x, color="0.7", lw=0.6)
    ax1.set_ylabel("|G| (dB)")
    ax1.legend(fontsize=8)
    ax2.semilogx(w, np.degrees(np.unwrap(np.angle(frf.G))), ".", ms=3)
    ax2.semilogx(wd, np.degrees(np.unwrap(np.angle(fit_d))))
    ax2.semilogx(wd, np.degrees(np.unwrap(np.angle(fit_c))), "--", lw=0.8)
    ax2.set_ylabel("phase (deg)")
    ax2.set_xlabel("w (rad/s)")
    ax1.set_title(f"identified model, max rel. error {fit.fit_error:.2g} over "
                  f"{fit.band[0]:g}-{fit.band[1]:g} rad/s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _identify_options(table: dict[str, Any], where: str) -> dict[str, Any]:
    from cosim.engine.model.suggest import did_you_mean

    opts: dict[str, Any] = {}
    for key, value in table.items():
        if key not in IDENTIFY_KEYS:
            raise UserError(f"{where} key {key!r}: unknown key{did_you_mean(key, IDENTIFY_KEYS)}")
        types, _ = IDENTIFY_KEYS[key]
        if isinstance(value, bool) or not isinstance(value, types):
            raise UserError(f"{where} key {key!r}: wrong type {value!r}.")
    for key, (_, default) in IDENTIFY_KEYS.items():
        opts[key] = table.get(key, default)
    for key in ("band", "measure_band"):
        b = opts[key]
        if b is not None:
            if len(b) != 2 or not all(isinstance(x, (int, float)) for x in b) or not 0 < b[0] < b[1]:
                raise UserError(f"{where} key {key!r}: must be [low, high] in rad/s with 0 < low < high, "
                                f"got {b!r}.")
            opts[key] = (float(b[0]), float(b[1]))
    rd = opts["rel_degree"]
    if isinstance(rd, str):
        if rd != "auto":
            raise UserError(f"{where} key 'rel_degree': an integer or \"auto\", got {rd!r}.")
        opts["rel_degree"] = None
    return opts


def identify_for_scenario(scenario: Any, run_dir: str | Path) -> Path:
    """The scenario hook: run ``[identify]`` on its plant component, write the model in ``run_dir``.

    Returns the path of ``run_dir/identify/model.json``, which controllers with
    ``G0 = "identified"`` use.
    """
    d = scenario.to_dict()
    where = f"{scenario.source}: [identify]"
    table = d.get("identify")
    if table is None:
        raise UserError(f"{scenario.source}: no [identify] table.")
    opts = _identify_options(table, where)
    name = opts["plant"]
    comps = d["components"]
    if name is None:
        fmus_ = [n for n, c in comps.items() if "fmu" in c]
        if len(fmus_) != 1:
            raise UserError(f"{where}: missing key 'plant' (the component to identify; FMU components: "
                            f"{', '.join(fmus_) or 'none'}).")
        name = fmus_[0]
    comp = comps[name]
    if "fmu" not in comp:
        raise UserError(f"{where} key 'plant': component {name!r} is a Python block; "
                        "identification needs an FMU.")
    h = float(opts["step"] or d["run"]["step"])
    out = Path(run_dir) / "identify"
    # the check's controller: the parameters of the controller that will use the identified model
    users = [c["parameters"] for c in comps.values() if c.get("parameters", {}).get("G0") == "identified"]
    cpar = users[0] if users else {}
    freqs = opts["frequencies"] or d.get("report", {}).get("frequencies")
    ident = identify_plant(
        comp, opts["input"], opts["output"], h=h, order=opts["order"], rel_degree=opts["rel_degree"],
        band=opts["band"], measure_band=opts["measure_band"], periods=opts["periods"],
        settle_periods=opts["settle_periods"], n_lines=opts["n_lines"], excitation=opts["excitation"],
        rms=float(opts["rms"]), noise_rms=float(opts["noise_rms"]), seed=opts["seed"], out_dir=out,
        base=scenario.base, frequencies=freqs, N=int(opts["N"] or cpar.get("N", 50)),
        lam=opts["lam"] or cpar.get("lam"), v0=float(opts["v0"]), source=where, source_fmu=str(comp["fmu"]))
    return ident.paths["model"]
