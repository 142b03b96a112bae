"""Is p(s) one power law on its window?  Nested likelihood-ratio tests of the shape, and
the local slope.

Four discrete exponential-family models on a window s = a .. b (normalised by the exact
sum over its integers, fitted by :func:`.compare.fit_expfam`):

* ``power_law``      ``ln P = -tau ln s``
* ``cutoff``         ``ln P = -tau ln s - s/s*``, 1/s* >= 0 (the truncated power law)
* ``curved``         ``ln P = -tau ln s - c ln^2 s``, c of either sign: the quadratic term
  of ln p against ln s, so a local slope ``tau(s) = -d ln P/d ln s = tau + 2 c ln s`` that
  rises (c > 0, bending down like a log-normal) or falls (c < 0, bending up like a
  mixture with the steeper part at small s, or a hump of large fragments) across the window
* ``curved_cutoff``  both terms (is there curvature left once the cut-off is fitted?)

Each pair is nested, so Wilks' theorem gives ``p = P(chi2_1 > 2 (lnL_big - lnL_small))``
(Vuong 1989, nested case; Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009), section
5 and appendix C).  A test whose larger model has collapsed onto the smaller one (the
extra parameter at its bound, or a gain below :data:`.compare.COLLAPSE_TOL` per fragment)
gives p = 1.  A departure counts when ``p < P_SHAPE`` (about 3 sigma).  The tests treat
fragments as independent, as CSN's goodness of fit does.

The local slope (``fraglab plot --kind slope``): the discrete MLE of tau on sliding
windows half a decade wide, with a bootstrap band over realisations (16-84 %).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import chi2

from .compare import COLLAPSE_TOL, DiscreteWindow
from .tau import _DiscreteSupport, _per_realisation_sums, _solve_discrete, bootstrap_tau, lower_bound_candidates

#: A shape departure counts below this p (two-sided 3 sigma).
P_SHAPE = 0.003
#: model name -> (statistics, components constrained >= 0); theta[0] is tau in every model.
MODELS = {
    "power_law": (("ln",), ()),
    "cutoff": (("ln", "s"), ("s",)),
    "curved": (("ln", "ln2"), ()),
    "curved_cutoff": (("ln", "s", "ln2"), ("s",)),
}


def fit_model(w: DiscreteWindow, name: str) -> dict:
    """Maximum-likelihood fit of model ``name`` (:data:`MODELS`) on window ``w``, with its
    total log-likelihood ``loglik``."""
    stats, nonneg = MODELS[name]
    f = w.expfam(stats, nonneg)
    f["stats"] = stats
    f["loglik"] = w.loglik(f["ll"])
    return f


def nested_test(w: DiscreteWindow, small: dict, big: dict) -> dict:
    """Wilks' likelihood-ratio test of ``small`` inside ``big`` (fits on the same window):
    ``R = lnL_big - lnL_small >= 0``, ``p = chi2_1.sf(2 R)``; p = 1 when ``big`` collapsed
    onto ``small`` (its extra parameter at the bound, or R at rounding level)."""
    R = max(big["loglik"] - small["loglik"], 0.0)
    extra = [k for k, name in enumerate(big["stats"]) if name not in small["stats"]]
    collapsed = bool(all(big["at_bound"][k] for k in extra) or R <= COLLAPSE_TOL * max(w.n, 1))
    p = 1.0 if collapsed else float(chi2.sf(2.0 * R, 1))
    return {"R": float(R), "p": p, "collapsed": collapsed, "significant": bool(p < P_SHAPE)}


def local_slope_of(fit: dict, s) -> np.ndarray:
    """The model's local slope ``-d ln P / d ln s`` at sizes ``s``: tau + s/s* + 2 c ln s."""
    s = np.asarray(s, dtype=np.float64)
    out = np.full(s.shape, float(fit["theta"][0]))
    for k, name in enumerate(fit["stats"]):
        if name == "s":
            out += fit["theta"][k] * s
        elif name == "ln2":
            out += 2.0 * fit["theta"][k] * np.log(s)
    return out


