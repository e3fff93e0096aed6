"""Arrays cross into the Fortran backend without copies.

The f2py extension is compiled with F2PY_REPORT_ON_ARRAY_COPY (see
fortran/meson.build): whenever f2py has to copy an argument (wrong order,
dtype or stride) it prints "copied an array" on stderr, and "created an
array from object" when it has to build one from a non-array.  The hot-path
calls run in a subprocess whose stderr is searched for those reports; a
control run passes a strided array straight to the compiled routine and must
produce one, which shows that the reports are switched on and caught.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("vdwsph._fortran")

REPORTS = ("copied an array", "created an array from object")

HOT_PATH = textwrap.dedent(
    """
    import numpy as np
    from vdwsph.backends import _checks as chk
    from vdwsph.backends.fortran_backend import FortranBackend
    from vdwsph.backends.pair_store import PairStore

    rng = np.random.default_rng(0)
    be = FortranBackend(threads=2)
    for dim in (2, 3):
        n = 150
        box = np.full(dim, 10.0)
        per = np.array([True, False, True][:dim])
        x = rng.uniform(0.0, 10.0, (n, dim))
        v = rng.normal(size=(n, dim))
        m = np.full(n, 0.4)
        for method in ("all_pairs", "cells"):
            offsets, nbrs = be.neighbours(chk.neighbour_inputs(x, box, per, 4.3, method))
        geo = (box, per, offsets, nbrs)
        dens = chk.density_inputs(x, m, *geo, 2.0, 4.0, True, True)
        rho, rho_l, grad_l, lap_l = be.densities(dens)
        T = rng.uniform(0.5, 1.0, n)
        grad_v, grad_T = be.gradients(chk.gradient_inputs(x, v, m, rho, T, *geo, 2.0,
                                                          True, True))
        tau = grad_v + grad_v.transpose(0, 2, 1)
        be.rates(chk.rate_inputs(x, v, m, rho, rho_l, rho * T, tau, -rho_l**2, grad_l,
                                 -grad_T, np.full(n, 2.0), *geo, 2.0, 4.0, 1.0, 2.0))
        be.rates(chk.rate_inputs(x, v, m, rho, rho_l, rho * T, None, None, None, None, None,
                                 *geo, 2.0, 4.0, 0.0, 0.0, "wendland_c2"))
        store = PairStore.for_list(n, int(offsets[-1]))  # the pair store's arrays too
        be.densities(dens, store=store)
        be.rates(chk.rate_inputs(x, v, m, rho, rho_l, rho * T, None, -rho_l**2, None, None,
                                 None, *geo, 2.0, 4.0, 0.0, 0.0), store=store)
        assert store.holds(x, nbrs, 2.0, 4.0, True)
        be.close_pairs(chk.close_pair_inputs(x, v, *geo, 1.0))
        be.shifts(chk.shift_inputs(x, m, *geo, 2.0, 0.05, kernel="wendland_c4"))
        be.kernel(np.linspace(0.0, 2.0, 11), 2.0, dim)
    print("hot path done")
    """
)

# The same densities call as the backend makes, but with every other mass:
# a strided array that f2py must copy.
STRIDED = textwrap.dedent(
    """
    import numpy as np
    from vdwsph import _fortran
    from vdwsph.backends import _checks as chk
    from vdwsph.backends.fortran_backend import FortranBackend

    n = 40
    x = np.random.default_rng(1).uniform(0.0, 10.0, (n, 3))
    box = np.full(3, 10.0)
    per = np.ones(3, bool)
    offsets, nbrs = FortranBackend().neighbours(chk.neighbour_inputs(x, box, per, 4.3,
                                                                     "cells"))
    masses = np.full(2 * n, 0.4)[::2]
    rho = np.empty(n)
    _fortran.pairs.densities(x.T, masses, box, per.astype(np.int32), offsets, nbrs, 2.0, 4.0,
                             0, 0, rho, np.zeros(1), np.zeros((3, 1), order="F"), np.zeros(1),
                             0, np.zeros(1, np.int32), np.zeros(1, np.int32),
                             np.zeros((1, 4), order="F"), np.empty(4096), 1)
    print("strided done")
    """
)


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )


def test_hot_path_makes_no_copies() -> None:
    result = _run(HOT_PATH)
    assert result.returncode == 0, result.stderr
    assert "hot path done" in result.stdout
    found = [line for line in result.stderr.splitlines() if any(r in line for r in REPORTS)]
    assert not found, f"f2py copied arguments on the hot path: {found}"


def test_copy_report_is_caught() -> None:
    result = _run(STRIDED)
    assert result.returncode == 0, result.stderr
    assert "strided done" in result.stdout
    assert "copied an array" in result.stderr
