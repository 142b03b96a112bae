"""The figure of ``fraglab diagnose`` (:mod:`fraglab.engine.run.diagnosis`): for each diagnosed
point, (a) the energy dissipated per ring of r_plane by the contacts and by the beams, (b) the
pulse's largest speed per ring over the impact speed, (c) the touching and sliding contacts over
time, (d) the ledger over time; a plain Figure outside pyplot."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .style import LEGEND_FS, TITLE_FS


def _label(point) -> str:
    return f"H = {point['H']:g}, v0 = {point['v0']:g} c"


def diagnosis_figure(points: list[dict]) -> Figure:
    """Four panels over the points of :func:`fraglab.engine.run.diagnosis.by_point` (the first
    realisation of each point is drawn; r_d is marked in (a))."""
    fig = Figure(figsize=(12.0, 9.0))
    (a, b), (c, d) = fig.subplots(2, 2)
    colours = [f"C{k}" for k in range(10)]
    for k, point in enumerate(points):
        col = colours[k % 10]
        diag = point["realisations"][0]["diagnosis"]
        r = np.asarray(diag["r"])
        final = {name: np.asarray(v) for name, v in diag["final"].items()}
        contacts = final["W_contact_normal"] + final["W_contact_friction"]
        beams = final["W_beam_dashpots"] + final["E_broken_beams"]
        a.plot(r, contacts, color=col, label=f"{_label(point)}: contacts")
        a.plot(r, beams, color=col, ls="--", label="beams (dashpots + broken)")
        if point["r_d"] is not None:
            a.axvline(point["r_d"], color=col, lw=0.8, ls=":")
        speed = np.asarray(diag["max_speed"]) / diag["v_imp"]
        b.semilogy(r[speed > 0], speed[speed > 0], color=col, label=_label(point))
        time = diag["time"]
        c.plot(time["t"], time["contacts_touching"], color=col, label=f"{_label(point)}: touching")
        c.plot(time["t"], time["contacts_sliding"], color=col, ls="--", label="sliding")
        d.plot(time["t"], np.add(time["W_contact_normal"], time["W_contact_friction"]), color=col, label=_label(point))
        d.plot(time["t"], np.add(time["W_beam_dashpots"], time["E_broken_beams"]), color=col, ls="--")
        d.plot(time["t"], time["E_kin"], color=col, ls=":")
    a.set(xlabel="r_plane [<d>]", ylabel="dissipated in the ring / E_imp")
    a.set_title("(a) where the energy goes (dotted: r_d)", fontsize=TITLE_FS)
    b.set(xlabel="r_plane [<d>]", ylabel="largest speed in the ring / v_imp")
    b.set_title("(b) the pulse", fontsize=TITLE_FS)
    c.set(xlabel="t [t0]", ylabel="unbonded contacts")
    c.set_title("(c) touching (solid) and sliding (dashed) contacts", fontsize=TITLE_FS)
    d.set_xscale("symlog", linthresh=1.0)
    d.set(xlabel="t [t0] (linear below 1, log above)", ylabel="/ E_imp")
    d.set_title("(d) contacts (solid), beams (dashed), kinetic (dotted)", fontsize=TITLE_FS)
    for ax in (a, b, c, d):
        ax.legend(fontsize=LEGEND_FS)
    fig.tight_layout()
    return fig
