"""Work arrays kept between calls: results do not depend on what they held before.

The compiled passes reuse their accumulator slices, three-slot copies and
per-particle factors from one call to the next (docs/engine.md, "Work
arrays").  A call after others on larger or smaller systems, in 2D or 3D,
with other terms or another thread count, must give the bits of a first call;
so must a call after ``release_workspace``; and Python threads calling the
passes at the same time must not share them.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vdwsph import backends

COMPILED = [b for b in ("cython", "fortran") if b in backends.available()]


def _all_passes(be, cfg, threads: int) -> list[np.ndarray]:
    """Every output of the density, gradient and rate passes with every term on."""
    be.set_threads(threads)
    rho, rho_long, grad, lap = cfg.densities(be)
    grad_v, grad_T = cfg.gradients(be, rho)
    acc, dudt = cfg.rates(be, rho, rho_long)
    return [rho, rho_long, grad, lap, grad_v, grad_T, acc, dudt]


def _same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f"output {k} differs"


@pytest.fixture
def restore_threads():
    saved = {name: backends.get(name).get_threads() for name in COMPILED}
    yield
    for name, threads in saved.items():
        backends.get(name).set_threads(threads)


@pytest.mark.parametrize("backend", COMPILED)
def test_a_pass_after_other_systems_gives_the_bits_of_a_first_call(
        backend, make_config, restore_threads) -> None:
    be = backends.get(backend)
    target = make_config(3, walls=1, seed=4, n=260)
    target = target.listed(be)
    be.release_workspace()
    first = {t: _all_passes(be, target, t) for t in (1, 2)}
    # Larger and smaller systems, 2D, other flags: the kept arrays grow, are
    # read at other shapes and hold other sums.
    for dim, n in ((3, 700), (2, 90), (2, 400)):
        other = make_config(dim, walls=0, seed=n, n=n).listed(be)
        _all_passes(be, other, 2)
        other.densities(be, long_range=False, square_gradient=False)
        other.gradients(be, other.m, velocity=True, temperature=False)
        for t in (2, 1):
            _same_bits(_all_passes(be, target, t), first[t])
    be.release_workspace()
    _same_bits(_all_passes(be, target, 2), first[2])


@pytest.mark.parametrize("backend", COMPILED)
def test_python_threads_calling_the_passes_at_once_get_their_own_results(
        backend, make_config, restore_threads) -> None:
    be = backends.get(backend)
    be.set_threads(2)
    configs = [make_config(3, walls=w, seed=w, n=n).listed(be) for w, n in ((0, 500), (2, 150))]
    serial = [_all_passes(be, c, 2) for c in configs]
    failures: list[str] = []

    def work(k: int) -> None:
        try:
            for _ in range(15):
                _same_bits(_all_passes(be, configs[k], 2), serial[k])
        except AssertionError as exc:  # pragma: no cover - reported below
            failures.append(f"thread {k}: {exc}")

    workers = [threading.Thread(target=work, args=(k,)) for k in range(len(configs))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert not failures, failures


@pytest.mark.parametrize("name", backends.NAMES)
def test_every_backend_can_release_its_workspace(name) -> None:
    if name not in backends.available():
        pytest.skip(f"backend {name} is not built")
    assert backends.get(name).release_workspace() is None
