"""The peer problem in LAMMPS (``pair_style sph/idealgas`` with ``sph/rhosum``), when installed.

LAMMPS runs as its ``lmp`` executable (from the PyPI ``lammps`` wheel, with
MPICH from the ``mpich`` wheel: ``pip install "lammps[mpi]"``), on 1 or more
MPI ranks, from the same initial positions as vdwsph (written to a data
file).  The time per step is LAMMPS's own "Loop time" (setup excluded),
the best and median over repeated ``run`` commands of one invocation.

LAMMPS's sph/idealgas: p = 0.4 rho e/m (e the energy per particle), Lucy
kernel of support h, Monaghan viscosity with the signal speed sqrt(0.4 e/m)
(vdwsph's signal speed is sqrt(1.4 x 0.4 u), a factor sqrt(1.4) larger);
the density is the kernel sum every step; it also integrates d rho/dt.
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from vdwsph import State

__all__ = ["lammps_compiler", "lammps_executable", "lammps_version", "run_lammps"]

_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    lib = str(Path(sys.prefix) / "lib")  # where the mpich wheel puts libmpi.so.12
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"]
                                    if env.get("LD_LIBRARY_PATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _tool(name: str) -> str | None:
    local = Path(sys.executable).parent / name
    return str(local) if local.exists() else shutil.which(name)


def lammps_executable() -> str | None:
    """Path of a working ``lmp`` with the SPH package, or None."""
    lmp = _tool("lmp")
    if lmp is None:
        return None
    try:
        out = subprocess.run([lmp, "-h"], capture_output=True, text=True, timeout=60,
                             env=_env())
    except (OSError, subprocess.SubprocessError):
        return None
    return lmp if out.returncode == 0 and "sph/idealgas" in out.stdout else None


@functools.cache
def _help(lmp: str) -> tuple[str, ...]:
    """The lines of ``lmp -h`` (read once per executable)."""
    out = subprocess.run([lmp, "-h"], capture_output=True, text=True, timeout=60, env=_env())
    return tuple(out.stdout.splitlines())


def lammps_version(lmp: str) -> str:
    """The LAMMPS version line of ``lmp -h``."""
    lines = _help(lmp)
    for line in lines:
        if line.startswith("Large-scale") or "LAMMPS (" in line:
            return line.strip()
    return lines[0].strip() if lines else "unknown"


def lammps_compiler(lmp: str) -> str:
    """The compiler line of ``lmp -h``."""
    for line in _help(lmp):
        if line.startswith("Compiler:"):
            return line.removeprefix("Compiler:").strip()
    return "unknown"


def _data_file(path: Path, state: State, energy_per_particle: float, rho0: float) -> None:
    lines = ["vdwsph peer problem", "", f"{state.n} atoms", "1 atom types", ""]
    for a, label in enumerate("xyz"):
        lines.append(f"0.0 {float(state.box[a])!r} {label}lo {label}hi")
    lines += ["", "Masses", "", f"1 {float(state.m[0])!r}", "", "Atoms # sph", ""]
    # atom_style sph columns: atom-ID atom-type rho esph cv x y z
    lines += [f"{i + 1} 1 {rho0!r} {energy_per_particle!r} 1.0 {x!r} {y!r} {z!r}"
              for i, (x, y, z) in enumerate(state.x.tolist())]
    path.write_text("\n".join(lines) + "\n")


def run_lammps(
    lmp: str, state: State, h: float, skin: float, dt: float, u: float, alpha: float,
    steps: int, repeats: int, ranks: int,
) -> dict[str, float]:
    """Seconds per step (``best``, ``median``) of the peer problem in LAMMPS on ``ranks`` ranks."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _data_file(d / "data.sph", state, float(state.m[0]) * u, 0.4)
        script = [
            "units lj", "atom_style sph", "dimension 3", "boundary p p p",
            "read_data data.sph",
            "pair_style hybrid/overlay sph/rhosum 1 sph/idealgas",
            f"pair_coeff * * sph/rhosum {h}", f"pair_coeff * * sph/idealgas {alpha} {h}",
            f"neighbor {skin} bin", "neigh_modify every 1 delay 0 check yes",
            "comm_modify vel yes", "fix 1 all sph", f"timestep {dt}", f"thermo {steps}",
        ] + [f"run {steps}"] * repeats
        (d / "in.sph").write_text("\n".join(script) + "\n")
        cmd = [lmp, "-in", "in.sph", "-log", "log.lammps", "-screen", "none"]
        if ranks > 1:
            cmd = [_tool("mpiexec") or "mpiexec", "-n", str(ranks), *cmd]
        subprocess.run(cmd, cwd=d, env=_env(), check=True, capture_output=True, timeout=3600)
        log = (d / "log.lammps").read_text()
    per_step = [float(t) / int(n) for t, _, n in _LOOP.findall(log)]
    if not per_step:
        raise RuntimeError("no 'Loop time' line in the LAMMPS log")
    return {"best": min(per_step), "median": statistics.median(per_step),
            "repeats": len(per_step), "ranks": ranks}
