"""Least-squares tau of p(m) ~ m^-tau on the log-binned density (docs/model.md 10.5, estimator (a)
of :mod:`.tau`): weighted least squares of ln p against ln m over a window, weights n_k
(sigma_ln p = 1/sqrt(n_k)), with a bootstrap over realisations and a scan of windows.
"""

from __future__ import annotations

import numpy as np


def _wls_line(x, y, w):
    """Weighted LS y = c + s x with weights w = 1/sigma^2; returns slope, its error, chi2/dof."""
    W = w.sum()
    xm = (w * x).sum() / W
    ym = (w * y).sum() / W
    Sxx = (w * (x - xm) ** 2).sum()
    slope = (w * (x - xm) * (y - ym)).sum() / Sxx
    c = ym - slope * xm
    resid = y - c - slope * x
    dof = max(x.size - 2, 1)
    chi2 = float((w * resid**2).sum() / dof)
    return float(slope), float(np.sqrt(1.0 / Sxx)), float(c), chi2


def fit_tau_ls(md, lo: float, hi: float, *, n_boot: int = 1000, seed: int = 0, min_bins: int = 3) -> dict | None:
    """Least-squares tau on a MassDistribution over the window [lo, hi] in m/M_tot
    (docs/model.md 10.5): bins lying entirely inside the window with n_k > 0, fit of
    ln p_k = c - tau ln m_k with weights n_k (sigma_ln p = 1/sqrt(n_k)).

    ``err`` is the bootstrap-over-realisations standard deviation (when the
    per-realisation counts are available), ``err_fit`` the WLS error for known sigma.
    """
    e = md.bin_edges
    inwin = (e[:-1] >= lo * (1 - 1e-9)) & (e[1:] <= hi * (1 + 1e-9))
    n = md.counts["all"]
    use = inwin & (n > 0)
    if use.sum() < min_bins:
        return None
    x = np.log(md.bin_centres[use])
    y = np.log(md.p["all"][use])
    slope, err_fit, c, chi2 = _wls_line(x, y, n[use].astype(float))
    out = {
        "tau": -slope,
        "err_fit": err_fit,
        "chi2_red": chi2,
        "intercept": c,
        "lo": float(lo),
        "hi": float(hi),
        "n_bins": int(use.sum()),
        "n_tail": int(n[use].sum()),
        "n_sparse_bins": int(np.sum(n[use] < 10)),
        "method": "weighted least squares of ln p on ln m, log bins, weights n_k",
    }
    cpr = md.counts_per_realisation
    if cpr is not None and cpr.shape[0] > 1 and n_boot > 0:
        rng = np.random.default_rng(seed)
        R = cpr.shape[0]
        nfr = cpr.sum(axis=1)  # fragments inside the edges per realisation
        w = md.bin_widths
        boot_list: list[float] = []
        cu = cpr[:, use]
        for chunk in np.array_split(np.arange(n_boot), max(1, n_boot // 200)):
            idx = rng.integers(0, R, size=(chunk.size, R))
            counts = cu[idx].sum(axis=1).astype(float)  # (B, K_use)
            Ntot = nfr[idx].sum(axis=1).astype(float)
            for cnt, Nt in zip(counts, Ntot):
                ok = cnt > 0
                if ok.sum() < min_bins:
                    continue
                yy = np.log(cnt[ok] / (Nt * w[use][ok]))
                boot_list.append(-_wls_line(x[ok], yy, cnt[ok])[0])
        boot = np.asarray(boot_list)
        out["err"] = float(boot.std(ddof=1)) if boot.size > 1 else float("nan")
        out["n_boot"] = int(boot.size)
    else:
        out["err"] = err_fit * max(1.0, np.sqrt(chi2))
        out["n_boot"] = 0
    return out


def ls_window_scan(md, lows, highs, **kw) -> list[dict]:
    """tau from fit_tau_ls for every window (lo, hi) in lows x highs with lo < hi (window dependence)."""
    out = []
    for lo in lows:
        for hi in highs:
            if lo < hi:
                f = fit_tau_ls(md, lo, hi, **kw)
                if f is not None:
                    out.append(f)
    return out
