"""End-to-end realisations: determinism, provenance, stopping, and the low/high v0 limits."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from fraglab.engine import MODEL_VERSION, RealisationSpec, run_realisation
from fraglab.engine.result import HISTORY_COLUMNS
from fraglab.engine.run.packing import make_packing
from fraglab.engine.spec import RunCancelled, SpecError

C_NOMINAL = 1.5  # c given explicitly so that no sound-speed measurement runs in tests


def spec(v0, seed=1, L=8, **control):
    return RealisationSpec.from_dict(
        {"sample": {"L": L, "H": 3}, "impact": {"v0": v0, "sound_speed": C_NOMINAL}, "control": control, "seed": seed}
    )


@pytest.fixture(scope="module")
def high():
    return run_realisation(spec(0.5))


def test_same_spec_gives_bit_identical_masses(high):
    """run_realisation is a pure function of its spec: a second run in this process gives
    bit-identical fragment masses, classes, boxes and breaking log."""
    again = run_realisation(spec(0.5))
    assert np.array_equal(again.fragment_mass, high.fragment_mass)
    assert np.array_equal(again.fragment_class, high.fragment_class)
    assert np.array_equal(again.fragment_bbox, high.fragment_bbox)
    assert np.array_equal(again.break_beam, high.break_beam)
    assert again.steps == high.steps


_CHILD = """
import json, sys, numba
numba.set_num_threads(int(sys.argv[1]))
from fraglab.engine import RealisationSpec, run_realisation
spec = RealisationSpec.from_dict(json.loads(sys.argv[2]))
r = run_realisation(spec)
print(json.dumps([x.hex() for x in r.fragment_mass.tolist()]))
"""


@pytest.mark.parametrize("threads", [1, 2])
def test_identical_in_another_process_with_any_thread_count(high, threads):
    """The same spec in a fresh process with 1 or 2 Numba threads gives the same masses bit for bit
    (per-beam forces gathered in a fixed order; contacts summed serially)."""
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(threads), json.dumps(spec(0.5).to_dict())],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ},
    )
    masses = [float.fromhex(h) for h in json.loads(out.stdout.strip().splitlines()[-1])]
    assert masses == high.fragment_mass.tolist()


def test_different_seeds_give_different_packings():
    """Each seed draws its own packing (the model's only disorder, docs/model.md 2)."""
    s = spec(0.5).sample
    a = make_packing(s, 1, spec(0.5).material)
    b = make_packing(s, 2, spec(0.5).material)
    assert a.n != b.n or not np.allclose(a.pos, b.pos)


def test_provenance_and_conservation(high):
    """The result records its spec hash, model version, seed, steps, relaxed flag, energy history,
    wall time and breaking log; fragment masses and sizes add up to the whole sample."""
    assert high.spec_hash == spec(0.5).spec_hash()
    assert high.model_version == MODEL_VERSION and high.seed == 1
    assert high.relaxed and high.stop_reason == "relaxed"
    assert high.fragment_mass.sum() == pytest.approx(high.total_mass, rel=1e-12)
    assert high.fragment_size.sum() == high.n_particles
    assert high.energy_history.shape[1] == len(HISTORY_COLUMNS) and high.energy_history.shape[0] >= 1
    assert high.break_beam.size == high.n_broken
    assert np.all(np.diff(high.break_step) >= 0)
    assert set(np.unique(high.break_mode)) <= {0, 1}
    assert high.wall_time > 0 and high.cpu_time > 0
    # round trip through the JSON form used by the store
    back = type(high).from_dict(json.loads(json.dumps(high.to_dict())))
    assert np.array_equal(back.fragment_mass, high.fragment_mass)


def test_energy_budget_accounts_for_the_impact_energy(high):
    """Where E_imp went (docs/model.md 9.7): the final kinetic and elastic energy plus every sink
    (dashpots, contact damping and friction, fragment-frame damping, broken beams) add up to
    E_imp = 1/2 sum m v0^2 of the impacted group, to the first-order booking error of the
    dashpots (a few per cent at most); the history's ledger columns only grow."""
    booked = (
        high.e_beam_dashpots
        + high.e_contact_normal
        + high.e_contact_friction
        + high.e_relax_damping
        + high.e_broken_beams
    )
    total = high.e_kin_final + high.e_el_final + booked
    assert high.e_imp == pytest.approx(
        0.5 * high.mean_particle_mass * high.n_impacted * (0.5 * C_NOMINAL) ** 2, rel=0.1
    )
    assert total == pytest.approx(high.e_imp, rel=0.03)
    ledger = high.energy_history[:, 5:]
    assert np.all(np.diff(ledger, axis=0) >= -1e-15)
    assert np.allclose(
        ledger[-1],
        [
            high.e_beam_dashpots,
            high.e_contact_normal,
            high.e_contact_friction,
            high.e_relax_damping,
            high.e_broken_beams,
        ],
    )


def test_high_velocity_breaks_into_many_pieces(high):
    """At v0 = 0.5 c a small plate (L = 8, H = 3) shatters: many fragments, no dominant piece."""
    assert high.n_fragments > 30
    assert high.largest_fraction < 0.5


def test_low_velocity_stays_mostly_whole():
    """At v0 = 0.003 c the impact strain v0/c is below eps_th: the plate stays whole (> 90 % of the mass)."""
    r = run_realisation(spec(0.003))
    assert r.largest_fraction > 0.9
    assert r.relaxed


def test_step_cap_reports_not_relaxed():
    """A hard step cap ends the run with an explicit 'not relaxed' status, never silently."""
    r = run_realisation(spec(0.5, max_steps=200))
    assert not r.relaxed and r.stop_reason.startswith("not relaxed") and r.steps == 200


def test_dynamic_phase_cap_forces_the_switch_after_t_max_crossings_crossing_times():
    """A run still breaking at t = t_max_crossings L/c is switched to the relaxation phase there
    (docs/model.md 9.2, 9.6), and says so: L = 8, c = 1.5, dt = 0.02 and 1 crossing give
    ceil(8/1.5/0.02) = 267 steps; with t_relax_max = 5 t0 (250 steps) the run then ends at the
    relaxation cap, 267 + 250 = 517 steps."""
    r = run_realisation(spec(0.5, t_max_crossings=1.0, t_relax_max=5.0))
    phase = r.energy_history[:, HISTORY_COLUMNS.index("phase")]
    t = r.energy_history[:, HISTORY_COLUMNS.index("t")]
    assert round(t[np.flatnonzero(phase == 1)[0] - 1] / 0.02) == 267
    assert "switch forced at the dynamic cap (step 267" in r.stop_reason
    assert not r.relaxed and "phase 1" in r.stop_reason and r.steps == 517


def test_relaxation_cap_counts_from_the_switch():
    """The relaxation phase gets t_relax_max of its own, whenever it starts (docs/model.md 9.6):
    with t_relax_max = 5 t0 (250 steps) shorter than the quiet window, the run cannot relax and
    ends exactly 250 steps after the switch, whose step the history's phase column gives."""
    r = run_realisation(spec(0.003, t_relax_max=5.0))
    phase = r.energy_history[:, HISTORY_COLUMNS.index("phase")]
    t = r.energy_history[:, HISTORY_COLUMNS.index("t")]
    switch_step = round(t[np.flatnonzero(phase == 1)[0] - 1] / 0.02)
    assert not r.relaxed and "phase 1" in r.stop_reason
    assert r.steps - switch_step == 250


def test_progress_callback_can_cancel():
    """Raising RunCancelled from the progress callback stops the run cleanly."""

    def cancel(d):
        raise RunCancelled("stop")

    with pytest.raises(RunCancelled):
        run_realisation(spec(0.5), progress=cancel)


def test_divergence_is_reported_with_step_and_cause():
    """A time step far above the stability limit (~0.3 t0, here 0.8) blows up; the error names the step and dt."""
    from fraglab.engine.spec import SimulationDiverged

    with pytest.raises(SimulationDiverged, match=r"step \d+.*dt = 0.8"):
        run_realisation(spec(0.5, dt=0.8))


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("H", 50.0, "sample.H"),
        ("L", -1.0, "sample.L"),
    ],
)
def test_bad_spec_names_the_field(field, value, message):
    with pytest.raises(SpecError, match=message):
        RealisationSpec.from_dict({"sample": {field: value}})


