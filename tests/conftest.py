"""Shared fixtures of the engine tests: backend instances, configurations, one dense reference.

- ``instance`` runs a test once per backend instance of the contract (the
  NumPy reference, and each compiled backend on 1 and 2 threads);
  ``backend`` once per importable backend, ``compiled`` once per compiled
  one (skipped when none is built), ``reference`` is the NumPy backend.  The
  last three are :class:`Positional` wrappers: they take the argument lists
  of the formulas in docs/engine.md and build the checked input dataclasses.
- ``make_config`` builds a seeded random configuration carrying every input
  of the pair passes; :data:`GEOMETRIES` are its 2D/3D, periodic/walled
  shapes, and :data:`KERNELS` the kernels.
- :class:`Dense` is THE reference of the pair passes: every pair of the
  configuration (O(N^2), no neighbour list), one particle at a time, written
  for reading, not for speed.
- :func:`pairwise` picks cases from a table of factors so that every two
  levels of every two factors meet in some case.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from vdwsph import backends, kernels, terms
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend

BACKENDS = backends.available()
COMPILED = [name for name in BACKENDS if name != "numpy"]
INSTANCES = [("numpy", 1)] + [(name, t) for name in COMPILED for t in (1, 2)]
INSTANCE_IDS = [f"{name}-{t}t" for name, t in INSTANCES]

GEOMETRIES = [(2, 0), (2, 1), (3, 0), (3, 1)]  # (dimension, number of wall axes)
GEOMETRY_IDS = [f"{d}d-{'walls' if w else 'periodic'}" for d, w in GEOMETRIES]
KERNELS = kernels.KERNELS

RATE_ARGS = (
    "x", "v", "m", "rho", "rho_long", "p_short", "tau_short", "p_long", "tau_long_root",
    "heat_flux", "sound_speed", "box", "periodic", "offsets", "nbrs", "h", "H",
    "av_alpha", "av_beta",
)
"""The positional arguments of ``rate_inputs``; the other pair coefficients go by name."""

COEFFICIENT_VALUES: dict[str, float] = {"av_alpha": 0.7, "av_beta": 1.3}
"""The value of each pair coefficient (vdwsph.terms.pair_coefficients) where the contract
switches its term on; :meth:`Dense.rates` holds each term's formula."""
assert set(COEFFICIENT_VALUES) == set(terms.PAIR_SLOTS), "a pair coefficient without a test value"
OTHER_COEFFICIENTS = {k: v for k, v in COEFFICIENT_VALUES.items() if k not in RATE_ARGS}


# ---------------------------------------------------------------- backends


class Positional:
    """A backend instance called with positional argument lists (docs/engine.md's formulas).

    ``neighbours``, ``densities``, ``gradients``, ``rates`` and ``close_pairs``
    build the input dataclass of :mod:`vdwsph.backends._checks` from the
    arguments and call the instance; everything else is the instance's own.
    """

    def __init__(self, instance: Backend) -> None:
        self.instance = instance

    def __getattr__(self, name: str):
        return getattr(self.instance, name)

    def __repr__(self) -> str:
        return repr(self.instance)

    def neighbours(self, x, box, periodic, cutoff, method):
        return self.instance.neighbours(chk.neighbour_inputs(x, box, periodic, cutoff, method))

    def densities(self, x, m, box, periodic, offsets, nbrs, h, H, long_range,
                  square_gradient, store=None, kernel=0):
        return self.instance.densities(chk.density_inputs(
            x, m, box, periodic, offsets, nbrs, h, H, long_range, square_gradient,
            kernel=kernel), store=store)

    def gradients(self, x, v, m, rho, T, box, periodic, offsets, nbrs, h, velocity,
                  temperature, kernel=0):
        return self.instance.gradients(chk.gradient_inputs(
            x, v, m, rho, T, box, periodic, offsets, nbrs, h, velocity, temperature,
            kernel=kernel))

    def rates(self, *args, store=None, kernel=0):
        return self.instance.rates(chk.rate_inputs(*args, kernel=kernel), store=store)

    def close_pairs(self, x, v, box, periodic, offsets, nbrs, distance):
        return self.instance.close_pairs(chk.close_pair_inputs(
            x, v, box, periodic, offsets, nbrs, distance))


