"""Every beam of a simulation evaluated through the engine's own blocks, nothing booked: the
tests' window on the beam law (engine/model/beam_law.py) as the dynamics evaluates it."""

import numpy as np
from fraglab.engine.model import beam_block as bb


def evaluate_beams(sim, zeta=None, exact=False):
    """Per-beam results of the law at the current state of ``sim`` (Simulation): a dict of
    f_j, t_i, t_j ((B, 3)), eps, theta_i, theta_j, U, p_damp, in_series ((B,)).  Lanes outside
    the series' range are settled with the exact angles, as the dynamics does; with
    ``exact`` every lane is (the exact rule, ``beam_law.exact_angle``)."""
    P, B = sim.P, sim.B
    zeta = sim.prm.zeta_b if zeta is None else zeta
    nb = B.i.size
    S, O = bb.block_scratch()
    rows = np.zeros((nb, bb.N_OUT))
    alive = np.ones(nb, np.uint8)  # evaluate broken beams too (their forces are zero)
    for blk in range(bb.n_blocks(nb)):
        b0 = blk * bb.BLOCK
        n = min(bb.BLOCK, nb - b0)
        bb.gather_block(S, b0, n, alive, P.pos, P.rot, P.vel, P.omg, B.i, B.j)
        K = B.blocked[blk * bb.N_CONST * bb.BLOCK : (blk + 1) * bb.N_CONST * bb.BLOCK]
        bb.block_law(S, K, O, zeta)
        ok = O[bb.OUT_SERIES_OK * bb.BLOCK : (bb.OUT_SERIES_OK + 1) * bb.BLOCK].copy()
        for lane in range(n):
            if exact or ok[lane] == 0.0:
                bb.settle_lane(S, K, O, lane, zeta)
        O[bb.OUT_SERIES_OK * bb.BLOCK : (bb.OUT_SERIES_OK + 1) * bb.BLOCK] = ok
        rows[b0 : b0 + n] = O.reshape(bb.N_OUT, bb.BLOCK)[:, :n].T
    f = rows[:, bb.OUT_F : bb.OUT_F + bb.N_FORCE]
    return {
        "f_j": f[:, bb.F_FJ : bb.F_FJ + 3],
        "t_i": f[:, bb.F_TI : bb.F_TI + 3],
        "t_j": f[:, bb.F_TJ : bb.F_TJ + 3],
        "eps": rows[:, bb.OUT_EPS],
        "theta_i": rows[:, bb.OUT_THI],
        "theta_j": rows[:, bb.OUT_THJ],
        "U": rows[:, bb.OUT_U],
        "p_damp": rows[:, bb.OUT_PDAMP],
        "in_series": rows[:, bb.OUT_SERIES_OK] != 0,
    }
