"""fraglab's plate step case in LAMMPS: one run on one thread, one JSON line of figures.

    python bench/lammps/run.py [--H 3|15] [--steps 2000] [--sound-speed 1.5]

On first use it makes a virtual environment under $PEERS_OUT (default /tmp/fraglab-peers)
and installs the PyPI wheel ``lammps[mpi]`` into it (its ``lmp`` links the MPICH that the
wheel brings).  Then it builds the plate of bench/engine_throughput.py's ``step-H<H>`` case
(the same spec and seed, the packing from FRAGLAB_CACHE when present), writes it with
plate_data.py, runs ``lmp -in plate.in`` serially with OMP_NUM_THREADS=1 for ``--steps``
steps at fraglab's time step and skin, and prints particles, bonds, steps, seconds (LAMMPS's
"Loop time": the stepping alone), particle-steps/s and bond-steps/s.  Logs and data files
stay in $PEERS_OUT/lammps.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # bench/: the step cases' spec

from engine_throughput import NOMINAL_SOUND_SPEED, spec_for  # noqa: E402
from plate_data import write_coeffs, write_data  # noqa: E402

log = logging.getLogger("lammps")
WHEEL = "lammps[mpi]"


def lammps_venv(out: str) -> str:
    """The virtual environment holding LAMMPS's wheel under ``out``, made on first use."""
    venv = os.path.join(out, ".venv-lammps")
    if not os.path.exists(os.path.join(venv, "bin", "lmp")):
        log.info("installing %s into %s (once, a minute or two)", WHEEL, venv)
        subprocess.run([sys.executable, "-m", "venv", "--clear", venv], check=True)
        subprocess.run([os.path.join(venv, "bin", "pip"), "install", "-q", WHEEL], check=True)
    return venv


def parse_log(text: str) -> dict:
    """Figures from a LAMMPS log: stepping time, steps, atoms, bonds at the start and the end,
    the CPU use and the share of the stepping spent in each section (Pair, Bond, ...)."""
    loop = re.search(r"Loop time of (\S+) on 1 procs for (\d+) steps with (\d+) atoms", text)
    bonds = re.search(r"^\s*(\d+) bonds$", text, re.M)
    intact = re.search(r"^INTACT_BONDS (\S+)", text, re.M)
    cpu = re.search(r"(\S+)% CPU use", text)
    if not (loop and bonds and intact):
        raise RuntimeError("LAMMPS log without 'Loop time', the bond count or INTACT_BONDS: see the log")
    sections = dict(re.findall(r"^(\w+)\s*\|.*\|\s*(\S+)\s*$", text[loop.end() :], re.M))
    return {
        "seconds": float(loop.group(1)),
        "steps": int(loop.group(2)),
        "particles": int(loop.group(3)),
        "bonds": int(bonds.group(1)),
        "bonds_intact_end": round(float(intact.group(1))),
        "cpu_percent": float(cpu.group(1)) if cpu else None,
        "section_percent": {k: float(v) for k, v in sections.items() if k != "Section"},
    }


def run_case(H: int, steps: int, c: float, out: str) -> dict:
    """Build the step case's plate, run LAMMPS on it once, return its figures."""
    from fraglab.engine.run.realisation import prepare

    venv = lammps_venv(out)
    work = os.path.join(out, "lammps")
    os.makedirs(work, exist_ok=True)
    spec = spec_for(H, c)
    part, beams, group, _, _ = prepare(spec, c)
    data, coeffs = os.path.join(work, f"plate-H{H}.data"), os.path.join(work, f"plate-H{H}.coeffs")
    write_data(
        data,
        part,
        beams,
        spec.material.rho_p,
        f"fraglab step-H{H} plate: L = {spec.sample.L:g}, seed {spec.seed}, v0 = {spec.impact.v0:g} c, c = {c:g}",
    )
    write_coeffs(coeffs, beams, spec.material, spec.control.zeta_b)
    logfile = os.path.join(work, f"log.plate-H{H}")
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        LD_LIBRARY_PATH=os.pathsep.join(p for p in (os.path.join(venv, "lib"), os.environ.get("LD_LIBRARY_PATH")) if p),
    )
    cmd = [
        os.path.join(venv, "bin", "lmp"),
        "-in",
        os.path.join(HERE, "plate.in"),
        "-log",
        logfile,
        "-screen",
        "none",
        "-var",
        "data",
        data,
        "-var",
        "coeffs",
        coeffs,
        "-var",
        "nsteps",
        str(steps),
        "-var",
        "dt",
        repr(spec.control.dt),
        "-var",
        "skin",
        repr(spec.control.skin),
    ]
    subprocess.run(cmd, check=True, env=env, cwd=work)
    with open(logfile) as f:
        text = f.read()
    res = {"code": "lammps", "H": H, "impacted": int(group.size), **parse_log(text)}
    res["particle_steps_per_s"] = res["particles"] * res["steps"] / res["seconds"]
    res["bond_steps_per_s"] = res["bonds"] * res["steps"] / res["seconds"]
    version = re.search(r"^LAMMPS \((.*)\)", text, re.M)
    res["lammps_version"] = version.group(1) if version else None
    return res


def main():
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--H", type=int, default=3, choices=[3, 15], help="plate thickness of the step case")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument(
        "--sound-speed",
        type=float,
        default=NOMINAL_SOUND_SPEED,
        help="c [sqrt(E_b/rho_p)] that sets the impact speed 0.2 c, as in the step cases",
    )
    args = ap.parse_args()
    if args.steps < 1:
        ap.error(f"--steps {args.steps}: must be >= 1")
    print(
        json.dumps(run_case(args.H, args.steps, args.sound_speed, os.environ.get("PEERS_OUT", "/tmp/fraglab-peers"))),
        flush=True,
    )


if __name__ == "__main__":
    main()
