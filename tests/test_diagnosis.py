"""The diagnosis (engine/run/diagnosis.py): the per-sphere contact ledger books exactly what the
realisation's own ledger books, ring by ring, and leaves the result's bits alone."""

import json
import subprocess
import sys

import numpy as np
import pytest
from fraglab.engine import RealisationSpec
from fraglab.engine.model.beams import BeamArrays
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.state import TALLY_FRICTION, TALLY_NORMAL, TALLY_SLIDING, TALLY_TOUCHING, Particles
from fraglab.engine.run.diagnosis import LEDGER, by_point, diagnose, summarise
from fraglab.engine.run.golden import digest
from fraglab.engine.run.realisation import run_realisation
from fraglab.engine.spec import MaterialSpec

SPEC = {
    "sample": {"L": 6, "H": 3},
    "impact": {"v0": 0.6, "sound_speed": 1.5},
    "control": {"max_steps": 1500},
    "seed": 5,
}


def _pair(gamma_t, mu, vt=0.05):
    """Two spheres overlapping by 1e-3 <d>, sliding past each other at vt along y."""
    mat = MaterialSpec(zeta_n=0.2, gamma_t=gamma_t, mu=mu)
    p = Particles.at_rest(np.array([[0.0, 0.0, 0.0], [0.999, 0.0, 0.0]]), np.array([0.5, 0.5]))
    p.vel[1, 1] = vt
    p.vel[1, 0] = -0.01  # approaching: the damping dissipates too
    return Simulation(p, BeamArrays.empty(), mat, dt=0.002, zeta_b=0.0, breaking=False, tally_contacts=True)


@pytest.mark.parametrize("gamma_t, mu, sliding", [(1e4, 0.1, 1.0), (1.0, 1e3, 0.0)])
def test_the_tally_books_each_pair_half_to_each_sphere(gamma_t, mu, sliding):
    """F_t = -min(gamma_t m_eff |v_t|, mu F_n) v_t/|v_t| (docs/model.md 5.4): with a huge gamma_t the
    Coulomb limit holds (sliding), with a huge mu the viscous branch (sticking); the spheres'
    halves of the dissipation add up to the ledger's sinks."""
    sim = _pair(gamma_t, mu)
    sim.run(20)
    tally = sim.P.contact_tally
    assert tally[:, TALLY_TOUCHING].tolist() == [1.0, 1.0]
    assert tally[:, TALLY_SLIDING].tolist() == [sliding, sliding]
    _, w_n, w_t, _, _ = sim.ledger()
    assert w_n > 0 and w_t > 0
    assert tally[:, TALLY_NORMAL].sum() == pytest.approx(w_n, rel=1e-12)
    assert tally[:, TALLY_FRICTION].sum() == pytest.approx(w_t, rel=1e-12)
    assert tally[0, TALLY_NORMAL] == tally[1, TALLY_NORMAL]


def test_the_rings_add_up_to_the_realisations_ledger_and_change_no_bit():
    spec = RealisationSpec.from_dict(SPEC)
    plain = run_realisation(spec)
    result, series = diagnose(spec, ring=1.0, every=100)
    assert digest(result) == digest(plain)
    for name in ("e_contact_normal", "e_contact_friction", "e_beam_dashpots", "e_broken_beams", "e_kin_final"):
        assert getattr(result, name) == getattr(plain, name)
    s = summarise(series)
    e = s["E_imp"]
    booked = {key: sum(s["final"][key]) * e for key in LEDGER}
    assert booked["W_contact_normal"] == pytest.approx(plain.e_contact_normal, rel=1e-9)
    assert booked["W_contact_friction"] == pytest.approx(plain.e_contact_friction, rel=1e-9)
    assert booked["W_beam_dashpots"] == pytest.approx(plain.e_beam_dashpots, rel=1e-9)
    assert booked["E_broken_beams"] == pytest.approx(plain.e_broken_beams, rel=1e-9)
    assert booked["E_kin"] == pytest.approx(plain.e_kin_final, rel=1e-9)
    assert sum(s["spheres"]) == plain.n_particles
    points = by_point([{"H": 3.0, "v0": 0.6, "result": result, "diagnosis": s}])
    split = points[0]["ledger"]
    for key in LEDGER:
        assert split["inside"][key] + split["outside"][key] == pytest.approx(sum(s["final"][key]), rel=1e-12)


CLI = [sys.executable, "-m", "fraglab.cli.main"]
TINY = ["--H", "3", "--v0", "0.6", "--L", "6", "--sound-speed", "1.5", "--set", "control.max_steps=1500"]


def test_the_diagnose_command_writes_its_json_and_figure_and_refuses_bad_flags(tmp_path):
    out = tmp_path / "d"
    r = subprocess.run([*CLI, "diagnose", *TINY, "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "diagnosis.json").read_text())
    (point,) = data["points"]
    assert point["H"] == 3.0 and set(point["ledger"]) == {"inside", "outside"}
    assert (out / "diagnosis.png").stat().st_size > 0
    for flag, value, message in (("--ring", "0", "--ring = 0.0: must be > 0"), ("--every", "0", "--every = 0")):
        r = subprocess.run([*CLI, "diagnose", *TINY, flag, value, "-o", str(out)], capture_output=True, text=True)
        assert r.returncode == 2 and message in r.stderr, r.stderr
    r = subprocess.run(
        [*CLI, "diagnose", "--H", "3", "5", "--v0", "0.1:1:8", "-r", "5", "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "at most 64" in r.stderr, r.stderr
