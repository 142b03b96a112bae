"""Goodness of fit of the discrete power law: the Clauset-Shalizi-Newman p-value.

Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009), section 4.1: the data set is the
fragment sizes s in [s_min, s_hi] (n of them); the fit chose s_lo by KS distance and tau
by maximum likelihood on [s_lo, s_hi], with KS distance D.  Each of ``n_gof``
semi-parametric bootstrap data sets has n values: with probability n_tail/n a value is
drawn from the fitted power law on [s_lo, s_hi], otherwise uniformly from the observed
values below s_lo.  Every synthetic set is fitted by the *same* procedure (s_lo by KS
over the same candidates, tau by MLE) and its KS distance D_syn recorded;
``p = #(D_syn >= D) / n_gof``.  A small p (CSN: p <= 0.1) rules the power law out.

Everything runs on histograms over the integer support, so the cost does not depend on
the number of fragments: a synthetic set is two multinomial draws, and the fits of a
batch of synthetic sets at all candidate s_lo are done at once by Newton's method on the
stationarity condition E_tau[ln s] = mean ln s (the discrete power law is an exponential
family in ln s).

The bootstrap treats the fragments as independent, as CSN do; fragments of one
realisation are weakly correlated by mass conservation, which this does not capture
(the tau *error* is a bootstrap over realisations, see :mod:`.tau`).
"""

from __future__ import annotations

import numpy as np

from .tau import lower_bound_candidates

#: Default number of bootstrap data sets: p to about +-0.015 near p = 0.1-0.5 (binomial
#: error sqrt(p(1-p)/n_gof)), in well under a second for any number of fragments.
N_GOF_DEFAULT = 1000
#: Upper bound on n_gof accepted anywhere (CSN's 2500 gives p to +-0.01).
N_GOF_MAX = 20000
#: Widest window (s_hi - s_min + 1 sizes) the histogram bootstraps handle; wider windows
#: (samples of more than ~2 10^5 particles) get no p-value and a fixed-window error.
K_MAX = 20000


def progress_bar(total: int, label: str = "goodness of fit"):
    """A tqdm bar on stderr as a ``(done, total)`` callable (closes itself at the end)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=label, unit="set", dynamic_ncols=True, leave=False)

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)
        if done >= _total:
            bar.close()

    return update


def _batch_ks_fits(H: np.ndarray, ln: np.ndarray, offs: np.ndarray, tau0: np.ndarray, n_min: int, iters: int = 12):
    """KS-selected power-law fits of a batch of histograms.

    ``H``: (B, K) counts on the support s = s_min .. s_hi (``ln`` = ln s, (K,)); ``offs``:
    (C,) indices of the candidate lower bounds; ``tau0``: (C,) starting exponents.
    Returns (D_best (B,), tau_best (B,), idx_best (B,), ok (B,), tau (B, C)).
    """
    B, K = H.shape
    C = offs.size
    maskf = (np.arange(K)[None, :] >= offs[:, None]).astype(np.float64)  # (C, K)
    T3 = np.stack([np.ones(K), ln, ln * ln], axis=1)  # (K, 3)
    rc = np.cumsum(H[:, ::-1], axis=1)[:, ::-1]  # counts from k upwards
    rS = np.cumsum((H * ln)[:, ::-1], axis=1)[:, ::-1]
    n = rc[:, offs]  # (B, C)
    mean = np.where(n > 0, rS[:, offs] / np.maximum(n, 1), 0.0)
    tau = np.broadcast_to(tau0, (B, C)).copy()
    live = n >= max(n_min, 2)  # candidates worth fitting
    ln_a, ln_b = ln[offs][None, :], ln[-1]

    def weights(tau):
        # s^-tau scaled by its largest value on [a, b] (at a for tau > 0, at b otherwise), 0 below a
        ref = np.where(tau > 0, ln_a, ln_b)
        with np.errstate(over="ignore"):
            w = np.exp(-tau[..., None] * (ln[None, None, :] - ref[..., None]))
        w *= maskf[None]
        return w

    for _ in range(iters):
        w = weights(tau)
        M = w @ T3  # (B, C, 3): Z, Z1, Z2
        m1 = M[..., 1] / M[..., 0]
        var = np.maximum(M[..., 2] / M[..., 0] - m1 * m1, 1e-300)
        step = np.where(live, np.clip((m1 - mean) / var, -1.0, 1.0), 0.0)  # dE/dtau = -Var
        new = np.clip(tau + step, -8.0, 12.0)
        change = np.max(np.abs(new - tau)) if new.size else 0.0
        tau = new
        if change < 1e-9:
            break
    w = weights(tau)
    model = np.cumsum(w, axis=2)
    model /= model[..., -1:]
    cH = np.cumsum(H, axis=1)
    before = np.where(offs > 0, cH[:, np.maximum(offs - 1, 0)], 0.0)  # (B, C) counts below a
    emp = (cH[:, None, :] - before[..., None]) / np.maximum(n, 1)[..., None]
    emp -= model
    np.abs(emp, out=emp)
    emp *= maskf[None]
    D = emp.max(axis=2)
    D = np.where(live, D, np.inf)
    j = np.argmin(D, axis=1)
    r = np.arange(B)
    Db = D[r, j]
    return Db, tau[r, j], j, np.isfinite(Db), tau


def _candidate_taus(hist: np.ndarray, ln: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """The MLE tau of one histogram at every candidate lower bound (starting points for a batch)."""
    return _batch_ks_fits(hist[None], ln, offs, np.full(offs.size, 2.0), 0, iters=60)[4][0]


GOF_METHOD = (
    "Clauset-Shalizi-Newman semi-parametric bootstrap: tail from the fitted power law, "
    "values below s_lo resampled from the data, each set refitted (s_lo by KS, tau by MLE)"
)


def _synthetic_histograms(rng, b: int, hist, a_idx: int, pl) -> np.ndarray:
    """``b`` synthetic histograms of the data's size n (CSN section 4.1): each draws its tail
    count from Binomial(n, n_tail/n), the tail from the fitted power law ``pl`` on sizes
    a_idx.. and the rest from the data's own histogram below a_idx."""
    n = int(hist.sum())
    body = hist[:a_idx]
    body_p = body / body.sum() if body.sum() > 0 else None
    nt = rng.binomial(n, hist[a_idx:].sum() / n, size=b) if body_p is not None else np.full(b, n)
    Hs = np.zeros((b, hist.size))
    Hs[:, a_idx:] = rng.multinomial(nt, pl)
    if body_p is not None:
        Hs[:, :a_idx] = rng.multinomial(n - nt, body_p)
    return Hs


