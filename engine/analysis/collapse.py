"""Data collapse (docs/model.md 10.3 and 10.7) with a quality measure that needs no guessed
scaling function.

Cost of a set of curves (x_j, y_j): every curve's ln y is interpolated linearly (in
x, or in ln x with ``log_x``) on a common grid of ``n_grid`` points spanning the union
of the curves' x ranges; at each grid point covered by at least two curves the
variance over curves of ln y is taken; the cost is the mean of these variances over
the covered points (a simplified Bhattacharjee-Seno / Houdayer-Hartmann measure).
Points with y <= 0 are dropped (ln y undefined).  If fewer than ``min_overlap`` of the
grid points are covered by two curves the cost is infinite.

Fits: a grid search, then Nelder-Mead refinement from the best grid point.
Uncertainty: the spread of the minima under a bootstrap over realisations when the
caller provides resampled curves, and the half-width where the cost rises by
``rise`` (10 %) above its minimum (profile in each parameter).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar


def _prepare(curves, log_x):
    prepared = []
    for x, y in curves:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ok = np.isfinite(x) & np.isfinite(y) & (y > 0)
        if log_x:
            ok &= x > 0
        if ok.sum() < 2:
            prepared.append(None)
            continue
        x, y = x[ok], y[ok]
        if log_x:
            x = np.log(x)
        o = np.argsort(x)
        prepared.append((x[o], np.log(y[o])))
    return prepared


def _grid_values(prepared, n_grid):
    """(vals, mask) of shape (n_curves, n_grid): interpolated ln y and coverage."""
    live = [p for p in prepared if p is not None]
    if len(live) < 2:
        return None, None
    lo = min(p[0][0] for p in live)
    hi = max(p[0][-1] for p in live)
    if not hi > lo:
        return None, None
    g = np.linspace(lo, hi, n_grid)
    vals = np.zeros((len(prepared), n_grid))
    mask = np.zeros((len(prepared), n_grid), dtype=bool)
    for j, p in enumerate(prepared):
        if p is None:
            continue
        x, ly = p
        inside = (g >= x[0]) & (g <= x[-1])
        mask[j] = inside
        vals[j] = np.interp(g, x, ly)
    return vals, mask


def collapse_cost(curves, *, log_x: bool = False, n_grid: int = 100, min_overlap: int = 10) -> float:
    """Mean over the common grid of Var_curves[ln y] (see module docstring).

    ``curves`` is a list of (x, y) array pairs (each sorted or not).
    """
    vals, mask = _grid_values(_prepare(curves, log_x), n_grid)
    if vals is None:
        return np.inf
    cover = mask.sum(axis=0)
    use = cover >= 2
    if use.sum() < min_overlap:
        return np.inf
    v, m, c = vals[:, use], mask[:, use], cover[use]
    mean = (v * m).sum(axis=0) / c
    var = (((v - mean) ** 2) * m).sum(axis=0) / c
    return float(var.mean())


#: a collapse is judged on the ranges its curves share: below this mean fraction the cost
#: minimum can come from sliding the curves apart, not together
MIN_COMMON_RANGE = 0.3


def _shared(a, b) -> float:
    """The fraction of the union of two sorted x ranges that both cover (0 if disjoint)."""
    lo, hi = max(a[0], b[0]), min(a[-1], b[-1])
    span = max(a[-1], b[-1]) - min(a[0], b[0])
    return float(max(hi - lo, 0.0) / span) if span > 0 else 1.0


def common_range(curves, *, log_x: bool = False) -> float:
    """The mean, over consecutive curves (in the order given: by v0 for a velocity
    collapse), of the fraction of their union in x (ln x with ``log_x``) that both cover:
    (min of the upper ends - max of the lower ends) / (max upper - min lower), 0 if disjoint."""
    live = [c[0] for c in _prepare(curves, log_x) if c is not None]
    if len(live) < 2:
        return 0.0
    return float(np.mean([_shared(a, b) for a, b in zip(live[:-1], live[1:])]))


def _profile_halfwidth(f, x0: float, fmin: float, rise: float, step: float, max_doublings: int = 11) -> float:
    """Half-width of the interval around x0 where f stays below (1 + rise) fmin: the step
    doubles until f exceeds the level, then bisection (mean of the two sides)."""
    target = fmin * (1.0 + rise) if fmin > 0 else fmin + rise * 1e-12
    ends = []
    for sgn in (-1.0, 1.0):
        a, d = x0, step
        for _ in range(max_doublings):
            if f(x0 + sgn * d) > target:
                break
            a, d = x0 + sgn * d, 2 * d
        else:
            ends.append(np.nan)
            continue
        lo, hi = a, x0 + sgn * d  # f(lo) <= target < f(hi)
        for _ in range(25):
            m = 0.5 * (lo + hi)
            if f(m) > target:
                hi = m
            else:
                lo = m
        ends.append(abs(0.5 * (lo + hi) - x0))
    return float(np.nanmean(ends)) if np.isfinite(ends).any() else float("nan")


# ----------------------------------------------------------------------------------------
# thickness collapse <M2/M1>(v0, H) = H^beta phi(v0 / H^alpha)


def thickness_curves(Hs, v_list, y_list, alpha, beta):
    with np.errstate(over="ignore", invalid="ignore"):
        return [
            (np.asarray(v) / np.float64(H) ** alpha, np.asarray(y) / np.float64(H) ** beta)
            for H, v, y in zip(Hs, v_list, y_list)
        ]


def _beta_profile(Hs, v_list, y_list, alpha, n_grid=100, min_overlap=10):
    """For fixed alpha the cost is a quadratic in beta (ln y_j = ln Y_j - beta ln H_j shifts
    each interpolated curve by a constant): returns (beta*, cost(beta*), coefficients)."""
    with np.errstate(over="ignore", invalid="ignore"):
        scaled = [(np.asarray(v) / np.float64(H) ** alpha, y) for H, v, y in zip(Hs, v_list, y_list)]
    prepared = _prepare(scaled, False)
    vals, mask = _grid_values(prepared, n_grid)
    if vals is None:
        return np.nan, np.inf, None
    cover = mask.sum(axis=0)
    use = cover >= 2
    if use.sum() < min_overlap:
        return np.nan, np.inf, None
    a, m, c = vals[:, use], mask[:, use], cover[use]
    h = np.log(np.asarray(Hs, dtype=np.float64))[:, None] * np.ones_like(a)
    ma = (a * m).sum(0) / c
    mh = (h * m).sum(0) / c
    Vaa = (((a - ma) ** 2) * m).sum(0) / c
    Vah = (((a - ma) * (h - mh)) * m).sum(0) / c
    Vhh = (((h - mh) ** 2) * m).sum(0) / c
    A, B, C = Vaa.mean(), Vah.mean(), Vhh.mean()
    beta = B / C if C > 0 else 0.0
    return float(beta), float(A - 2 * beta * B + beta * beta * C), (A, B, C)


def fit_thickness_collapse(
    Hs,
    v_list,
    y_list,
    *,
    alpha_range=(-1.5, 1.5),
    beta_range=(-3.0, 4.0),
    n_alpha: int = 301,
    n_grid: int = 100,
    rise: float = 0.1,
    boot_curves=None,
) -> dict:
    """Fit alpha, beta of ``y = H^beta phi(v / H^alpha)`` over several thicknesses.

    ``Hs``: thicknesses; ``v_list[j], y_list[j]``: the curve of Hs[j].  For every trial
    alpha the cost is minimised over beta exactly (it is quadratic in beta); alpha is
    found by a grid search over ``alpha_range`` then bounded scalar refinement.
    ``boot_curves``: optional iterable of resampled ``y_list``s (bootstrap over
    realisations); the std of their minima gives ``alpha_err``/``beta_err``; otherwise the
    half-widths where the cost rises by ``rise`` (alpha: profile with beta re-optimised;
    beta: at the best alpha) are used.  Both are returned when available.
    """
    from scipy.optimize import minimize_scalar as _ms

    Hs = [float(h) for h in Hs]
    if len(Hs) < 2:
        raise ValueError("a thickness collapse needs at least two H")

    def fit(y_lists, centre=None):
        prof = lambda a_: _beta_profile(Hs, v_list, y_lists, a_, n_grid)[1]
        if centre is None:
            A = np.linspace(*alpha_range, n_alpha)
            cs = np.array([prof(a_) for a_ in A])
            k = int(np.argmin(cs))
            lo, hi = A[max(k - 1, 0)], A[min(k + 1, A.size - 1)]
        else:
            lo, hi = centre - 0.3, centre + 0.3
        res = _ms(prof, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7})
        a_ = float(res.x)
        b_, c_, coef = _beta_profile(Hs, v_list, y_lists, a_, n_grid)
        return a_, b_, c_, coef, prof

    a, b, cmin, coef, prof = fit(y_list)
    if not np.isfinite(cmin):
        return {
            "alpha": float("nan"),
            "beta": float("nan"),
            "cost": float("inf"),
            "alpha_err": float("nan"),
            "beta_err": float("nan"),
            "n_boot": 0,
            "err_method": "no overlap",
            "rise": rise,
        }
    A_, B_, C_ = coef
    # beta half-width at fixed alpha from the quadratic: C (db)^2 = rise * cmin
    beta_hw = float(np.sqrt(rise * cmin / C_)) if C_ > 0 else float("nan")
    out = {
        "alpha": a,
        "beta": b,
        "cost": cmin,
        "alpha_halfwidth": _profile_halfwidth(prof, a, cmin, rise, 0.005),
        "beta_halfwidth": beta_hw,
        "rise": rise,
        "beta_range_checked": bool(beta_range[0] <= b <= beta_range[1]),
    }
    boot_fits: list[tuple[float, float]] = []
    if boot_curves is not None:
        for yl in boot_curves:
            ab, bb, cb, _, _ = fit(yl, centre=a)
            if np.isfinite(cb):
                boot_fits.append((ab, bb))
    if len(boot_fits) > 1:
        boots = np.asarray(boot_fits)
        out["alpha_err"] = float(boots[:, 0].std(ddof=1))
        out["beta_err"] = float(boots[:, 1].std(ddof=1))
        out["n_boot"] = int(len(boots))
        out["err_method"] = "bootstrap over realisations"
    else:
        out["alpha_err"] = out["alpha_halfwidth"]
        out["beta_err"] = out["beta_halfwidth"]
        out["n_boot"] = 0
        out["err_method"] = f"cost rise by {int(rise * 100)} % above the minimum"
    return out


def power_law_fit(x, y, yerr=None) -> dict:
    """Least squares of ln y = c + e ln x (weights from yerr/y when given): exponent e and error;
    weighted with three or more points also ``chi2``, ``dof`` (points - 2), ``chi2_red`` and
    its chi-square p-value ``p_chi2`` (the errors taken as absolute)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if ok.sum() < 2:
        return {"exponent": float("nan"), "err": float("nan")}
    lx, ly = np.log(x[ok]), np.log(y[ok])
    w: np.ndarray | None
    if yerr is not None:
        s = np.asarray(yerr, float)[ok] / y[ok]
        w = np.where(np.isfinite(s) & (s > 0), 1.0 / np.maximum(s, 1e-12) ** 2, np.nan)
        if not np.isfinite(w).all():
            w = None
    else:
        w = None
    if ok.sum() == 2:
        e = (ly[1] - ly[0]) / (lx[1] - lx[0])
        err = float("nan")
        if w is not None:
            err = float(np.sqrt(1 / w[0] + 1 / w[1]) / abs(lx[1] - lx[0]))
        return {"exponent": float(e), "err": err, "prefactor": float(np.exp(ly[0] - e * lx[0]))}
    coef, cov = np.polyfit(lx, ly, 1, w=None if w is None else np.sqrt(w), cov="unscaled" if w is not None else True)
    out = {"exponent": float(coef[0]), "err": float(np.sqrt(cov[0, 0])), "prefactor": float(np.exp(coef[1]))}
    if w is not None:
        # the fit's quality under the given errors: chi2 of the residuals, dof = n - 2
        from scipy.stats import chi2 as _chi2

        chi2 = float(np.sum(w * (ly - np.polyval(coef, lx)) ** 2))
        dof = int(ok.sum()) - 2
        out.update({"chi2": chi2, "dof": dof, "chi2_red": chi2 / dof, "p_chi2": float(_chi2.sf(chi2, dof))})
    return out


