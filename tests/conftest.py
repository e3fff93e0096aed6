"""Shared fixtures for the engine tests: the backends, random configurations, comparisons.

``backend`` runs a test once per importable backend, ``compiled`` once per
backend other than the NumPy reference (such tests are skipped when none is
built), ``reference`` is the NumPy backend.  ``make_config`` builds a seeded
random particle configuration carrying everything the pair passes take, and
calls the passes with the argument order of docs/engine.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from types import ModuleType

import numpy as np
import pytest

from vdwsph import backends

BACKENDS = backends.available()
COMPILED = [name for name in BACKENDS if name != "numpy"]

RATE_ARGS = (
    "x", "v", "m", "rho", "rho_long", "p_short", "tau_short", "p_long", "tau_long_root",
    "heat_flux", "sound_speed", "box", "periodic", "offsets", "nbrs", "h", "H",
    "av_alpha", "av_beta",
)


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> ModuleType:
    """Each importable backend in turn."""
    return backends.get(request.param)


@pytest.fixture(params=COMPILED)
def compiled(request: pytest.FixtureRequest) -> ModuleType:
    """Each compiled backend in turn (none yet: the test is skipped)."""
    return backends.get(request.param)


@pytest.fixture
def reference() -> ModuleType:
    """The NumPy reference backend."""
    return backends.get("numpy")


@dataclass(frozen=True)
class Config:
    """A particle configuration with arbitrary per-particle fields for every pass input.

    The fields are not physically consistent with each other on purpose:
    the pair sums must agree between backends, and conserve momentum and
    energy, for any inputs.  ``offsets``/``nbrs`` are set by :meth:`listed`.
    """

    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    box: np.ndarray
    periodic: np.ndarray
    T: np.ndarray
    p_short: np.ndarray
    p_long: np.ndarray
    tau_short: np.ndarray
    tau_long_root: np.ndarray
    heat_flux: np.ndarray
    sound_speed: np.ndarray
    h: float = 1.1
    H: float = 2.2
    skin: float = 0.25
    av_alpha: float = 0.7
    av_beta: float = 1.3
    offsets: np.ndarray | None = None
    nbrs: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @property
    def cutoff(self) -> float:
        return self.H + self.skin

    def listed(self, be: ModuleType, method: str = "cells", cutoff: float | None = None) -> Config:
        """A copy carrying ``be``'s neighbour list (radius ``cutoff``, default H + skin)."""
        radius = self.cutoff if cutoff is None else cutoff
        offsets, nbrs = be.neighbours(self.x, self.box, self.periodic, radius, method)
        return replace(self, offsets=offsets, nbrs=nbrs)

    def densities(self, be: ModuleType, long_range: bool = True, square_gradient: bool = True):
        return be.densities(
            self.x, self.m, self.box, self.periodic, self.offsets, self.nbrs,
            self.h, self.H, long_range, square_gradient,
        )

    def gradients(self, be: ModuleType, rho: np.ndarray, velocity: bool = True,
                  temperature: bool = True):
        return be.gradients(
            self.x, self.v, self.m, rho, self.T, self.box, self.periodic, self.offsets,
            self.nbrs, self.h, velocity, temperature,
        )

    def rate_inputs(self, rho: np.ndarray, rho_long: np.ndarray) -> dict[str, object]:
        """Every argument of ``rates`` by name, with every optional term switched on."""
        names = set(RATE_ARGS) - {"rho", "rho_long"}
        args = {name: getattr(self, name) for name in names}
        args.update(rho=rho, rho_long=rho_long)
        return args

    def rates(self, be: ModuleType, rho: np.ndarray, rho_long: np.ndarray, **changes):
        """``be.rates`` with every term on, except for the arguments given in ``changes``."""
        args = self.rate_inputs(rho, rho_long)
        unknown = set(changes) - set(args)
        assert not unknown, f"not arguments of rates: {unknown}"
        args.update(changes)
        return be.rates(*(args[name] for name in RATE_ARGS))


def _symmetric(rng: np.random.Generator, n: int, dim: int, scale: float) -> np.ndarray:
    a = rng.normal(0.0, scale, (n, dim, dim))
    return 0.5 * (a + a.transpose(0, 2, 1))


def random_config(dim: int, walls: int = 0, seed: int = 0, n: int = 300,
                  density: float = 0.7) -> Config:
    """Uniform random positions at mass density ``density``, masses 0.3-0.9.

    The last ``walls`` axes are walls, the others periodic.  A tenth of the
    particles are pushed against the faces of each axis, so that pairs
    straddle the periodic boundaries and particles sit on the walls (a few
    exactly at 0 and L).
    """
    rng = np.random.default_rng([dim, walls, seed])
    m = rng.uniform(0.3, 0.9, n)
    aspect = np.array([1.0, 0.85, 1.15])[:dim]
    side = (m.sum() / density / aspect.prod()) ** (1.0 / dim)
    box = side * aspect
    periodic = np.arange(dim) < dim - walls
    x = rng.uniform(0.0, 1.0, (n, dim)) * box
    for a in range(dim):
        face = rng.choice(n, n // 10, replace=False)
        gap = rng.uniform(0.0, 0.05, face.size)
        low = rng.random(face.size) < 0.5
        x[face, a] = np.where(low, gap, box[a] - gap - 1e-9)
        if not periodic[a]:
            x[face[:2], a] = (0.0, box[a])
    return Config(
        x=x,
        v=rng.normal(0.0, 1.0, (n, dim)),
        m=m,
        box=box,
        periodic=periodic,
        T=rng.uniform(0.4, 1.6, n),
        p_short=rng.uniform(0.5, 5.0, n),
        p_long=-rng.uniform(1.0, 10.0, n),
        tau_short=_symmetric(rng, n, dim, 1.0),
        tau_long_root=rng.normal(0.0, 1.5, (n, dim)),
        heat_flux=rng.normal(0.0, 2.0, (n, dim)),
        sound_speed=rng.uniform(1.0, 3.0, n),
    )


@pytest.fixture
def make_config() -> Callable[..., Config]:
    """The factory :func:`random_config`."""
    return random_config


def agree(a: np.ndarray | None, b: np.ndarray | None, rtol: float = 1e-12) -> None:
    """``a`` equals the reference ``b`` to ``rtol`` relative to the largest entry of ``b``."""
    if b is None or a is None:
        assert a is None and b is None, "one result is None and the other is not"
        return
    assert a.shape == b.shape, f"shapes differ: {a.shape} vs {b.shape}"
    err = float(np.max(np.abs(a - b), initial=0.0))
    scale = float(np.max(np.abs(b), initial=0.0))
    assert err <= rtol * scale + np.finfo(float).tiny, (
        f"max |a - b| = {err:.3e} exceeds {rtol:g} * max|b| = {rtol * scale:.3e}"
    )


@pytest.fixture
def assert_agree() -> Callable[..., None]:
    """The comparison :func:`agree`: max|a - b| <= rtol max|b| (+ tiny), None only with None."""
    return agree
