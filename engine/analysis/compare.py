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
``R / sqrt(n sigma^2)`` is reported too.  When an alternative's fit has collapsed onto the
power law (a parameter at its power-law bound, or |R| and sigma at rounding level,
:data:`COLLAPSE_TOL`) the outcome is "indistinguishable", never a sign read from noise.

Every exponential-family model (power law, log-normal, truncated power law and the
curvature models of :mod:`.shape`) is fitted by one routine, :func:`fit_expfam`.

All likelihoods are computed on the histogram of s, so the cost is O(b - a) per
evaluation, independent of the number of fragments.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, minimize_scalar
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


#: Sufficient statistics of the exponential-family models on the window.
STATISTICS = {"ln": lambda w: w.ln, "ln2": lambda w: w.ln**2, "s": lambda w: w.x}


def fit_expfam(T: np.ndarray, h: np.ndarray, nonneg=None, tol: float = 1e-12, max_iter: int = 200) -> dict:
    """Maximum likelihood in the discrete exponential family ``P(s) ~ exp(-theta . T(s))`` on
    the window's support (``T``: (d, K) statistics, ``h``: (K,) histogram).

    The mean negative log-likelihood ``theta . tbar + ln Z(theta)`` is convex, with gradient
    ``tbar - E_theta[T]`` and Hessian ``Cov_theta[T]``: damped Newton (step halving) from
    the uniform distribution.  Components flagged in ``nonneg`` are constrained >= 0 (active
    set: when the free optimum has one below 0 it is fixed at 0 and the rest refitted).
    Returns ``theta``, ``ll`` (ln P on the support), ``err`` (Fisher: diagonal of
    (n Cov)^-1 over the free components, 0 at a bound), ``at_bound`` (per component) and
    ``ok``."""
    T = np.atleast_2d(np.asarray(T, dtype=np.float64))
    d = T.shape[0]
    n = float(h.sum())
    nonneg = np.zeros(d, bool) if nonneg is None else np.asarray(nonneg, bool)
    tbar = T @ h / n

    def nll(th):
        lw = -(th @ T)
        return float(th @ tbar + _logZ(lw))

    def solve(free):
        th = np.zeros(d)
        f = nll(th)
        for _ in range(max_iter):
            lw = -(th @ T)
            P = np.exp(lw - _logZ(lw))
            m = T @ P
            g = (tbar - m)[free]
            C = ((T * P) @ T.T - np.outer(m, m))[np.ix_(free, free)]
            try:
                step = -np.linalg.solve(C, g)
            except np.linalg.LinAlgError:
                return th, False
            t, full = 1.0, np.zeros(d)
            while True:
                full[free] = t * step
                f_new = nll(th + full)
                if f_new <= f + 1e-4 * t * float(g @ step) or t < 1e-10:
                    break
                t *= 0.5
            th, f = th + full, f_new
            if np.max(np.abs(g)) <= tol * (1.0 + np.max(np.abs(tbar))) or np.max(np.abs(full)) <= tol * (
                1 + np.max(np.abs(th))
            ):
                return th, True
        return th, True

    free = np.ones(d, bool)
    th, ok = solve(free)
    if np.any(nonneg & (th < 0)):
        free = ~nonneg | (th > 0)
        th, ok = solve(free)
    lw = -(th @ T)
    ll = lw - _logZ(lw)
    P = np.exp(ll)
    m = T @ P
    C = ((T * P) @ T.T - np.outer(m, m))[np.ix_(free, free)]
    err = np.zeros(d)
    try:
        err[free] = np.sqrt(np.diag(np.linalg.inv(n * C)))
    except np.linalg.LinAlgError:
        err[free] = np.nan
    return {"theta": th, "ll": ll, "err": err, "at_bound": ~free, "ok": bool(ok)}


