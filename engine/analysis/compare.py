"""Model comparison: the power law against alternatives by Vuong's likelihood-ratio test.

Discrete distributions on the fit window s = a .. b (the same window as the power law,
normalised by the exact sum over the integers of the window, as ``powerlaw``'s
``discrete_normalization='sum'``):

* power law         ``P(s) ~ s^-tau``
* log-normal        ``P(s) ~ s^-1 exp(-(ln s - mu)^2 / (2 sigma^2))``, fitted as
  ``s^(c1 - 1) exp(-c2 ln^2 s)`` with ``c2 = 1/(2 sigma^2) >= 0``, ``c1 = mu/sigma^2``
  (an exponential family in (ln s, ln^2 s): concave log-likelihood, unique maximum; the
  power law is the limit c2 -> 0)
* stretched exp.    ``P(s) ~ s^(beta-1) exp(-lam s^beta)``, lam >= 0, beta in [0.02, 3]
  (powerlaw's ``(Lambda s)^beta`` has ``lam = Lambda^beta``)
* exponential       ``P(s) ~ exp(-lam s)``, lam >= 0
* truncated power law (power law with an exponential cut-off) ``P(s) ~ s^-tau exp(-s/s*)``,
  1/s* >= 0: an exponential family in (ln s, s), fitted by Newton's method on the concave
  log-likelihood, with Fisher errors (inverse of n Cov[(ln s, s)]).  It contains the
  power law (1/s* = 0), so this comparison is the nested one: ``p = P(chi2_1 > 2|R|)``,
  as ``powerlaw`` does for 'truncated_power_law'; when 1/s* sits at 0 the power law is
  not improved on (R = 0, p = 1).

Vuong (1989), as in Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009), section 5.1 and
the ``powerlaw`` package (Alstott et al., PLoS ONE 9, e85777, 2014):
``R = sum_i [ln P_pl(s_i) - ln P_alt(s_i)]`` over the n fragments in the window,
``sigma^2 = mean_i (d_i - mean d)^2``, ``p = erfc(|R| / sqrt(2 n sigma^2))``.  R > 0
favours the power law, R < 0 the alternative; the sign means something only when p is
small (p < 0.1).  The non-nested form is used for all three alternatives, as ``powerlaw``
does for them (none of their names contains "power_law").  The normalised ratio
``R / sqrt(n sigma^2)`` is reported too.

All likelihoods are computed on the histogram of s, so the cost is O(b - a) per
evaluation, independent of the number of fragments.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, minimize, minimize_scalar
from scipy.special import erfc

ALTERNATIVES = ("lognormal", "stretched_exponential", "exponential", "truncated_power_law")
NESTED = ("truncated_power_law",)


def _logZ(lw: np.ndarray) -> float:
    m = lw.max()
    return float(m + np.log(np.exp(lw - m).sum()))


def _expfam_fit_1d(T: np.ndarray, base: np.ndarray, tbar: float, lo: float = 0.0) -> float:
    """theta >= lo maximising sum_i [base(s_i) - theta T(s_i)] - n ln Z: solves E_theta[T] = tbar
    (E decreases in theta); returns lo when the unconstrained optimum lies below it."""
    def mean_T(th):
        lw = base - th * T
        w = np.exp(lw - lw.max())
        return float((w * T).sum() / w.sum())
    if mean_T(lo) <= tbar:
        return lo
    hi = max(1.0, abs(lo))
    while mean_T(hi) > tbar:
        hi *= 4.0
        if hi > 1e12:
            return hi
    return brentq(lambda th: mean_T(th) - tbar, lo, hi, xtol=1e-14, rtol=1e-12)


class DiscreteWindow:
    """Histogram of the fragment sizes in [a, b] and the fits of every model on it."""

    def __init__(self, s, a: int, b: int):
        s = np.asarray(s).astype(np.int64)
        self.a, self.b = int(a), int(b)
        sel = s[(s >= self.a) & (s <= self.b)]
        self.x = np.arange(self.a, self.b + 1, dtype=np.float64)
        self.h = np.bincount(sel - self.a, minlength=self.x.size).astype(np.float64)
        self.n = int(self.h.sum())
        self.ln = np.log(self.x)

    def _ll(self, lw: np.ndarray) -> np.ndarray:
        """ln P(s) on the support from unnormalised log weights."""
        return lw - _logZ(lw)

    def _mean(self, v):
        return float((self.h * v).sum() / self.n)

    # -- fits: each returns (params dict, ln P on the support)
    def power_law(self, tau: float | None = None):
        if tau is None:
            tau = _expfam_fit_1d(self.ln, np.zeros_like(self.ln), self._mean(self.ln), lo=-50.0)
        return {"tau": float(tau)}, self._ll(-tau * self.ln)

    def exponential(self):
        lam = _expfam_fit_1d(self.x, np.zeros_like(self.x), self._mean(self.x), lo=0.0)
        return {"lambda": float(lam)}, self._ll(-lam * self.x)

    def lognormal(self):
        ln, ln2 = self.ln, self.ln ** 2
        t1, t2 = self._mean(ln), self._mean(ln2)

        def nll(c):
            lw = (c[0] - 1.0) * ln - c[1] * ln2
            m = lw.max()
            w = np.exp(lw - m)
            Z = w.sum()
            e1, e2 = (w * ln).sum() / Z, (w * ln2).sum() / Z
            val = -((c[0] - 1.0) * t1 - c[1] * t2 - (m + np.log(Z)))
            return val, np.array([-(t1 - e1), (t2 - e2)])

        best = None
        for c0 in ((-1.0, 0.0), (t1, 0.5)):          # the problem is convex: the starts only guard round-off
            r = minimize(nll, np.array(c0, float), jac=True, method="L-BFGS-B",
                         bounds=[(None, None), (0.0, None)], options={"maxiter": 500, "gtol": 1e-10, "ftol": 1e-15})
            if best is None or r.fun < best.fun:
                best = r
        c1, c2 = float(best.x[0]), float(best.x[1])
        sigma = float(np.sqrt(0.5 / c2)) if c2 > 0 else float("inf")
        mu = float(c1 / (2.0 * c2)) if c2 > 0 else (float("-inf") if c1 < 0 else float("inf"))
        return ({"mu": mu, "sigma": sigma, "c1": c1, "c2": c2},
                self._ll((c1 - 1.0) * ln - c2 * ln2))

    def truncated_power_law(self):
        """tau and the cut-off s* of P(s) ~ s^-tau exp(-s/s*) on the window, with Fisher errors."""
        T = np.stack([self.ln, self.x])                       # sufficient statistics
        tbar = (self.h * T).sum(axis=1) / self.n
        th = np.array([self.power_law()[0]["tau"], 0.0])      # (tau, 1/s*), start at the power law

        def moments(th):
            lw = -th @ T
            w = np.exp(lw - lw.max())
            w /= w.sum()
            m = T @ w
            cov = (T * w) @ T.T - np.outer(m, m)
            return m, cov

        for _ in range(100):
            m, cov = moments(th)
            g = m - tbar                                       # gradient of the mean log-likelihood
            try:
                step = np.linalg.solve(cov, g)
            except np.linalg.LinAlgError:
                break
            new = th + step
            if new[1] < 0:                                     # constrained 1/s* >= 0: power law
                new = np.array([_expfam_fit_1d(self.ln, np.zeros_like(self.ln), tbar[0], lo=-50.0), 0.0])
            th = new
            if np.max(np.abs(step)) < 1e-12 * (1 + np.max(np.abs(th))):
                break
        m, cov = moments(th)
        at_bound = bool(th[1] <= 0)
        try:
            ferr = np.sqrt(np.diag(np.linalg.inv(self.n * cov)))
        except np.linalg.LinAlgError:
            ferr = np.full(2, np.nan)
        inv = float(th[1])
        out = {"tau": float(th[0]), "tau_err": float(ferr[0]), "inv_s_star": inv, "inv_s_star_err": float(ferr[1]),
               "s_star": float(1.0 / inv) if inv > 0 else float("inf"),
               "s_star_err": float(ferr[1] / inv ** 2) if inv > 0 else float("nan"), "at_power_law": at_bound}
        return out, self._ll(-th @ T)

    def stretched_exponential(self, beta_range=(0.02, 3.0)):
        def profile(beta):
            T = self.x ** beta
            base = (beta - 1.0) * self.ln
            lam = _expfam_fit_1d(T, base, self._mean(T), lo=0.0)
            ll = self._ll(base - lam * T)
            return -float((self.h * ll).sum()), lam, ll

        grid = np.geomspace(beta_range[0], beta_range[1], 25)
        vals = [profile(b)[0] for b in grid]
        k = int(np.argmin(vals))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        r = minimize_scalar(lambda b: profile(b)[0], bounds=(lo, hi), method="bounded", options={"xatol": 1e-8})
        beta = float(r.x) if r.fun <= vals[k] else float(grid[k])
        _, lam, ll = profile(beta)
        return {"beta": beta, "lambda": float(lam)}, ll


def vuong(h: np.ndarray, ll1: np.ndarray, ll2: np.ndarray, nested: bool = False) -> dict:
    """Vuong's test from per-value log-likelihoods on a histogram (weights h): non-nested
    ``p = erfc(|R| / sqrt(2 n sigma^2))``, nested ``p = P(chi2_1 > 2|R|)`` (Wilks)."""
    n = float(h.sum())
    d = ll1 - ll2
    R = float((h * d).sum())
    dbar = R / n if n else 0.0
    var = float((h * (d - dbar) ** 2).sum() / n) if n else 0.0
    if n == 0 or var <= 0:
        return {"R": R, "p": 1.0, "R_normalised": 0.0}
    if nested:
        from scipy.stats import chi2
        p = float(chi2.sf(2.0 * abs(R), 1))
    else:
        p = float(erfc(abs(R) / np.sqrt(2.0 * n * var)))
    return {"R": R, "p": p, "R_normalised": float(R / np.sqrt(n * var))}


def compare_discrete(s, s_lo: int, s_hi: int, *, tau: float | None = None, alternatives=ALTERNATIVES,
                     p_level: float = 0.1) -> dict | None:
    """The power law on [s_lo, s_hi] (exponent ``tau``, default its MLE) against each
    alternative fitted by maximum likelihood on the same window (module docstring).

    Per alternative: its parameters, ``R``, ``p``, ``R_normalised`` and ``verdict``:
    "power law" (R > 0, p < p_level), the alternative's name (R < 0, p < p_level) or
    "inconclusive"."""
    from .gof import K_MAX
    if s_hi - s_lo + 1 > K_MAX:          # too wide for the exact sums (samples of > ~2 10^5 particles)
        return None
    w = DiscreteWindow(s, s_lo, s_hi)
    if w.n < 2:
        return None
    par_pl, ll_pl = w.power_law(tau)
    out = {"window": [w.a, w.b], "n": w.n, "power_law": par_pl,
           "method": "Vuong likelihood ratio, discrete models normalised on the window (numpy/scipy)"}
    for name in alternatives:
        par, ll = getattr(w, name)()
        v = vuong(w.h, ll_pl, ll, nested=name in NESTED)
        v["nested"] = name in NESTED
        v["verdict"] = ("inconclusive" if v["p"] >= p_level else ("power law" if v["R"] > 0 else name))
        out[name] = {**par, **v}
    return out