def shape_tests(s, a: int, b: int, h: np.ndarray | None = None) -> dict:
    """The shape of p(s) on [a, b] (module docstring): ``curvature`` (power law inside
    ``curved``; c, its Fisher error, the change of local slope across the window
    ``2 c ln(b/a)`` and its direction), ``cutoff`` (power law inside the truncated power
    law; tau, s*), ``beyond_cutoff`` (truncated power law inside ``curved_cutoff``) and
    ``one_power_law`` (neither curvature nor cut-off significant)."""
    w = DiscreteWindow(s, a, b, h)
    fits = {name: fit_model(w, name) for name in MODELS}
    pl = fits["power_law"]
    cur = nested_test(w, pl, fits["curved"])
    c, c_err = float(fits["curved"]["theta"][1]), float(fits["curved"]["err"][1])
    L = float(np.log(b / a))
    cur.update(
        {
            "c": c,
            "c_err": c_err,
            "slope_change": 2 * c * L,
            "slope_change_err": 2 * c_err * L,
            "direction": "downward" if c > 0 else "upward",
            "local_slope": [float(v) for v in local_slope_of(fits["curved"], [a, b])],
        }
    )
    cut = nested_test(w, pl, fits["cutoff"])
    inv = float(fits["cutoff"]["theta"][1])
    cut.update(
        {
            "tau": float(fits["cutoff"]["theta"][0]),
            "tau_err": float(fits["cutoff"]["err"][0]),
            "s_star": float(1.0 / inv) if inv > 0 else float("inf"),
            "s_star_err": float(fits["cutoff"]["err"][1] / inv**2) if inv > 0 else float("nan"),
        }
    )
    beyond = nested_test(w, fits["cutoff"], fits["curved_cutoff"])
    return {
        "window": [int(a), int(b)],
        "n": w.n,
        "tau": float(pl["theta"][0]),
        "curvature": cur,
        "cutoff": cut,
        "beyond_cutoff": beyond,
        "one_power_law": not (cur["significant"] or cut["significant"]),
        "method": "nested likelihood ratios (Wilks, chi2_1) of power law, cut-off and quadratic ln p(ln s)",
        "p_level": P_SHAPE,
    }


def ks_distance(w: DiscreteWindow, ll: np.ndarray) -> float:
    """KS distance between the window's empirical CDF and the model ln P = ``ll``."""
    emp = np.cumsum(w.h) / max(w.n, 1)
    return float(np.max(np.abs(emp - np.cumsum(np.exp(ll)))))


def select_lower_bound_model(
    s, s_hi: int, name: str, *, s_min: int = 2, n_min: int = 50, min_decades: float = 1.0
) -> dict | None:
    """CSN's choice of the lower bound for model ``name``: the candidate s_lo (as
    :func:`.tau.lower_bound_candidates`) minimising the KS distance of that model's fit on
    [s_lo, s_hi], with at least ``n_min`` fragments and a decade."""
    s = np.asarray(s).astype(np.int64)
    best: dict[str, Any] | None = None
    for a in lower_bound_candidates(s_min, int(np.floor(s_hi / 10**min_decades))):
        w = DiscreteWindow(s, int(a), s_hi)
        if w.n < max(n_min, 2):
            break
        f = fit_model(w, name)
        D = ks_distance(w, f["ll"])
        if best is None or D < best["ks"]:
            best = {"s_lo": int(a), "s_hi": int(s_hi), "ks": D, "n": w.n, "fit": f}
    return best