def positional(name: str, threads: int = 1) -> Positional:
    """A new instance of backend ``name``, called positionally."""
    return Positional(backends.create(name, threads=threads))


@pytest.fixture(params=INSTANCES, ids=INSTANCE_IDS)
def instance(request: pytest.FixtureRequest) -> Backend:
    """Each backend instance of the contract: NumPy, and each compiled one on 1 and 2 threads."""
    name, threads = request.param
    return backends.create(name, threads=threads)


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> Positional:
    """Each importable backend in turn (one thread), called positionally."""
    return positional(request.param)


@pytest.fixture(params=COMPILED)
def compiled(request: pytest.FixtureRequest) -> Positional:
    """Each compiled backend in turn (none built: the test is skipped)."""
    return positional(request.param)


@pytest.fixture
def reference() -> Positional:
    """The NumPy reference backend."""
    return positional("numpy")


# ---------------------------------------------------------------- configurations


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
    av_alpha: float = COEFFICIENT_VALUES["av_alpha"]
    av_beta: float = COEFFICIENT_VALUES["av_beta"]
    coefficients: Mapping[str, float] = field(default_factory=lambda: dict(OTHER_COEFFICIENTS))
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

    def listed(self, be, method: str = "cells", cutoff: float | None = None) -> Config:
        """A copy carrying ``be``'s neighbour list (radius ``cutoff``, default H + skin)."""
        radius = self.cutoff if cutoff is None else cutoff
        be = be if isinstance(be, Positional) else Positional(be)
        offsets, nbrs = be.neighbours(self.x, self.box, self.periodic, radius, method)
        return replace(self, offsets=offsets, nbrs=nbrs)

    # The input dataclasses of the passes, every optional term on unless switched off.

    def density_inputs(self, long_range: bool = True, square_gradient: bool = True,
                       kernel: int | str = 0) -> chk.DensityInputs:
        return chk.density_inputs(self.x, self.m, self.box, self.periodic, self.offsets,
                                  self.nbrs, self.h, self.H, long_range, square_gradient,
                                  kernel=kernel)

    def gradient_inputs(self, rho: np.ndarray, velocity: bool = True, temperature: bool = True,
                        kernel: int | str = 0) -> chk.GradientInputs:
        return chk.gradient_inputs(self.x, self.v, self.m, rho, self.T, self.box,
                                   self.periodic, self.offsets, self.nbrs, self.h, velocity,
                                   temperature, kernel=kernel)

    def rate_inputs(self, rho: np.ndarray, rho_long: np.ndarray) -> dict[str, object]:
        """Every argument of ``rates`` by name, with every optional term switched on."""
        names = (set(RATE_ARGS) | {"coefficients"}) - {"rho", "rho_long"}
        args = {name: getattr(self, name) for name in names}
        args.update(rho=rho, rho_long=rho_long)
        return args

    def rate_dataclass(self, rho: np.ndarray, rho_long: np.ndarray, kernel: int | str = 0,
                       **changes) -> chk.RateInputs:
        args = self.rate_inputs(rho, rho_long)
        unknown = set(changes) - set(args)
        assert not unknown, f"not arguments of rates: {unknown}"
        args.update(changes)
        return chk.rate_inputs(*(args[name] for name in RATE_ARGS), kernel=kernel,
                               coefficients=args["coefficients"])

    # The passes of a backend (an instance or a Positional wrapper).

    def densities(self, be, long_range: bool = True, square_gradient: bool = True,
                  kernel: int | str = 0):
        return _instance(be).densities(self.density_inputs(long_range, square_gradient, kernel))

    def gradients(self, be, rho: np.ndarray, velocity: bool = True, temperature: bool = True,
                  kernel: int | str = 0):
        return _instance(be).gradients(self.gradient_inputs(rho, velocity, temperature, kernel))

    def rates(self, be, rho: np.ndarray, rho_long: np.ndarray, kernel: int | str = 0,
              store=None, **changes):
        """``be.rates`` with every term on, except for the arguments given in ``changes``."""
        return _instance(be).rates(self.rate_dataclass(rho, rho_long, kernel, **changes),
                                   store=store)


