"""Power-law exponent tau of p(m) ~ m^-tau (docs/model.md 10.5).

Two estimators, both reported with their fit window:

(a) ``fit_tau_ls`` (:mod:`.tau_ls`): weighted least squares of ln p against ln m on the log-binned
    density over a window, weights n_k (sigma_ln p = 1/sqrt(n_k)).
(b) maximum likelihood after Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009):
    ``mle_continuous`` (lower bound only, closed form), ``mle_truncated`` (continuous,
    lower and upper bound), ``mle_discrete`` (fragment size s in particles,
    P(s) = s^-tau / sum_{s'=a}^{b} s'^-tau); the lower bound can be selected by the
    Kolmogorov-Smirnov distance (``select_lower_bound_*``).

Uncertainties: the Fisher-information standard error, and a bootstrap over
*realisations* (docs/model.md 10.5: fragments of one run are correlated through mass
conservation).  Both MLEs are exponential families in ln m, so the estimate depends on
the data only through (n, sum ln m) inside the window; the bootstrap resamples those
per-realisation sums, which makes thousands of resamples cheap.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import brentq

# ----------------------------------------------------------------------------------------
# continuous, truncated power law on [lo, hi]: u = ln(x/lo) in [0, Lw], density ~ exp(-lam u),
# lam = tau - 1.


def _trunc_mean_u(lam, Lw):
    """E[u] of the truncated exponential in u on [0, Lw] with rate lam (any sign; Lw may be inf)."""
    lam = np.asarray(lam, dtype=np.float64)
    if np.isinf(Lw):
        return 1.0 / lam
    t = lam * Lw
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        h = Lw * (1.0 / t - 1.0 / np.expm1(t))
    small = np.abs(t) < 1e-6
    return np.where(small, Lw * (0.5 - t / 12.0), h)


def _trunc_var_u(lam, Lw):
    """Var[u] of the same distribution: Lw^2 (1/t^2 - 1/(4 sinh^2(t/2))), t = lam Lw."""
    lam = np.asarray(lam, dtype=np.float64)
    if np.isinf(Lw):
        return 1.0 / lam**2
    t = lam * Lw
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        v = Lw**2 * (1.0 / t**2 - 1.0 / (4.0 * np.sinh(t / 2.0) ** 2))
    small = np.abs(t) < 1e-3
    return np.where(small, Lw**2 * (1.0 / 12.0 - t**2 / 240.0), v)


def mle_continuous(x, xmin: float) -> dict:
    """CSN continuous MLE with a lower bound only: tau = 1 + n / sum ln(x/xmin),
    standard error (tau - 1)/sqrt(n) (CSN eq. 3.1 and 3.2)."""
    x = np.asarray(x, dtype=np.float64)
    x = x[x >= xmin]
    n = x.size
    if n < 2:
        return {"tau": float("nan"), "err_fisher": float("nan"), "n_tail": int(n)}
    tau = 1.0 + n / np.log(x / xmin).sum()
    return {"tau": float(tau), "err_fisher": float((tau - 1.0) / np.sqrt(n)), "n_tail": int(n)}


def _solve_trunc(mean_u: float, Lw: float) -> float:
    """lam with E[u] = mean_u (E[u] decreases monotonically from Lw to 0 as lam goes -inf..inf)."""
    if not np.isfinite(Lw):
        return 1.0 / mean_u if mean_u > 0 else float("nan")
    if not (0.0 < mean_u < Lw):
        return float("nan")
    f = lambda lam: float(_trunc_mean_u(lam, Lw)) - mean_u
    a, b = -1.0, 1.0
    while f(a) < 0:
        a *= 2.0
        if a < -1e6:
            return float("nan")
    while f(b) > 0:
        b *= 2.0
        if b > 1e6:
            return float("nan")
    return brentq(f, a, b, xtol=1e-12, rtol=1e-12)


def mle_truncated(x, lo: float, hi: float | None) -> dict:
    """Continuous MLE on [lo, hi]: maximises
    l(tau) = -tau sum ln x + n ln[(tau-1)/(lo^(1-tau) - hi^(1-tau))] (docs/model.md 10.5).

    The stationarity condition is E_tau[ln(x/lo)] = mean ln(x/lo); the Fisher error is
    1/sqrt(n Var_tau[ln x]).  ``hi=None`` is the untruncated CSN case.
    """
    x = np.asarray(x, dtype=np.float64)
    hi_v = np.inf if hi is None else float(hi)
    sel = x[(x >= lo) & (x <= hi_v)]
    n = sel.size
    Lw = np.log(hi_v / lo) if np.isfinite(hi_v) else np.inf
    if n < 2:
        return {"tau": float("nan"), "err_fisher": float("nan"), "n_tail": int(n)}
    mean_u = float(np.log(sel / lo).mean())
    lam = _solve_trunc(mean_u, Lw)
    var = float(_trunc_var_u(lam, Lw)) if np.isfinite(lam) else float("nan")
    return {
        "tau": float(1.0 + lam),
        "err_fisher": float(1.0 / np.sqrt(n * var)) if var > 0 else float("nan"),
        "n_tail": int(n),
    }


def ks_truncated(x, lo: float, hi: float | None, tau: float) -> float:
    """KS distance between the data in [lo, hi] and the fitted truncated power law."""
    x = np.sort(np.asarray(x, dtype=np.float64))
    hi_v = np.inf if hi is None else float(hi)
    x = x[(x >= lo) & (x <= hi_v)]
    n = x.size
    if n == 0:
        return float("nan")
    lam = tau - 1.0
    u = np.log(x / lo)
    Lw = np.log(hi_v / lo) if np.isfinite(hi_v) else np.inf
    if abs(lam) < 1e-12:
        F = u / Lw
    elif np.isinf(Lw):
        F = -np.expm1(-lam * u)
    else:
        F = np.expm1(-lam * u) / np.expm1(-lam * Lw)
    i = np.arange(1, n + 1)
    return float(max(np.max(i / n - F), np.max(F - (i - 1) / n)))


# ----------------------------------------------------------------------------------------
# discrete, truncated power law in s on [a, b]

_TAIL_CAP = 100000


class _DiscreteSupport:
    """Precomputed ln s on [a, b] (b None: to a cap, plus an integral tail for tau > 1)."""

    def __init__(self, a: int, b: int | None):
        self.a, self.b = int(a), (None if b is None else int(b))
        top = self.b if self.b is not None else max(_TAIL_CAP, 100 * self.a)
        self.s = np.arange(self.a, top + 1, dtype=np.float64)
        self.ln = np.log(self.s)
        self.top = top

    def moments(self, tau: float):
        """E_tau[ln s] and Var_tau[ln s] under P(s) ~ s^-tau on the support."""
        lw = -tau * self.ln
        lw -= lw.max()
        w = np.exp(lw)
        Z, Z1, Z2 = w.sum(), (w * self.ln).sum(), (w * self.ln**2).sum()
        if self.b is None and tau > 1:
            # tail beyond top + 1/2 by integrals of s^-tau, ln s s^-tau, ln^2 s s^-tau (scaled like w)
            c = np.exp(-tau * np.log(self.top + 0.5) - (-tau * self.ln).max())
            T = self.top + 0.5
            k = tau - 1.0
            lT = np.log(T)
            t0 = c * T / k
            t1 = t0 * (lT + 1.0 / k)
            t2 = t0 * (lT**2 + 2 * lT / k + 2.0 / k**2)
            Z, Z1, Z2 = Z + t0, Z1 + t1, Z2 + t2
        m = Z1 / Z
        return m, max(Z2 / Z - m * m, 0.0)

    def mean_ln_many(self, taus: np.ndarray, chunk: int = 256) -> np.ndarray:
        """E_tau[ln s] for many tau at once (vectorised; used by the bootstrap)."""
        taus = np.asarray(taus, dtype=np.float64)
        out = np.empty(taus.size)
        if self.b is None:
            for i, t in enumerate(taus):
                out[i] = self.moments(t)[0] if t > 1 else np.nan
            return out
        for a in range(0, taus.size, chunk):
            t = taus[a : a + chunk, None]
            lw = -t * self.ln[None, :]
            lw -= lw.max(axis=1, keepdims=True)
            w = np.exp(lw)
            out[a : a + chunk] = (w * self.ln).sum(axis=1) / w.sum(axis=1)
        return out

    def cdf(self, tau: float) -> np.ndarray:
        lw = -tau * self.ln
        lw -= lw.max()
        w = np.exp(lw)
        return np.cumsum(w) / w.sum()


def _solve_discrete(support: _DiscreteSupport, mean_ln: float, lo=-8.0, hi=12.0) -> float:
    f = lambda t: support.moments(t)[0] - mean_ln
    flo, fhi = f(lo), f(hi)
    if not (flo > 0 > fhi):
        return float("nan")
    return brentq(f, lo, hi, xtol=1e-10, rtol=1e-12)


def mle_discrete(s, s_lo: int, s_hi: int | None = None) -> dict:
    """Discrete MLE in fragment size s (particles) on [s_lo, s_hi] (docs/model.md 10.5,
    CSN eq. 3.5): maximises -tau sum ln s - n ln sum_{s'=s_lo}^{s_hi} s'^-tau, i.e. solves
    E_tau[ln s] = mean ln s; Fisher error 1/sqrt(n Var_tau[ln s])."""
    s = np.asarray(s)
    top = np.inf if s_hi is None else s_hi
    sel = s[(s >= s_lo) & (s <= top)]
    n = sel.size
    if n < 2:
        return {"tau": float("nan"), "err_fisher": float("nan"), "n_tail": int(n)}
    sup = _DiscreteSupport(s_lo, s_hi)
    tau = _solve_discrete(sup, float(np.log(sel).mean()))
    var = sup.moments(tau)[1] if np.isfinite(tau) else float("nan")
    return {
        "tau": float(tau),
        "err_fisher": float(1.0 / np.sqrt(n * var)) if var > 0 else float("nan"),
        "n_tail": int(n),
    }


def ks_discrete(s, s_lo: int, s_hi: int | None, tau: float) -> float:
    """KS distance between the empirical and the fitted discrete CDF on [s_lo, s_hi]."""
    s = np.asarray(s).astype(np.int64)
    sup = _DiscreteSupport(s_lo, s_hi)
    top = sup.top
    sel = s[(s >= s_lo) & (s <= top)]
    if sel.size == 0:
        return float("nan")
    emp = np.cumsum(np.bincount(sel - s_lo, minlength=top - s_lo + 1)) / sel.size
    return float(np.max(np.abs(emp - sup.cdf(tau))))


#: Smallest fragment size the lower bound s_lo may take by default: single spheres (s = 1)
#: are the debris peak of the simulated plates and are excluded unless asked for.
S_MIN_DEFAULT = 2


def lower_bound_candidates(s_min: int, cap: int, max_candidates: int = 40) -> np.ndarray:
    """Candidate lower bounds s_lo: every integer in [s_min, cap] when there are at most
    ``max_candidates``, else the first ``max_candidates // 2`` integers and log-spaced
    integers above them (the KS distance varies slowly at large s_lo)."""
    s_min, cap = int(s_min), int(cap)
    if cap < s_min:
        return np.zeros(0, dtype=np.int64)
    if cap - s_min + 1 <= max_candidates:
        return np.arange(s_min, cap + 1, dtype=np.int64)
    k = max_candidates // 2
    head = np.arange(s_min, s_min + k, dtype=np.int64)
    tail = np.unique(np.rint(np.geomspace(s_min + k, cap, max_candidates - k)).astype(np.int64))
    return np.unique(np.concatenate([head, tail]))


def select_lower_bound_discrete(
    s,
    s_hi: int | None,
    *,
    s_lo_max: int | None = None,
    n_min: int = 50,
    min_decades: float = 1.0,
    s_min: int = S_MIN_DEFAULT,
) -> dict | None:
    """CSN selection of s_lo: the candidate (integers from ``s_min``, see
    :func:`lower_bound_candidates`) that minimises the KS distance, with at least ``n_min``
    fragments in the window and s_hi/s_lo >= 10^min_decades.  ``s_min = 2`` (default)
    leaves single spheres out; ``s_min = 1`` lets the window start at s = 1.

    Works on the histogram of s, so each candidate costs O(s_hi), not O(n).
    """
    s = np.asarray(s).astype(np.int64)
    if s.size == 0:
        return None
    s_min = max(int(s_min), 1)
    top = int(s.max()) if s_hi is None else int(s_hi)
    cap = int(np.floor(top / 10**min_decades))
    if s_lo_max is not None:
        cap = min(cap, s_lo_max)
    s_in = s[(s >= 1) & (s <= top)]
    hist = np.bincount(s_in, minlength=top + 1).astype(np.float64)  # hist[k] = count of s == k
    lnk = np.log(np.maximum(np.arange(top + 1), 1))
    # tail sums from k upwards: n(a) and sum ln s over [a, top]
    n_tail_from = np.cumsum(hist[::-1])[::-1]
    S_tail_from = np.cumsum((hist * lnk)[::-1])[::-1]
    best: dict[str, Any] | None = None
    for a in lower_bound_candidates(s_min, cap):
        a = int(a)
        n_tail = int(n_tail_from[a])
        if n_tail < max(n_min, 2):
            break
        sup = _DiscreteSupport(a, s_hi)
        tau = _solve_discrete(sup, S_tail_from[a] / n_tail)
        if not np.isfinite(tau):
            continue
        emp = np.cumsum(hist[a : top + 1]) / n_tail
        model = sup.cdf(tau)[: emp.size]
        D = float(np.max(np.abs(emp - model)))
        if best is None or D < best["ks"]:
            var = sup.moments(tau)[1]
            best = {
                "tau": float(tau),
                "err_fisher": float(1.0 / np.sqrt(n_tail * var)) if var > 0 else float("nan"),
                "n_tail": n_tail,
                "s_lo": a,
                "s_hi": s_hi,
                "ks": D,
            }
    if best is not None:
        best["s_min"] = s_min
        best["n_candidates"] = int(lower_bound_candidates(s_min, cap).size)
    return best


def select_lower_bound_continuous(
    x, hi: float | None, *, n_candidates: int = 100, n_min: int = 50, min_decades: float = 1.0
) -> dict | None:
    """CSN selection of the lower bound for continuous data: candidates are data values
    (at most ``n_candidates`` spread by rank), KS distance minimised; None when no candidate
    leaves ``n_min`` values in the window."""
    x = np.sort(np.asarray(x, dtype=np.float64))
    hi_v = np.inf if hi is None else float(hi)
    x_in = x[x <= hi_v]
    upper = hi_v / 10**min_decades if np.isfinite(hi_v) else x_in[-n_min] if x_in.size >= n_min else -np.inf
    cand = np.unique(x_in[x_in <= upper])
    if cand.size > n_candidates:
        cand = cand[np.unique(np.linspace(0, cand.size - 1, n_candidates).astype(int))]
    best: dict | None = None
    for lo in cand:
        fit = mle_truncated(x_in, lo, hi)
        if fit["n_tail"] < n_min or not np.isfinite(fit["tau"]):
            continue
        D = ks_truncated(x_in, lo, hi, fit["tau"])
        if best is None or D < best["ks"]:
            best = {**fit, "lo": float(lo), "hi": hi, "ks": D}
    return best


# ----------------------------------------------------------------------------------------
# bootstrap over realisations through per-realisation sufficient statistics


def _invert_grid(means: np.ndarray, func, t_lo=-8.0, t_hi=12.0, n=4001) -> np.ndarray:
    """Solve func(t) = mean for many means at once on a fine monotone grid (decreasing func)."""
    grid = np.linspace(t_lo, t_hi, n)
    vals = np.asarray(func(grid), dtype=np.float64)
    ok = np.isfinite(vals)
    grid, vals = grid[ok], vals[ok]
    order = np.argsort(vals)
    out = np.interp(means, vals[order], grid[order], left=np.nan, right=np.nan)
    return out


def bootstrap_tau(
    n_r: np.ndarray,
    S_r: np.ndarray,
    mean_func,
    n_boot: int = 1000,
    seed: int = 0,
    t_lo: float = -8.0,
    t_hi: float = 12.0,
) -> np.ndarray:
    """Bootstrap over realisations: resample (n_r, S_r) pairs, solve mean_func(tau) = S/n.

    ``mean_func`` maps an array of tau to the model's E_tau[ln x] (vectorised)."""
    R = n_r.size
    if R < 2:
        return np.full(0, np.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, R, size=(n_boot, R))
    n = n_r[idx].sum(axis=1)
    S = S_r[idx].sum(axis=1)
    ok = n > 1
    means = np.where(ok, S / np.where(ok, n, 1), np.nan)
    grid_n = 2001
    lo, hi = t_lo, t_hi
    taus = _invert_grid(means, mean_func, lo, hi, grid_n)
    return taus[np.isfinite(taus)]


def _per_realisation_sums(values, offsets, lo, hi, ref):
    """n_r and sum ln(values/ref) over values in [lo, hi] for every realisation."""
    v = np.asarray(values, dtype=np.float64)
    R = offsets.size - 1
    rid = np.repeat(np.arange(R), np.diff(offsets))
    sel = (v >= lo) & (v <= hi)
    n_r = np.bincount(rid[sel], minlength=R).astype(np.float64)
    S_r = np.bincount(rid[sel], weights=np.log(v[sel] / ref), minlength=R)
    return n_r, S_r


def tau_mle_discrete(
    sizes,
    offsets,
    *,
    s_lo: int | str = "auto",
    s_hi: int | None = None,
    n_boot: int = 1000,
    seed: int = 0,
    n_min: int = 50,
    s_min: int = S_MIN_DEFAULT,
) -> dict | None:
    """Discrete MLE of tau on fragment sizes of many realisations, with the window,
    the Fisher error and the bootstrap-over-realisations error (``err``).

    ``s_lo="auto"``: chosen by KS distance over s_lo >= ``s_min`` (2: single spheres
    excluded; 1: included); an integer fixes it."""
    sizes = np.asarray(sizes).astype(np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    if s_lo == "auto":
        fit = select_lower_bound_discrete(sizes, s_hi, n_min=n_min, s_min=s_min)
        if fit is None:
            return None
        fit["s_lo_method"] = f"KS distance minimised over s_lo >= {fit['s_min']}"
    else:
        fit = mle_discrete(sizes, int(s_lo), s_hi)
        if fit["n_tail"] < max(n_min, 2) or not np.isfinite(fit["tau"]):
            return None
        fit = {
            **fit,
            "s_lo": int(s_lo),
            "s_hi": s_hi,
            "ks": ks_discrete(sizes, int(s_lo), s_hi, fit["tau"]),
            "s_min": int(s_lo),
            "s_lo_method": "fixed",
        }
    sup = _DiscreteSupport(fit["s_lo"], s_hi)
    n_r, S_r = _per_realisation_sums(sizes, offsets, fit["s_lo"], np.inf if s_hi is None else s_hi, 1.0)
    boot = bootstrap_tau(n_r, S_r, sup.mean_ln_many, n_boot=n_boot, seed=seed)
    fit["err_fixed_window"] = float(boot.std(ddof=1)) if boot.size > 1 else float("nan")
    fit["err"] = fit["err_fixed_window"]
    fit["n_boot"] = int(boot.size)
    fit["err_method"] = "bootstrap over realisations, window fixed"
    if s_lo == "auto" and s_hi is not None and n_boot > 0:
        # the window choice scatters too: every resample chooses s_lo again (CSN 3.3)
        from .gof import bootstrap_tau_reselect

        rb = bootstrap_tau_reselect(sizes, offsets, s_hi, s_min=s_min, n_min=n_min, n_boot=n_boot, seed=seed)
        if rb["tau"].size > 1:
            fit["err"] = float(rb["tau"].std(ddof=1))
            fit["n_boot"] = int(rb["tau"].size)
            fit["err_method"] = "bootstrap over realisations, s_lo chosen again by KS in every resample"
            fit["s_lo_boot_range"] = [int(np.percentile(rb["s_lo"], 2.5)), int(np.percentile(rb["s_lo"], 97.5))]
    fit["method"] = "discrete MLE (Clauset-Shalizi-Newman), truncated, in fragment size s [particles]"
    return fit


def tau_mle_continuous(
    x, offsets, *, lo: float | str = "auto", hi: float | None = None, n_boot: int = 1000, seed: int = 0, n_min: int = 50
) -> dict | None:
    """Continuous truncated MLE of tau on masses of many realisations (see tau_mle_discrete)."""
    x = np.asarray(x, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    if lo == "auto":
        fit = select_lower_bound_continuous(x, hi, n_min=n_min)
        if fit is None:
            return None
    else:
        fit = mle_truncated(x, float(lo), hi)
        if fit["n_tail"] < max(n_min, 2) or not np.isfinite(fit["tau"]):
            return None
        fit = {**fit, "lo": float(lo), "hi": hi, "ks": ks_truncated(x, float(lo), hi, fit["tau"])}
    lo_v = fit["lo"]
    hi_v = np.inf if hi is None else float(hi)
    Lw = np.log(hi_v / lo_v) if np.isfinite(hi_v) else np.inf
    n_r, S_r = _per_realisation_sums(x, offsets, lo_v, hi_v, lo_v)
    t_lo = -8.0 if np.isfinite(Lw) else 1.0 + 1e-3
    boot = bootstrap_tau(n_r, S_r, lambda t: _trunc_mean_u(t - 1.0, Lw), n_boot=n_boot, seed=seed, t_lo=t_lo)
    fit["err"] = float(boot.std(ddof=1)) if boot.size > 1 else float("nan")
    fit["n_boot"] = int(boot.size)
    fit["method"] = "continuous MLE (Clauset-Shalizi-Newman), truncated"
    return fit