def realisation_histograms(sizes, offsets, a: int, b: int) -> np.ndarray:
    """(R, b - a + 1) counts of each realisation's fragments of every size in [a, b]."""
    sizes = np.asarray(sizes).astype(np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    R, K = offsets.size - 1, b - a + 1
    rid = np.repeat(np.arange(R), np.diff(offsets))
    sel = (sizes >= a) & (sizes <= b)
    return np.bincount(rid[sel] * K + (sizes[sel] - a), minlength=R * K).reshape(R, K).astype(np.float64)


def bootstrap_model(sizes, offsets, a: int, b: int, name: str, *, n_boot: int = 200, seed: int = 0) -> np.ndarray:
    """theta of model ``name`` on the fixed window [a, b] for ``n_boot`` resamples of the
    realisations (drawn with replacement): (n_boot, d), rows of failed fits dropped."""
    hr = realisation_histograms(sizes, offsets, a, b)
    R = hr.shape[0]
    if R < 2 or n_boot <= 0:
        return np.zeros((0, len(MODELS[name][0])))
    rng = np.random.default_rng(seed)
    out = []
    for idx in rng.integers(0, R, size=(n_boot, R)):
        h = hr[idx].sum(axis=0)
        if np.count_nonzero(h) > len(MODELS[name][0]):
            f = fit_model(DiscreteWindow(None, a, b, h), name)
            if f["ok"]:
                out.append(f["theta"])
    return np.asarray(out).reshape(-1, len(MODELS[name][0]))


def local_slope(
    sizes,
    offsets,
    s_from: int,
    s_to: int,
    *,
    width_decades: float = 0.5,
    per_decade: int = 5,
    n_boot: int = 200,
    seed: int = 0,
    n_min: int = 20,
) -> list[dict]:
    """The local exponent tau(s) = -d ln p / d ln s: the discrete MLE (CSN eq. 3.5) on
    sliding windows [c 10^(-w/2), c 10^(w/2)] (``width_decades`` w) centred at
    ``per_decade`` points per decade between ``s_from`` and ``s_to``, each with the 16-84 %
    band of a bootstrap over realisations (:func:`.tau.bootstrap_tau`).  Windows with fewer
    than ``n_min`` fragments or two sizes are left out."""
    sizes = np.asarray(sizes).astype(np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    half = 10 ** (width_decades / 2)
    lo_c, hi_c = np.log10(s_from * half), np.log10(s_to / half)
    if hi_c < lo_c:
        return []
    out = []
    for c in 10 ** np.linspace(lo_c, hi_c, max(int(round((hi_c - lo_c) * per_decade)) + 1, 1)):
        a, b = int(np.ceil(c / half - 1e-9)), int(np.floor(c * half + 1e-9))
        sel = sizes[(sizes >= a) & (sizes <= b)]
        if b <= a or sel.size < n_min or np.unique(sel).size < 2:
            continue
        sup = _DiscreteSupport(a, b)
        tau = _solve_discrete(sup, float(np.log(sel).mean()))
        if not np.isfinite(tau):
            continue
        n_r, S_r = _per_realisation_sums(sizes, offsets, a, b, 1.0)
        boot = bootstrap_tau(n_r, S_r, sup.mean_ln_many, n_boot=n_boot, seed=seed)
        band = np.percentile(boot, [16, 84]) if boot.size > 1 else (np.nan, np.nan)
        out.append(
            {
                "s": float(np.sqrt(a * b)),
                "s_lo": a,
                "s_hi": b,
                "n": int(sel.size),
                "tau": float(tau),
                "band": [float(band[0]), float(band[1])],
            }
        )
    return out


def extrapolated_count(s, fit_lo: int, fit_hi: int, lo: int, hi: int) -> dict | None:
    """The fragments with s in [lo, hi] (outside the fit window) against the power law
    fitted on [fit_lo, fit_hi] and extrapolated there:
    ``n_exp = n_fit sum_{lo}^{hi} s^-tau / sum_{fit_lo}^{fit_hi} s^-tau``.  Its error carries
    the fit's own uncertainty by the delta method, ``Var n_exp = n_exp^2 (1/n_fit +
    (d ln n_exp/d tau)^2 sigma_tau^2)`` with ``d ln n_exp/d tau = E_fit[ln s] - E_[lo,hi][ln s]``
    and the Fisher error sigma_tau = 1/sqrt(n_fit Var_tau[ln s]) (CSN eq. 3.6), and
    ``z = (n_obs - n_exp) / sqrt(n_exp + Var n_exp)`` adds the Poisson noise of n_obs."""
    s = np.asarray(s).astype(np.int64)
    n_fit = int(np.sum((s >= fit_lo) & (s <= fit_hi)))
    if n_fit < 2:
        return None
    sup = _DiscreteSupport(fit_lo, fit_hi)
    tau = _solve_discrete(sup, float(np.log(s[(s >= fit_lo) & (s <= fit_hi)]).mean()))
    if not np.isfinite(tau):
        return None
    m_fit, v_fit = sup.moments(tau)
    out_sup = _DiscreteSupport(lo, hi)
    m_out = out_sup.moments(tau)[0]
    k_fit, k_out = sup.s, out_sup.s
    ln_ratio = np.log(np.sum(k_out**-tau)) - np.log(np.sum(k_fit**-tau))
    n_exp = n_fit * float(np.exp(ln_ratio))
    var_tau = 1.0 / (n_fit * v_fit) if v_fit > 0 else float("inf")
    var_exp = n_exp**2 * (1.0 / n_fit + (m_fit - m_out) ** 2 * var_tau)
    n_obs = int(np.sum((s >= lo) & (s <= hi)))
    z = (n_obs - n_exp) / np.sqrt(n_exp + var_exp) if n_exp > 0 else float("nan")
    return {
        "n_obs": n_obs,
        "n_exp": float(n_exp),
        "n_exp_err": float(np.sqrt(var_exp)),
        "z": float(z),
        "excess": float(n_obs / n_exp) if n_exp > 0 else float("nan"),
        "tau_fit": float(tau),
        "fit_window": [int(fit_lo), int(fit_hi)],
        "range": [int(lo), int(hi)],
    }
