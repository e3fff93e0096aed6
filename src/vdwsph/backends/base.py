"""The backend interface: one object per backend instance, holding its threads and work arrays.

A backend computes every pass of a step (docs/engine.md): the neighbour
search, the pair passes (densities, gradients, rates, close pairs; the
particle-shifting pass, shifts, of :mod:`vdwsph.shifting`) and the
per-particle passes (EOS, pressure parts, kicks and drift, boundaries, hard
collisions).  It keeps no state at module level: two backends, of one kind
or of two, with different thread counts, live side by side in one process
and in threads of one process, and each gives the results it gives alone.

Pair passes take their arguments as the checked input dataclasses of
:mod:`vdwsph.backends._checks` (built with ``density_inputs`` and friends,
which raise the same errors for every backend) instead of long positional
lists.  Each dataclass carries the kernel id of the pass.

Make a backend with :func:`vdwsph.backends.create`; ``NumpyBackend`` is the
readable reference every other backend is tested against.
"""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph.backends import _checks as chk
from vdwsph.backends.pair_store import PairStore

__all__ = ["Backend", "Densities", "Shifts"]

Array = NDArray[np.float64]


class Densities(NamedTuple):
    """What the density pass returns; entries not asked for are ``None``."""

    rho: Array
    rho_long: Array | None
    grad_rho_long: Array | None
    lap_rho_long: Array | None


class Shifts(NamedTuple):
    """What the particle-shifting pass returns (:mod:`vdwsph.shifting`)."""

    dr: Array
    """Displacements (N, d) of one application."""
    switch: Array
    """The switch w_i (N,) in [0, 1]: 1 in the bulk liquid, 0 in interfaces and vapour."""


class Backend(abc.ABC):
    """One instance of a backend: its thread count and its reusable work arrays.

    Args:
        threads: OpenMP threads of the compiled passes (>= 1; the NumPy
            backend accepts any count and runs on one).
    """

    name: ClassVar[str] = ""
    compiled: ClassVar[bool] = False

    def __init__(self, threads: int = 1) -> None:
        self._threads = chk.check_threads(threads)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(threads={self.threads})"

    @property
    def threads(self) -> int:
        """Threads this instance runs its passes on."""
        return self._threads

    @threads.setter
    def threads(self, n: int) -> None:
        self._threads = chk.check_threads(n)

    def release_workspace(self) -> None:  # noqa: B027 (a no-op unless a backend keeps arrays)
        """Free the work arrays this instance keeps between calls."""

    # ------------------------------------------------------------ pair passes

    @abc.abstractmethod
    def kernel(self, r: ArrayLike, h: float, dim: int, kind: int | str = 0
               ) -> tuple[Array, Array]:
        """Kernel W(r, h) and dW/dr of kernel ``kind`` in ``dim`` dimensions."""

    @abc.abstractmethod
    def neighbours(self, a: chk.NeighbourInputs
                   ) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """CSR half list (offsets, nbrs) of the pairs closer than ``a.cutoff``."""

    @abc.abstractmethod
    def max_displacement2(self, x: Array, x_ref: Array, box: Array) -> float:
        """Largest squared displacement of a particle since ``x_ref`` (unwrapped)."""

    @abc.abstractmethod
    def densities(self, a: chk.DensityInputs, store: PairStore | None = None) -> Densities:
        """Summation densities of both scales and the long density's derivatives."""

    @abc.abstractmethod
    def gradients(self, a: chk.GradientInputs) -> tuple[Array | None, Array | None]:
        """Velocity gradient (N, d, d) and temperature gradient (N, d), as asked for."""

    @abc.abstractmethod
    def rates(self, a: chk.RateInputs, store: PairStore | None = None
              ) -> tuple[Array, Array]:
        """Acceleration (N, d) and du/dt (N,) from the pair sums of both scales."""

    @abc.abstractmethod
    def close_pairs(self, a: chk.ClosePairInputs
                    ) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
        """Listed pairs closer than ``a.distance`` that approach, in list order."""

    @abc.abstractmethod
    def shifts(self, a: chk.ShiftInputs) -> Shifts:
        """Particle-shifting displacements and switch over the listed pairs within ``a.h``.

        The formulas are those of :mod:`vdwsph.shifting`; the list must hold
        every pair closer than ``a.h`` (pairs beyond it are skipped).
        """

    # ------------------------------------------------------ per-particle passes
    # Signatures as today's vdwsph.eos.update / pressure_parts and the
    # vdwsph._advance / vdwsph._collide loops, without the thread argument.

    @abc.abstractmethod
    def eos(self, rho: Array, rho_long: Array, u: Array, a: float, b: float, k_b: float,
            c_v: float):  # -> vdwsph.eos.EOSState
        """Temperature, pressures and signal speed per particle (vdwsph.eos.update)."""

    @abc.abstractmethod
    def pressure_parts(self, p_rep: Array, p_coh: Array | None, rho_long: Array,
                       grad_v: Array | None, grad_long: Array | None,
                       lap_long: Array | None, eta: float, eta_v: float, M: float,
                       long_range: bool
                       ) -> tuple[Array, Array | None, Array | None, Array | None]:
        """Scalar and tensor parts of both pressures (vdwsph.eos.pressure_parts)."""

    @abc.abstractmethod
    def boundaries(self, x: Array, v: Array, box: Array, periodic: NDArray[np.bool_]) -> int:
        """Wrap periodic axes, reflect at walls, in place; first escaped flat index or -1."""

    @abc.abstractmethod
    def first_nonfinite(self, acc: Array, dudt: Array) -> int:
        """First particle with a non-finite rate, or -1."""

    @abc.abstractmethod
    def drift_step(self, x: Array, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
                   box: Array, periodic: NDArray[np.bool_], x_new: Array, v_new: Array,
                   u_new: Array, v_pred: Array, u_pred: Array) -> int:
        """Kick-drift-kick's half kick, drift, boundaries and predictor (one pass)."""

    @abc.abstractmethod
    def kick(self, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
             v_out: Array, u_out: Array) -> None:
        """v_out = v + dt acc, u_out = u + dt dudt."""

    @abc.abstractmethod
    def end_step(self, x_new: Array, v_new: Array, u_new: Array, acc: Array, dudt: Array,
                 half: float, x: Array, v: Array, u: Array) -> None:
        """x = x_new and the closing half kick, into the state's own arrays."""

    @abc.abstractmethod
    def bounce(self, x: Array, v: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
               i: NDArray[np.int32], j: NDArray[np.int32]
               ) -> tuple[NDArray[np.int32], Array, Array]:
        """Elastic bounce of pairs (i[k], j[k]) in order, v in place.

        Returns the indices k of the pairs that bounced, their minimum-image
        r_ij and the momentum each gave to i."""
