"""What the sweep page says about its figures (:mod:`fraglab.service.figures` names, draws and
caches them): the ``alt`` text of each."""

from __future__ import annotations


def alt_text(kind: str, H: float | None, Hs: list[float], v0s: list[float], thickness: list[dict]) -> str:
    """What a figure shows, for its ``alt``: the axes, the curves and the key numbers."""
    hs = ", ".join(f"{h:g}" for h in Hs)
    vs = ", ".join(f"{v:.3g}" for v in v0s[:8]) + (" ..." if len(v0s) > 8 else "")
    if kind == "moments":
        vc = [f"v_c = {t['v_c']:.3g} c at H = {t['H']:g}" for t in thickness if t.get("v_c") is not None]
        return (
            f"Line plot of the average moment ratio <M2/M1>, in particle masses, against the impact "
            f"velocity v0/c, one line with error bars per thickness H = {hs} <d>; a dotted vertical line "
            f"marks each critical velocity" + (f" ({'; '.join(vc)})." if vc else ".")
        )
    if kind == "massdist":
        return (
            f"Log-log plot of the fragment mass distribution p(m) against m/M_tot at H = {H:g} <d>, one "
            f"curve per impact velocity v0/c = {vs}, with dashed power-law guides of the fitted exponent tau."
        )
    if kind == "subsets":
        return (
            f"Log-log plots of p(m) at H = {H:g} <d> for all fragments and for the bulk, surface and "
            "spanning subsets, at the lowest velocity, the one nearest v_c and the highest velocity."
        )
    return (
        f"Four log-log panels (all, bulk, surface, spanning fragments) of the mass distributions at "
        f"H = {H:g} <d> rescaled by powers of v0/c so that the velocities collapse, with the fitted "
        "master curve where the data constrain it."
    )