class DiscreteWindow:
    """Histogram of the fragment sizes in [a, b] and the fits of every model on it."""

    def __init__(self, s, a: int, b: int, h: np.ndarray | None = None):
        self.a, self.b = int(a), int(b)
        self.x = np.arange(self.a, self.b + 1, dtype=np.float64)
        if h is None:
            s = np.asarray(s).astype(np.int64)
            sel = s[(s >= self.a) & (s <= self.b)]
            h = np.bincount(sel - self.a, minlength=self.x.size)
        self.h = np.asarray(h, dtype=np.float64)
        self.n = int(self.h.sum())
        self.ln = np.log(self.x)

    def _ll(self, lw: np.ndarray) -> np.ndarray:
        """ln P(s) on the support from unnormalised log weights."""
        return lw - _logZ(lw)

    def _mean(self, v):
        return float((self.h * v).sum() / self.n)

    def expfam(self, stats, nonneg=()):
        """:func:`fit_expfam` of ``P(s) ~ exp(-sum_k theta_k T_k(s))`` with ``T_k`` named in
        ``stats`` (keys of :data:`STATISTICS`), the components named in ``nonneg`` >= 0."""
        T = np.stack([STATISTICS[k](self) for k in stats])
        return fit_expfam(T, self.h, [k in nonneg for k in stats])

    def loglik(self, ll: np.ndarray) -> float:
        """Total log-likelihood of the window's data under ln P = ``ll`` on the support."""
        return float((self.h * ll).sum())

    # -- fits: each returns (params dict, ln P on the support)
    def power_law(self, tau: float | None = None):
        if tau is None:
            tau = _expfam_fit_1d(self.ln, np.zeros_like(self.ln), self._mean(self.ln), lo=-50.0)
        return {"tau": float(tau)}, self._ll(-tau * self.ln)

    def exponential(self):
        lam = _expfam_fit_1d(self.x, np.zeros_like(self.x), self._mean(self.x), lo=0.0)
        return {"lambda": float(lam)}, self._ll(-lam * self.x)

    def lognormal(self):
        """``s^(c1-1) exp(-c2 ln^2 s)``, c2 >= 0 (theta = (1 - c1, c2) on (ln s, ln^2 s))."""
        f = self.expfam(("ln", "ln2"), nonneg=("ln2",))
        c1, c2 = 1.0 - float(f["theta"][0]), float(f["theta"][1])
        sigma = float(np.sqrt(0.5 / c2)) if c2 > 0 else float("inf")
        mu = float(c1 / (2.0 * c2)) if c2 > 0 else (float("-inf") if c1 < 0 else float("inf"))
        return {"mu": mu, "sigma": sigma, "c1": c1, "c2": c2, "at_power_law": bool(f["at_bound"][1])}, f["ll"]

    def truncated_power_law(self):
        """tau and the cut-off s* of P(s) ~ s^-tau exp(-s/s*) on the window, 1/s* >= 0, with
        Fisher errors (inverse of n Cov[(ln s, s)])."""
        f = self.expfam(("ln", "s"), nonneg=("s",))
        (tau, inv), (tau_err, inv_err) = f["theta"], f["err"]
        inv = float(inv)
        at_bound = bool(f["at_bound"][1])
        out = {
            "tau": float(tau),
            "tau_err": float(tau_err),
            "inv_s_star": inv,
            "inv_s_star_err": float(inv_err) if not at_bound else float("nan"),
            "s_star": float(1.0 / inv) if inv > 0 else float("inf"),
            "s_star_err": float(inv_err / inv**2) if inv > 0 else float("nan"),
            "at_power_law": at_bound,
        }
        return out, f["ll"]

    def stretched_exponential(self, beta_range=(0.02, 3.0)):
        def profile(beta):
            T = self.x**beta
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


#: Below this per-fragment size the log-likelihood differences are rounding noise: the
#: alternative has collapsed onto the power law (``|R| <= COLLAPSE_TOL n`` and the standard
#: deviation of the pointwise differences ``<= COLLAPSE_TOL``; ln P is O(10), float64 rounds
#: it at ~1e-15).
COLLAPSE_TOL = 1e-8


def vuong(h: np.ndarray, ll1: np.ndarray, ll2: np.ndarray, nested: bool = False) -> dict:
    """Vuong's test from per-value log-likelihoods on a histogram (weights h): non-nested
    ``p = erfc(|R| / sqrt(2 n sigma^2))``, nested ``p = P(chi2_1 > 2|R|)`` (Wilks).
    ``collapsed``: R and sigma are rounding noise (:data:`COLLAPSE_TOL`); then p = 1."""
    n = float(h.sum())
    d = ll1 - ll2
    R = float((h * d).sum())
    dbar = R / n if n else 0.0
    var = float((h * (d - dbar) ** 2).sum() / n) if n else 0.0
    collapsed = bool(n == 0 or (abs(R) <= COLLAPSE_TOL * n and np.sqrt(var) <= COLLAPSE_TOL))
    if collapsed or var <= 0:
        return {"R": R, "p": 1.0, "R_normalised": 0.0, "collapsed": collapsed}
    if nested:
        from scipy.stats import chi2

        p = float(chi2.sf(2.0 * abs(R), 1))
    else:
        p = float(erfc(abs(R) / np.sqrt(2.0 * n * var)))
    return {"R": R, "p": p, "R_normalised": float(R / np.sqrt(n * var)), "collapsed": collapsed}


def compare_discrete(
    s, s_lo: int, s_hi: int, *, tau: float | None = None, alternatives=ALTERNATIVES, p_level: float = 0.1
) -> dict | None:
    """The power law on [s_lo, s_hi] (exponent ``tau``, default its MLE) against each
    alternative fitted by maximum likelihood on the same window (module docstring).

    Per alternative: its parameters, ``R``, ``p``, ``R_normalised`` and ``verdict``:
    "indistinguishable" when the alternative's fit has collapsed onto the power law (a
    parameter at the power-law bound, ``at_power_law``, or R and its variance rounding
    noise, ``collapsed``), else "power law" (R > 0, p < p_level), the alternative's name
    (R < 0, p < p_level) or "inconclusive"."""
    from .gof import K_MAX

    if s_hi - s_lo + 1 > K_MAX:  # too wide for the exact sums (samples of > ~2 10^5 particles)
        return None
    w = DiscreteWindow(s, s_lo, s_hi)
    if w.n < 2:
        return None
    par_pl, ll_pl = w.power_law(tau)
    out = {
        "window": [w.a, w.b],
        "n": w.n,
        "power_law": par_pl,
        "method": "Vuong likelihood ratio, discrete models normalised on the window (numpy/scipy)",
    }
    for name in alternatives:
        par, ll = getattr(w, name)()
        v = vuong(w.h, ll_pl, ll, nested=name in NESTED)
        v["nested"] = name in NESTED
        if par.get("at_power_law") or v["collapsed"]:
            v["verdict"] = "indistinguishable"
        else:
            v["verdict"] = "inconclusive" if v["p"] >= p_level else ("power law" if v["R"] > 0 else name)
        out[name] = {**par, **v}
    return out
