"""Service-side size limits of a submitted sweep (issue 9 item 6).

The engine bounds every field on its own (:meth:`fraglab.engine.spec.ControlSpec.validate`);
these limits are the service's, configurable (:class:`~fraglab.service.config.Settings`:
``max_particles``, ``max_task_steps``, ``max_n_quiet``), and checked before anything is
written (:func:`check_limits`), and on a stored realisation before ``fraglab picture``
rebuilds it from a file's spec (:func:`check_realisation`: a file may describe any plate).
A refusal is a :class:`LimitExceeded` naming the field, the allowed range and the setting;
the API answers it with a 422.  The per-task wall-clock limit
(``max_task_wall_s``) is enforced by the worker (:mod:`fraglab.service.worker`).  The length
of the grid (:data:`fraglab.engine.run.sweepgrid.MAX_GRID_VALUES` values per field) is the
engine's, checked on every path before a range is expanded.
"""

from __future__ import annotations

import math

from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.engine.spec import H_BOUND, RealisationSpec, SpecError

#: random close packing of spheres of diameter 1: N ~ PACKING L^2 H / SPHERE_VOLUME
PACKING = 0.62
SPHERE_VOLUME = math.pi / 6.0
#: the sound speed assumed in the step estimate when the spec leaves c to the measured value
#: (the default material measures c ~ 1.9 sqrt(E_b / rho_p))
C_ESTIMATE = 1.9


class LimitExceeded(SpecError):
    """A sweep is above a service limit; ``field`` is the request field to change."""

    def __init__(self, field: str, msg: str):
        super().__init__(msg, field)


def particles(L: float, H: float) -> float:
    """The estimated number of spheres of an L x L x H plate: 0.62 L^2 H / (pi/6)."""
    return PACKING * L * L * H / SPHERE_VOLUME


def worst_case_steps(control, L: float, c: float) -> tuple[int, int, int]:
    """``(total, dynamic, relaxation)``: the most steps a run may take, from the engine's own
    caps (:meth:`fraglab.engine.spec.ControlSpec.step_caps`, docs/model.md 9.6)."""
    dyn, rel, whole = control.step_caps(L, c)
    return min(dyn + rel, whole), dyn, rel


def _g(x: float) -> str:
    return f"{x:.4g}"


def check_limits(sweep: SweepSpec, *, max_particles: int, max_task_steps: int, max_n_quiet: int) -> None:
    """Raise :class:`LimitExceeded` if one realisation of ``sweep`` is above a limit.
    ``sweep`` has passed :meth:`SweepSpec.validate` (every field is within the engine's bounds)."""
    spec = sweep.point_spec(max(sweep.thicknesses), min(sweep.velocities), 0)
    _check_spec(spec, min(sweep.thicknesses), "thicknesses", max_particles, max_task_steps, max_n_quiet)


def check_realisation(spec: RealisationSpec, *, max_particles: int, max_task_steps: int, max_n_quiet: int) -> None:
    """Raise :class:`LimitExceeded` if the realisation ``spec`` is above a limit: the rule of
    :func:`check_limits` for one realisation that is not submitted, a stored one that
    ``fraglab picture`` rebuilds from a file's spec (the plate's thickness is ``sample.H``)."""
    _check_spec(spec, spec.sample.H, "sample.H", max_particles, max_task_steps, max_n_quiet)


def _check_spec(
    spec: RealisationSpec, h_min: float, h_field: str, max_particles: int, max_task_steps: int, max_n_quiet: int
) -> None:
    """The limits on ``spec``, the largest realisation; ``h_min`` the thinnest plate given by
    ``h_field`` (the bound on sample.L is the one for that plate)."""
    L, H, ctl = spec.sample.L, spec.sample.H, spec.control

    n = particles(L, H)
    if n > max_particles:
        h_max = max_particles * SPHERE_VOLUME / (PACKING * L * L)
        rule = (
            f"(N ~ {PACKING} L^2 H / (pi/6) spheres of diameter 1, at most max_particles = {max_particles}, "
            "FRAGLAB_MAX_PARTICLES)"
        )
        if h_max >= H_BOUND.lo:
            raise LimitExceeded(
                h_field,
                f"{h_field}: H = {H:g} with sample.L = {L:g} gives about {n:.0f} "
                f"particles: each H must be <= {_g(h_max)} for this L {rule}",
            )
        l_max = math.sqrt(max_particles * SPHERE_VOLUME / (PACKING * h_min))
        raise LimitExceeded(
            "sample.L",
            f"sample.L = {L:g} is out of range: must be <= {_g(l_max)} for "
            f"H = {h_min:g}, which gives about {particles(L, h_min):.0f} particles {rule}",
        )

    if ctl.n_quiet > max_n_quiet:
        raise LimitExceeded(
            "control.n_quiet",
            f"control.n_quiet = {ctl.n_quiet} is out of range: must be an "
            f"integer in [1, {max_n_quiet}] (max_n_quiet, FRAGLAB_MAX_N_QUIET)",
        )

    c_given = spec.impact.sound_speed
    c = c_given if c_given is not None else C_ESTIMATE
    total, dyn, rel = worst_case_steps(ctl, L, c)
    if total <= max_task_steps:
        return
    what = (
        f"a run may take {total:.4g} steps (dynamic phase t_max_crossings L / c / dt = {dyn:.4g} with "
        f"c = {c:g}{'' if c_given is not None else ' assumed'}, relaxation phase t_relax_max / dt = {rel:.4g}), "
        f"above max_task_steps = {max_task_steps} (FRAGLAB_MAX_TASK_STEPS)"
    )
    if ctl.max_steps is not None:
        raise LimitExceeded(
            "control.max_steps",
            f"control.max_steps = {ctl.max_steps} is out of range: must be an integer in [1, {max_task_steps}]: {what}",
        )
    cap = f"; or set control.max_steps <= {max_task_steps}"
    dt_min = (dyn + rel) * ctl.dt / max_task_steps
    if dyn >= rel:
        bound = (max_task_steps * ctl.dt - ctl.t_relax_max) * c / L
        if bound > 0:
            raise LimitExceeded(
                "control.t_max_crossings",
                f"control.t_max_crossings = {ctl.t_max_crossings:g} is "
                f"out of range: must be <= {_g(bound)} for control.dt = {ctl.dt:g} and "
                f"sample.L = {L:g}: {what}{cap}",
            )
    else:
        bound = max_task_steps * ctl.dt - ctl.t_max_crossings * L / c
        if bound > 0:
            raise LimitExceeded(
                "control.t_relax_max",
                f"control.t_relax_max = {ctl.t_relax_max:g} is out of "
                f"range: must be <= {_g(bound)} t0 for control.dt = {ctl.dt:g}: {what}{cap}",
            )
    raise LimitExceeded(
        "control.dt",
        f"control.dt = {ctl.dt:g} is out of range: must be >= {_g(dt_min)} t0 for these phase limits: {what}{cap}",
    )
