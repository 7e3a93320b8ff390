"""Identify a p x m plant FMU (``cosim identify`` with several ``--input`` / ``--output``).

Each input is excited in turn through ``cosim.study.identify.run_experiments`` (the same
experiment as for one channel: multisine or chirp through the master, any FMI version or
kind), once per input with every output recorded; ``controller.mimo_identify`` fits every channel and
measures the coupling.  Written into the output folder:

``model2x2.json`` (``model_mimo.json`` when not 2 x 2)
    ``{"inputs": [...], "outputs": [...], "entries": [[{"sections": [...], ...} | null, ...], ...],
    "coupling": [...]}``; the ``CoupledAdaptiveController`` block's ``G0`` can point at it.
``coupling.csv``
    the measured |G_ij / G_ii| per off-diagonal channel (median, range over the fit band).
``frf_<output>_<input>.csv``
    the measured response of each channel.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.controller import mimo_identify as cmi
from cosim.engine.errors import UserError
from cosim.study.identify import run_experiments


def identify_plant_mimo(component: dict[str, Any], inputs: list[str], outputs: list[str], *, h: float = 1e-4,
                        order: int = 3, rel_degree: int | None = 0, band: tuple[float, float] = (1.0, 600.0),
                        out_dir: str | Path, source: str = "identify", source_fmu: str = "",
                        **experiment: Any) -> dict[str, Any]:
    """Experiments, per-channel fits and the coupling; returns the JSON document it wrote.

    ``experiment`` takes the keyword arguments of ``run_experiments`` (measure_band, periods,
    settle_periods, n_lines, excitation, rms, noise_rms, seed, base).  A cross channel whose output
    does not respond to its input is recorded as a zero entry (no measurable coupling); a diagonal
    one is an error.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    band = (float(band[0]), float(band[1]))
    p, m = len(outputs), len(inputs)
    if len(set(inputs)) != m or len(set(outputs)) != p:
        raise UserError(f"{source}: --input / --output names must be distinct, got {inputs} and {outputs}.")
    w = None
    G = sigma = None
    for j, u in enumerate(inputs):
        # one run per input, every output recorded: the same FRFs as a run per (input, output) pair
        _, frfs = run_experiments(component, u, outputs, h=h, band=band, out_dir=out / f"experiment_{u}",
                                  sources=[f"{source} ({u} -> {y})" for y in outputs], **experiment)
        for i, (y, frf) in enumerate(zip(outputs, frfs, strict=True)):
            if isinstance(frf, UserError):
                if i == j or p != m or "does not respond" not in str(frf):
                    raise frf
                continue                                    # no measurable coupling: a zero entry
            if w is None:
                w = frf.w
                G = np.full((w.size, p, m), np.nan, complex)
                sigma = np.zeros((w.size, p, m))
            G[:, i, j], sigma[:, i, j] = frf.G, frf.sigma
            frf.table().to_csv(out / f"frf_{y}_{u}.csv", index=False)
    noisy = float(experiment.get("noise_rms", 0.0) or 0.0) > 0
    try:
        fits = cmi.fit_matrix(w, G, h=h, order=order, rel_degree=rel_degree, band=band,
                              sigma=sigma if noisy else None)
    except ValueError as e:
        raise UserError(f"{source}: cannot fit order {order} over {band}: {e}.") from None
    coupling = cmi.coupling_table(w, np.nan_to_num(G), band, inputs, outputs) if p == m else pd.DataFrame()
    doc = {"inputs": list(inputs), "outputs": list(outputs), "source_fmu": source_fmu, "h": h,
           "entries": [[None if f is None else f.to_dict() for f in row] for row in fits],
           "coupling": coupling.to_dict(orient="records"),
           "note": "one continuous-time model per channel, fitted to the ZOH-sampled response at h"}
    name = "model2x2.json" if (p, m) == (2, 2) else "model_mimo.json"
    (out / name).write_text(json.dumps(doc, indent=2))
    coupling.to_csv(out / "coupling.csv", index=False)
    doc["paths"] = {"model": str(out / name), "coupling": str(out / "coupling.csv")}
    doc["fits"] = fits
    return doc


def entries_from_json(doc: dict[str, Any], where: str) -> list[list[Any]]:
    """The 2 x 2 nested list of section lists (or None) of a ``model2x2.json`` document."""
    from cosim.controller.sections import Section

    try:
        rows = doc["entries"]
        if len(rows) != 2 or any(len(r) != 2 for r in rows):
            raise ValueError("need 2 x 2 entries")
        return [[None if e is None else [Section(tuple(map(float, s["num"])), tuple(map(float, s["den"])),
                                                 s.get("name", "")) for s in e["sections"]]
                 for e in row] for row in rows]
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{where} key 'parameters.G0': not a valid 2 x 2 model JSON ({exc}); expected "
                        '{"entries": [[{"sections": [...]}, ...], [...]]} as cosim identify writes.'
                        ) from None