def gof_discrete(
    s,
    s_hi: int,
    *,
    s_min: int = 2,
    n_min: int = 50,
    min_decades: float = 1.0,
    s_lo: int | None = None,
    n_gof: int = N_GOF_DEFAULT,
    seed: int = 0,
    progress=None,
    max_elements: int = 2_000_000,
) -> dict | None:
    """CSN goodness-of-fit p-value of the discrete power law on [s_lo, s_hi] (module docstring).

    ``s_lo=None``: the lower bound is chosen by KS over s_lo >= ``s_min`` for the data and
    again for every synthetic set (CSN's full procedure); an integer fixes it for both.
    ``progress``: a callable ``(done, total)``, or True (or a label) for a tqdm bar on stderr.
    Returns ``p``, ``ks`` (the data's KS distance), the window, ``n_gof`` and ``p_err``
    (binomial standard error of p), or None when no window holds ``n_min`` fragments.
    """
    n_gof = int(n_gof)
    if not 0 <= n_gof <= N_GOF_MAX:
        raise ValueError(f"n_gof = {n_gof} is out of range: must be in [0, {N_GOF_MAX}]")
    s = np.asarray(s).astype(np.int64)
    s_min, s_hi = max(int(s_min), 1), int(s_hi)
    s = s[(s >= s_min) & (s <= s_hi)]
    if s.size < max(n_min, 2):
        return None
    K = s_hi - s_min + 1
    hist = np.bincount(s - s_min, minlength=K).astype(np.float64)
    ln = np.log(np.arange(s_min, s_hi + 1, dtype=np.float64))
    if s_lo is None:
        cand = lower_bound_candidates(s_min, int(np.floor(s_hi / 10**min_decades)))
    else:
        cand = np.array([int(s_lo)], dtype=np.int64)
    cand = cand[(cand >= s_min) & (cand <= s_hi)]
    if cand.size == 0:
        return None
    offs = (cand - s_min).astype(np.int64)
    tau_c = _candidate_taus(hist, ln, offs)
    D0, tau_hat, j0, ok0, _ = _batch_ks_fits(hist[None], ln, offs, tau_c, n_min)
    if not ok0[0]:
        return None
    D0, tau_hat, a_idx = float(D0[0]), float(tau_hat[0]), int(offs[j0[0]])
    n = int(hist.sum())
    n_tail = int(hist[a_idx:].sum())
    lw = -tau_hat * ln[a_idx:]
    pl = np.exp(lw - lw.max())
    pl /= pl.sum()
    out = {
        "ks": D0,
        "tau": tau_hat,
        "s_lo": int(s_min + a_idx),
        "s_hi": s_hi,
        "s_min": s_min,
        "n": n,
        "n_tail": n_tail,
        "n_gof": 0,
        "p": float("nan"),
        "p_err": float("nan"),
        "s_lo_search": s_lo is None,
        "method": GOF_METHOD,
    }
    if n_gof == 0:
        return out
    if K > K_MAX:
        out["note"] = f"window of {K} sizes is wider than K_MAX = {K_MAX}: no bootstrap p-value"
        return out
    if progress is True or isinstance(progress, str):
        progress = progress_bar(n_gof, progress if isinstance(progress, str) else "goodness of fit")
    rng = np.random.default_rng(seed)
    tau0 = tau_c
    chunk = max(1, min(n_gof, max_elements // max(offs.size * K, 1)))
    ge, done, valid = 0, 0, 0
    while done < n_gof:
        b = min(chunk, n_gof - done)
        Hs = _synthetic_histograms(rng, b, hist, a_idx, pl)
        Ds, _, _, ok, _ = _batch_ks_fits(Hs, ln, offs, tau0, n_min)
        ge += int(np.sum(Ds[ok] >= D0))
        valid += int(ok.sum())
        done += b
        if progress:
            progress(done, n_gof)
    p = ge / valid if valid else float("nan")
    out.update(
        {
            "n_gof": int(valid),
            "p": float(p),
            "p_err": float(np.sqrt(max(p * (1 - p), 1.0 / valid) / valid)) if valid else float("nan"),
        }
    )
    return out


def bootstrap_tau_reselect(
    sizes,
    offsets,
    s_hi: int,
    *,
    s_min: int = 2,
    n_min: int = 50,
    min_decades: float = 1.0,
    n_boot: int = 1000,
    seed: int = 0,
    max_elements: int = 2_000_000,
) -> dict:
    """Bootstrap over realisations of the full fit: every resample (realisations drawn with
    replacement) chooses s_lo again by KS distance and refits tau, so the error includes
    the scatter of the window choice (CSN section 3.3 recommend this).  Returns the
    resampled ``tau`` and ``s_lo`` arrays."""
    sizes = np.asarray(sizes).astype(np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    R = offsets.size - 1
    s_min, s_hi = max(int(s_min), 1), int(s_hi)
    empty = {"tau": np.zeros(0), "s_lo": np.zeros(0, dtype=np.int64)}
    if R < 2 or n_boot <= 0 or s_hi < s_min or s_hi - s_min + 1 > K_MAX:
        return empty
    K = s_hi - s_min + 1
    rid = np.repeat(np.arange(R), np.diff(offsets))
    sel = (sizes >= s_min) & (sizes <= s_hi)
    hist_r = np.bincount(rid[sel] * K + (sizes[sel] - s_min), minlength=R * K).reshape(R, K).astype(np.float64)
    cand = lower_bound_candidates(s_min, int(np.floor(s_hi / 10**min_decades)))
    if cand.size == 0:
        return empty
    offs = (cand - s_min).astype(np.int64)
    ln = np.log(np.arange(s_min, s_hi + 1, dtype=np.float64))
    tau0 = _candidate_taus(hist_r.sum(axis=0), ln, offs)
    rng = np.random.default_rng(seed)
    chunk = max(1, min(n_boot, max_elements // max(offs.size * K, 1)))
    taus, slos, done = [], [], 0
    while done < n_boot:
        b = min(chunk, n_boot - done)
        idx = rng.integers(0, R, size=(b, R))
        W = np.zeros((b, R))
        np.add.at(W, (np.repeat(np.arange(b), R), idx.ravel()), 1.0)
        D, t, j, ok, _ = _batch_ks_fits(W @ hist_r, ln, offs, tau0, n_min)
        taus.append(t[ok])
        slos.append(cand[j[ok]])
        done += b
    return {"tau": np.concatenate(taus), "s_lo": np.concatenate(slos)}
