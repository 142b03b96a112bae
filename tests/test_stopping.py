"""Stop condition B of the relaxation phase (docs/model.md 9.5): a window that was static in the
fragments' frames, tested on synthetic energy histories with known answers."""

import numpy as np
from fraglab.engine.result import HISTORY_COLUMNS
from fraglab.engine.run.stop_rule import steady

DT_SAMPLE = 1.0  # t0 between rows
TOL = 1e-4


def history(e_el, dissipated, t0=0.0):
    """Rows with the given E_el(t) and total dissipation W(t) (booked as dashpot work)."""
    rows = []
    for k, (el, w) in enumerate(zip(e_el, dissipated)):
        row = [0.0] * len(HISTORY_COLUMNS)
        row[HISTORY_COLUMNS.index("t")] = t0 + k * DT_SAMPLE
        row[HISTORY_COLUMNS.index("E_el")] = el
        row[HISTORY_COLUMNS.index("W_beam_dashpots")] = w
        rows.append(tuple(row))
    return rows


def test_static_residual_stress_is_steady():
    """E_el constant at 50 x tol (a locked-in self-stress) and no dissipation: steady."""
    n = 40
    h = history(np.full(n, 50 * TOL), np.zeros(n))
    assert steady(h, [0.3] * n, window=20.0, t_from=0.0, tol=TOL)


def test_ringing_is_not_steady():
    """A fragment still ringing: E_el oscillates with an amplitude above tol."""
    t = np.arange(40) * DT_SAMPLE
    h = history(50 * TOL + 5 * TOL * np.sin(0.7 * t), np.zeros(40))
    assert not steady(h, [0.3] * 40, window=20.0, t_from=0.0, tol=TOL)


def test_dissipation_in_the_window_is_not_steady():
    """Constant E_el but the dampers removed 2 tol in the window (something still moves)."""
    w = np.linspace(0.0, 4 * TOL, 40)
    h = history(np.full(40, 50 * TOL), w)
    assert not steady(h, [0.3] * 40, window=20.0, t_from=0.0, tol=TOL)


def test_window_must_lie_in_the_relaxation_phase():
    """A static window that starts before the phase switch does not count."""
    h = history(np.full(40, 50 * TOL), np.zeros(40))
    assert not steady(h, [0.3] * 40, window=20.0, t_from=25.0, tol=TOL)
    assert steady(h, [0.3] * 40, window=20.0, t_from=19.0, tol=TOL)


def test_growing_breaking_index_is_not_steady():
    """max f_b rising by more than 0.01 over the window: a beam is being loaded, keep going."""
    h = history(np.full(40, 50 * TOL), np.zeros(40))
    fb = list(np.linspace(0.5, 0.6, 40))
    assert not steady(h, fb, window=20.0, t_from=0.0, tol=TOL)
    assert steady(h, fb[::-1], window=20.0, t_from=0.0, tol=TOL)