@pytest.mark.parametrize(
    "field,value",
    [
        ("dt", 1e-300),
        ("n_quiet", 2**70),
        ("n_quiet", 10**9),
        ("t_max_crossings", 1e9),
        ("t_relax_max", 1e9),
        ("max_steps", 10**30),
    ],
)
def test_unbounded_control_values_are_refused(field, value):
    """No spec makes a realisation run without end (issue 9, item 6): the step size, the quiet
    window, the cap and the explicit step limit have upper (dt: lower) bounds, named in the error."""
    with pytest.raises(SpecError, match=rf"control\.{field} = .* must be"):
        RealisationSpec.from_dict({"control": {field: value}})


def test_integral_and_float_values_give_one_hash():
    """L = 8 and L = 8.0 are the same spec: the store must not hold them twice."""
    a = RealisationSpec.from_dict({"sample": {"L": 8, "H": 3}, "impact": {"v0": 1}})
    b = RealisationSpec.from_dict({"sample": {"L": 8.0, "H": 3.0}, "impact": {"v0": 1.0}})
    assert a.spec_hash() == b.spec_hash() and isinstance(a.sample.L, float)


def test_group_radius_enters_the_hash_only_where_the_radius_group_uses_it():
    """impact.group_radius has no effect on the bonded or contact group, so it must neither
    split their results into two keys nor change the keys stored before the field existed
    (the canonical JSON of such a spec has no group_radius); for the radius group it counts."""

    def h(**impact):
        return RealisationSpec.from_dict({"impact": impact}).spec_hash()

    assert h(group_radius=1.6) == h(group_radius=2.5) == h()
    assert h(neighbours="contact", group_radius=1.0) == h(neighbours="contact")
    assert h(neighbours="radius", group_radius=1.6) != h(neighbours="radius", group_radius=2.5)
    assert "group_radius" not in RealisationSpec().canonical_json()
    assert "group_radius" in RealisationSpec.from_dict({"impact": {"neighbours": "radius"}}).canonical_json()