# ----------------------------------------------------------------------------------------
# velocity collapse of (partial) distributions p(m) = v0^gamma Psi(m v0^gamma)


def velocity_curves(v0s, x_list, p_list, gamma):
    with np.errstate(over="ignore", invalid="ignore"):
        return [
            (np.asarray(x) * np.float64(v) ** gamma, np.asarray(p) * np.float64(v) ** (-gamma))
            for v, x, p in zip(v0s, x_list, p_list)
        ]


def fit_velocity_collapse(  # noqa: PLR0913 - the fit's grid and its data, each by keyword
    v0s,
    x_list,
    p_list,
    *,
    counts_list=None,
    min_count: int = 10,
    gamma_range=(-6.0, 6.0),
    n_gamma: int = 121,
    n_grid: int = 100,
    rise: float = 0.1,
    boot_lists=None,
    keep_boot: bool = False,
) -> dict:
    """Fit gamma of ``p(m) = v0^gamma Psi(m v0^gamma)`` (docs/model.md 10.7) by the collapse cost
    on a log-x grid; ``x_list[j], p_list[j]``: bin centres and density at velocity v0s[j].

    ``counts_list``: the fragment counts of the bins; bins with fewer than ``min_count``
    fragments are left out (their ln p scatters by more than 1/sqrt(min_count) and would
    dominate the variance), also in the bootstrap lists.  ``boot_lists``: resampled
    ``p_list``s (bootstrap over realisations); ``keep_boot``: also return the gamma of each
    resample (``gamma_boot``, NaN where its fit failed).  ``determined`` is False when the
    minimum lies at the end of ``gamma_range`` or consecutive rescaled curves share less
    than MIN_COMMON_RANGE of their ranges on average (:func:`common_range`).
    """
    v0s = [float(v) for v in v0s]
    if len(v0s) < 2:
        raise ValueError("a velocity collapse needs at least two v0")
    if counts_list is not None:
        keep = [np.asarray(n) >= min_count for n in counts_list]
        p_list = [np.where(k, p, 0.0) for k, p in zip(keep, p_list)]
        if boot_lists is not None:
            boot_lists = [[np.where(k, p, 0.0) for k, p in zip(keep, pl)] for pl in boot_lists]

    def fit(pl, start=None):
        f = lambda g: collapse_cost(velocity_curves(v0s, x_list, pl, g), log_x=True, n_grid=n_grid)
        if start is None:
            G = np.linspace(*gamma_range, n_gamma)
            c = np.array([f(g) for g in G])
            k = int(np.argmin(c))
            dg = G[1] - G[0]
            start = G[k]
        else:
            dg = 0.1
        res = minimize_scalar(
            f, bracket=None, bounds=(start - dg, start + dg), method="bounded", options={"xatol": 1e-6}
        )
        return float(res.x), float(res.fun), f

    g, cmin, f = fit(p_list)
    step = (gamma_range[1] - gamma_range[0]) / (n_gamma - 1)
    at_bound = bool(g <= gamma_range[0] + step or g >= gamma_range[1] - step)
    common = common_range(velocity_curves(v0s, x_list, p_list, g), log_x=True)
    out = {
        "gamma": g,
        "cost": cmin,
        "gamma_halfwidth": _profile_halfwidth(f, g, cmin, rise, 0.005),
        "rise": rise,
        "at_bound": at_bound,
        "common_range": common,
        "determined": bool(np.isfinite(cmin) and not at_bound and common >= MIN_COMMON_RANGE),
    }
    boots, all_boots = [], []
    if boot_lists is not None:
        for pl in boot_lists:
            gb, cb, _ = fit(pl, start=g)
            all_boots.append(gb if np.isfinite(cb) else float("nan"))
            if np.isfinite(cb):
                boots.append(gb)
    if keep_boot:
        out["gamma_boot"] = all_boots
    if len(boots) > 1:
        out["gamma_err"] = float(np.std(boots, ddof=1))
        out["n_boot"] = len(boots)
        out["err_method"] = "bootstrap over realisations"
    else:
        out["gamma_err"] = out["gamma_halfwidth"]
        out["n_boot"] = 0
        out["err_method"] = f"cost rise by {int(rise * 100)} % above the minimum"
    return out