def _instance(be) -> Backend:
    return be.instance if isinstance(be, Positional) else be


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


# ---------------------------------------------------------------- the dense reference


class Dense:
    """Every pass by summing over every pair of ``cfg`` (minimum image, no neighbour list).

    One particle at a time, vectorised over its partners j; the formulas are
    those of docs/engine.md, written out without the helpers the backends
    share.  ``kernel`` is a kernel id or name.
    """

    def __init__(self, cfg: Config, kernel: int | str = 0) -> None:
        self.cfg = cfg
        self.kid = kernels.kernel_id(kernel)

    def _partners(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every j != i with dx = x_i - x_j (nearest image) and r = |dx|."""
        c = self.cfg
        j = np.delete(np.arange(c.n), i)
        dx = c.x[i] - c.x[j]
        for a in range(c.dim):
            if c.periodic[a]:
                dx[:, a] -= c.box[a] * np.rint(dx[:, a] / c.box[a])
        return j, dx, np.sqrt((dx * dx).sum(axis=1))

    def W(self, r, h):
        return kernels.value(r, h, self.cfg.dim, self.kid)

    def grad_W(self, dx, r, h):
        """grad_i W(r_ij, h) = (dW/dr) dx / r."""
        return kernels.grad_factor(r, h, self.cfg.dim, self.kid)[:, None] * dx

    def pairs(self, cutoff: float) -> np.ndarray:
        """Every pair (i, j), i < j, closer than ``cutoff``, sorted by i then j."""
        found = []
        for i in range(self.cfg.n):
            j, _, r = self._partners(i)
            keep = (j > i) & (r * r < cutoff * cutoff)
            found += [(i, k) for k in j[keep]]
        return np.array(found, dtype=np.int64).reshape(-1, 2)

    def densities(self, long_range: bool = True, square_gradient: bool = True):
        c, dim = self.cfg, self.cfg.dim
        rho = np.empty(c.n)
        rho_long = np.empty(c.n) if long_range else None
        grad = np.empty((c.n, dim)) if square_gradient else None
        lap = np.empty(c.n) if square_gradient else None
        for i in range(c.n):
            j, dx, r = self._partners(i)
            mj = c.m[j]
            rho[i] = c.m[i] * self.W(0.0, c.h) + (mj * self.W(r, c.h)).sum()
            if long_range:
                rho_long[i] = c.m[i] * self.W(0.0, c.H) + (mj * self.W(r, c.H)).sum()
            if square_gradient:
                grad[i] = (mj[:, None] * self.grad_W(dx, r, c.H)).sum(axis=0)
                lap[i] = (c.m[i] * kernels.laplacian(0.0, c.H, dim, self.kid)
                          + (mj * kernels.laplacian(r, c.H, dim, self.kid)).sum())
        return rho, rho_long, grad, lap

    def gradients(self, rho: np.ndarray, velocity: bool = True, temperature: bool = True):
        c, dim = self.cfg, self.cfg.dim
        if not (velocity or temperature):
            return None, None
        grad_v = np.empty((c.n, dim, dim)) if velocity else None
        grad_T = np.empty((c.n, dim)) if temperature else None
        for i in range(c.n):
            j, dx, r = self._partners(i)
            g = self.grad_W(dx, r, c.h)
            if velocity:
                dv = c.v[j] - c.v[i]
                grad_v[i] = np.einsum("p,pa,pb->ab", c.m[j], g, dv) / rho[i]
            if temperature:
                grad_T[i] = ((c.m[j] / rho[j] * (c.T[j] - c.T[i]))[:, None] * g).sum(axis=0)
        return grad_v, grad_T

    def rates(self, rho: np.ndarray, rho_long: np.ndarray, **changes):
        """acc and du/dt with every term on, except for the arguments given in ``changes``."""
        c, dim = self.cfg, self.cfg.dim
        a = c.rate_inputs(rho, rho_long)
        a.update(changes)
        acc, dudt = np.zeros((c.n, dim)), np.zeros(c.n)
        tau_s, w = a["tau_short"], a["tau_long_root"]
        tau_l = None if w is None else np.einsum("ia,ib->iab", w, w)
        for i in range(c.n):
            j, dx, r = self._partners(i)
            vij = c.v[i] - c.v[j]
            # short scale: pressure, tensor, artificial viscosity, heat
            g = self.grad_W(dx, r, c.h)
            f = self._force(i, j, g, rho, a["p_short"], tau_s)
            if a["av_alpha"] > 0 or a["av_beta"] > 0:
                vdx = (vij * dx).sum(axis=1)
                mu = np.where(vdx < 0, c.h * vdx / (r * r + 0.01 * c.h * c.h), 0.0)
                pi = a["av_beta"] * mu * mu
                if a["av_alpha"] > 0:
                    cbar = 0.5 * (a["sound_speed"][i] + a["sound_speed"][j])
                    pi = pi - a["av_alpha"] * cbar * mu
                f = f + (pi / (0.5 * (rho[i] + rho[j])))[:, None] * g
            # (the other terms of the coefficient block, a["coefficients"], add theirs here)
            e = 0.5 * (vij * f).sum(axis=1)
            if a["heat_flux"] is not None:
                J = a["heat_flux"]
                s = ((J[i] / rho[i] ** 2 + J[j] / rho[j, None] ** 2) * g).sum(axis=1)
                e = e - s
            acc[i] -= (c.m[j][:, None] * f).sum(axis=0)
            dudt[i] += (c.m[j] * e).sum()
            # long scale
            if a["p_long"] is not None:
                g = self.grad_W(dx, r, c.H)
                f = self._force(i, j, g, rho_long, a["p_long"], tau_l)
                acc[i] -= (c.m[j][:, None] * f).sum(axis=0)
                dudt[i] += (c.m[j] * 0.5 * (vij * f).sum(axis=1)).sum()
        return acc, dudt

    @staticmethod
    def _force(i, j, g, rho, p, tau):
        """(p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2) g for each partner."""
        f = (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2)[:, None] * g
        if tau is not None:
            t = tau[i] / rho[i] ** 2 + tau[j] / (rho[j] ** 2)[:, None, None]
            f = f + np.einsum("pab,pb->pa", t, g)
        return f

    def close_pairs(self, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """Pairs i < j closer than ``distance`` that approach, sorted by i then j."""
        c = self.cfg
        found = []
        for i in range(c.n):
            j, dx, r = self._partners(i)
            vdx = ((c.v[i] - c.v[j]) * dx).sum(axis=1)
            keep = (j > i) & (r * r < distance * distance) & (vdx < 0)
            found += [(i, k) for k in j[keep]]
        pairs = np.array(found, dtype=np.int64).reshape(-1, 2)
        return pairs[:, 0], pairs[:, 1]


# ---------------------------------------------------------------- pairwise cases


def pairwise(factors: dict[str, Sequence], extra: Sequence[dict] = ()) -> list[dict]:
    """Cases (dicts factor -> level) covering every pair of levels of every two factors.

    Greedy: each new case is the full combination that covers the most pairs
    not yet covered (the first such in product order, so the list is the
    same on every run).  ``extra`` cases (e.g. all terms on, all off) come
    first and count towards the cover.
    """
    names = list(factors)
    levels = [range(len(factors[k])) for k in names]
    pairs_of = list(itertools.combinations(range(len(names)), 2))

    def covers(combo):
        return {(a, combo[a], b, combo[b]) for a, b in pairs_of}

    todo = {(a, x, b, y) for a, b in pairs_of for x in levels[a] for y in levels[b]}
    chosen = []
    for case in extra:
        combo = tuple(list(factors[k]).index(case[k]) for k in names)
        chosen.append(combo)
        todo -= covers(combo)
    every = list(itertools.product(*levels))
    while todo:
        best = max(every, key=lambda combo: len(covers(combo) & todo))
        chosen.append(best)
        todo -= covers(best)
    return [{k: factors[k][combo[n]] for n, k in enumerate(names)} for combo in chosen]


def case_id(case: dict) -> str:
    return "-".join(str(v) for v in case.values())


# ---------------------------------------------------------------- comparisons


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
