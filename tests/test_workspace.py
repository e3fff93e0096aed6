"""Work arrays kept between calls: results do not depend on what they held before.

A compiled backend instance keeps the work arrays of its pair passes
(accumulator slices, three-slot copies, per-particle factors) from one call
to the next (docs/engine.md, "Work arrays"); they belong to the instance,
not to the compiled module.  A call after others on larger or smaller
systems, in 2D or 3D, with other terms or another thread count, must give
the bits of a first call; so must a call after ``release_workspace``; and
Python threads calling one instance's passes at the same time must not
share them.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vdwsph.backends import _checks as chk

fortran = pytest.importorskip("vdwsph.backends.fortran_backend")

H, HL = 2.0, 4.0


class System:
    """Random particles and fields in a box with walls on the first ``walls`` axes."""

    def __init__(self, dim: int, n: int, seed: int, walls: int = 0) -> None:
        rng = np.random.default_rng(seed)
        side = (n / (0.6 if dim == 2 else 0.25)) ** (1.0 / dim)
        self.box = np.full(dim, max(side, 2.0 * (HL + 0.5)))
        self.per = np.arange(dim) >= walls
        self.x = rng.uniform(0.0, 1.0, (n, dim)) * self.box
        self.v = rng.normal(size=(n, dim))
        self.m = rng.uniform(0.3, 0.5, n)
        self.T = rng.uniform(0.4, 1.2, n)
        self.p = rng.normal(size=n)
        self.p_long = rng.normal(size=n)
        self.tau = rng.normal(size=(n, dim, dim))
        self.root = rng.normal(size=(n, dim))
        self.heat = rng.normal(size=(n, dim))
        self.c = rng.uniform(1.0, 3.0, n)
        self.offsets = self.nbrs = None

    def listed(self, be) -> System:
        offsets, nbrs = be.neighbours(chk.neighbour_inputs(self.x, self.box, self.per,
                                                           HL + 0.5, "cells"))
        self.offsets, self.nbrs = offsets.copy(), nbrs.copy()
        return self

    def densities(self, be, long_range: bool = True, square_gradient: bool = True):
        return be.densities(chk.density_inputs(self.x, self.m, self.box, self.per,
                                               self.offsets, self.nbrs, H, HL, long_range,
                                               square_gradient))

    def gradients(self, be, rho, velocity: bool = True, temperature: bool = True):
        return be.gradients(chk.gradient_inputs(self.x, self.v, self.m, rho, self.T, self.box,
                                                self.per, self.offsets, self.nbrs, H,
                                                velocity, temperature))

    def rates(self, be, rho, rho_long):
        return be.rates(chk.rate_inputs(self.x, self.v, self.m, rho, rho_long, self.p,
                                        self.tau, self.p_long, self.root, self.heat, self.c,
                                        self.box, self.per, self.offsets, self.nbrs, H, HL,
                                        0.7, 1.3))


COMPILED = [fortran.FortranBackend]


def _all_passes(be, s: System) -> list[np.ndarray]:
    """Every output of the density, gradient and rate passes with every term on."""
    rho, rho_long, grad, lap = s.densities(be)
    grad_v, grad_T = s.gradients(be, rho)
    acc, dudt = s.rates(be, rho, rho_long)
    return [rho, rho_long, grad, lap, grad_v, grad_T, acc, dudt]


def _same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f"output {k} differs"


@pytest.mark.parametrize("cls", COMPILED)
def test_a_pass_after_other_systems_gives_the_bits_of_a_first_call(cls) -> None:
    be = cls()
    target = System(3, 260, seed=4, walls=1).listed(be)
    first = {}
    for t in (1, 2):
        be.threads = t
        be.release_workspace()
        first[t] = _all_passes(be, target)
    # Larger and smaller systems, 2D, other flags: the kept arrays grow, are
    # read at other shapes and hold other sums.
    for dim, n in ((3, 700), (2, 90), (2, 400)):
        other = System(dim, n, seed=n).listed(be)
        be.threads = 2
        _all_passes(be, other)
        other.densities(be, long_range=False, square_gradient=False)
        other.gradients(be, other.m, velocity=True, temperature=False)
        for t in (2, 1):
            be.threads = t
            _same_bits(_all_passes(be, target), first[t])
    be.release_workspace()
    be.threads = 2
    _same_bits(_all_passes(be, target), first[2])


@pytest.mark.parametrize("cls", COMPILED)
def test_the_work_array_grows_to_the_largest_call_and_is_the_instance_s(cls) -> None:
    be, other = cls(threads=2), cls(threads=1)
    small = System(3, 100, seed=1).listed(be)
    large = System(3, 600, seed=2).listed(be)
    _all_passes(be, small)
    size = be.work_size
    _all_passes(be, large)
    grown = be.work_size
    assert grown > size
    _all_passes(be, small)
    assert be.work_size == grown  # kept, not shrunk
    assert other.work_size == 1  # untouched by the other instance's calls
    be.release_workspace()
    assert be.work_size == 1


@pytest.mark.parametrize("cls", COMPILED)
def test_python_threads_calling_one_instance_at_once_get_their_own_results(cls) -> None:
    be = cls(threads=2)
    configs = [System(3, n, seed=w, walls=w).listed(be) for w, n in ((0, 500), (2, 150))]
    serial = [_all_passes(be, c) for c in configs]
    failures: list[str] = []

    def work(k: int) -> None:
        try:
            for _ in range(15):
                _same_bits(_all_passes(be, configs[k]), serial[k])
        except AssertionError as exc:  # pragma: no cover - reported below
            failures.append(f"thread {k}: {exc}")

    workers = [threading.Thread(target=work, args=(k,)) for k in range(len(configs))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert not failures, failures