def psi_model(ln_x, lnA, tau, ln_xstar, kappa):
    """ln Psi(x) = ln A - tau ln x - (x/x*)^kappa."""
    return lnA - tau * ln_x - np.exp(kappa * (ln_x - ln_xstar))


def fit_master_curve(x, psi, counts, *, p0=None, min_count: int = 10, boot=None) -> dict | None:
    """Fit Psi(x) = A x^-tau exp(-(x/x*)^kappa) to collapsed points (x, psi) by weighted
    nonlinear least squares on ln Psi (sigma_ln Psi = 1/sqrt(count)), scipy curve_fit
    (Levenberg-Marquardt in ln A, tau, ln x*, ln kappa).

    Bins with fewer than ``min_count`` fragments are left out: ln of a small Poisson count
    is biased, and keeping only the non-empty bins of the sparse tail fattens it (which
    biases kappa low).

    Parameter errors:

    * ``*_err_cov``: from the covariance ``pcov = s^2 (J^T W J)^-1`` of the weighted fit
      (``s^2 = chi2/dof``, i.e. scaled by the misfit, ``absolute_sigma=False``), carried to
      A, x*, kappa by the delta method (``err(e^u) = e^u err(u)``);
    * ``*_err_boot`` (when ``boot`` is given): the standard deviation of the parameters
      refitted, from this fit's parameters, to each resampled set ``(x_b, psi_b, counts_b)``
      of ``boot`` (a bootstrap over realisations: it carries the correlations between bins
      and, when the caller refits gamma per resample, the error of the collapse exponent);
    * ``*_err``: the bootstrap error when at least 5 resamples were fitted, else the
      covariance error (``err_method`` says which).

    Also ``chi2_red = chi2/dof`` and its p-value ``p_chi2`` (chi-square with dof = points - 4):
    a goodness of fit of the scaling form under Poisson errors.
    """
    from scipy.optimize import curve_fit
    from scipy.stats import chi2 as _chi2

    x, psi, counts = (np.asarray(a, float) for a in (x, psi, counts))
    ok = (x > 0) & (psi > 0) & (counts >= max(min_count, 1))
    if ok.sum() < 5:
        return None
    lx, ly, n = np.log(x[ok]), np.log(psi[ok]), counts[ok]
    model = lambda l, lnA, tau, lxs, lk: psi_model(l, lnA, tau, lxs, np.exp(lk))
    if p0 is None:
        lo_half = lx < np.median(lx)
        sl = np.polyfit(lx[lo_half], ly[lo_half], 1) if lo_half.sum() >= 2 else (-1.0, ly.mean())
        p0 = (float(sl[1]), float(-sl[0]), float(np.quantile(lx, 0.9)), 0.0)
    else:
        p0 = (p0[0], p0[1], p0[2], float(np.log(p0[3])))
    try:
        import warnings

        from scipy.optimize import OptimizeWarning

        with np.errstate(over="ignore", invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(model, lx, ly, p0=p0, sigma=1.0 / np.sqrt(n), absolute_sigma=False, maxfev=3000)
    except (RuntimeError, ValueError):
        return None
    if not np.all(np.isfinite(pcov)):
        return None
    perr = np.sqrt(np.diag(pcov))
    lnA, tau, lxs, lk = popt
    dof = int(ok.sum()) - 4
    with np.errstate(over="ignore", invalid="ignore"):
        chi2 = float(np.sum(n * (ly - model(lx, *popt)) ** 2))
    # a cutoff the data do not show leaves x* and kappa unconstrained (relative errors > 1)
    constrained = bool(perr[1] < 1.0 and perr[2] < 1.0 and perr[3] < 1.0)
    with np.errstate(over="ignore"):  # a runaway fit: infinite A or x*, refused just below
        vals = {"A": float(np.exp(lnA)), "tau": float(tau), "x_star": float(np.exp(lxs)), "kappa": float(np.exp(lk))}
    if not all(np.isfinite(v) for v in vals.values()):
        return None
    cov_err = {
        "A": vals["A"] * perr[0],
        "tau": perr[1],
        "x_star": vals["x_star"] * perr[2],
        "kappa": vals["kappa"] * perr[3],
    }
    out: dict[str, Any]
    out = {
        "constrained": constrained,
        "n_points": int(ok.sum()),
        "dof": dof,
        "chi2_red": chi2 / dof if dof > 0 else float("nan"),
        "p_chi2": float(_chi2.sf(chi2, dof)) if dof > 0 else float("nan"),
    }
    for k, v in vals.items():
        out[k] = v
        out[f"{k}_err_cov"] = float(cov_err[k])
    if boot is not None:
        start = (float(lnA), float(tau), float(lxs), float(np.exp(lk)))
        boot = [fit_master_curve(xb, pb, nb, p0=start, min_count=min_count) for xb, pb, nb in boot]
    _add_boot_errors(out, list(vals), boot or [])
    return out


def _add_boot_errors(out: dict, names: list[str], boot_fits: list) -> None:
    """Per parameter of a master-curve fit: ``*_err_boot`` (standard deviation over the refitted
    resamples, None entries skipped) and ``*_err`` (that, with at least 5 resamples, else
    ``*_err_cov``); ``n_boot`` and ``err_method``."""
    rows = [[fb[k] for k in names] for fb in boot_fits if fb is not None]
    fits = np.asarray(rows, dtype=float).reshape(-1, len(names))
    fits = fits[np.all(np.isfinite(fits), axis=1)]
    out["n_boot"] = int(fits.shape[0])
    use_boot = fits.shape[0] >= 5
    for j, k in enumerate(names):
        with np.errstate(over="ignore", invalid="ignore"):
            out[f"{k}_err_boot"] = float(np.std(fits[:, j], ddof=1)) if fits.shape[0] > 1 else float("nan")
        out[f"{k}_err"] = out[f"{k}_err_boot"] if use_boot else out[f"{k}_err_cov"]
    out["err_method"] = (
        "bootstrap over realisations"
        if use_boot
        else "covariance of the weighted least squares (scaled by chi2/dof), delta method"
    )
