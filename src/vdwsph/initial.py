"""Initial particle states for a scene (scaled units).

``initial_state(scene)`` places the particles as ``scene.particles.init`` asks:

- ``lattice``: a simple cubic (2D: square) lattice filling the box, sites at
  (i + 1/2) L / n on each axis, then a seeded uniform jitter of +-jitter on
  every coordinate.  The jitter matters: a perfect lattice is an equilibrium
  that the spinodal instability cannot leave, so a quench stays uniform.
- ``random``: uniform positions drawn one by one, rejecting any closer than
  ``min_separation`` to an earlier one (minimum image on periodic axes).
- ``slab``: a liquid lattice in a slab normal to ``axis``, centred in the box,
  and a vapour lattice in the rest, split into two equal layers on either
  side so that no vapour site sits on the box face.  Transverse site counts
  are round(L / s) for the phase's spacing s = (m / rho)^(1/d); the number of
  liquid layers is rounded and the slab width then adjusted so the liquid
  density is exactly ``liquid_density``; the vapour density is met to the
  rounding of its layer count (see :class:`SlabLayout`).
- ``file``: positions, velocities and specific energies of a frame of an
  earlier run file; the run starts again at step 0, time 0.

With ``glass = true`` a lattice or slab scene keeps the lattice's particle
count per phase but places the particles of each phase region (the box; the
liquid slab and the vapour around it) at seeded random positions relaxed to a
uniform glass (:mod:`vdwsph.glass`), without jitter.

Velocities start at zero.  The specific internal energy is set from the
initial temperature, u = c_v T - a rho, which needs a density: the long
summation density rho_L is the one that enters T = (u + a rho_L) / c_v, but it
needs the engine.  By default rho is the mean density m N / V (lattice,
random) or the nominal phase density (slab), so the measured initial
temperatures differ from T by a (rho_L - rho) / c_v; a thermostat removes that
at the first step.  Pass ``density`` (a function of the state returning rho_L
per particle) to set u so that every particle starts exactly at T.

Random numbers come from ``numpy.random.default_rng(seed)``; periodic
coordinates are wrapped into [0, L).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from vdwsph.state import State

if TYPE_CHECKING:
    from vdwsph.scene import Scene

__all__ = [
    "initial_state",
    "lattice_shape",
    "lattice_positions",
    "random_positions",
    "SlabLayout",
    "slab_layout",
    "slab_positions",
]

Array = NDArray[np.float64]


def lattice_shape(
    box: Sequence[float], count: int | None = None, spacing: float | None = None
) -> tuple[int, ...]:
    """Sites per axis of a lattice filling ``box``, from a particle ``count`` or a ``spacing``.

    With a spacing, axis i holds round(L_i / spacing) sites (at least one).  With
    a count, the sites per axis must be proportional to the box lengths and
    multiply to exactly ``count``; otherwise ``ValueError`` suggests a spacing.
    """
    box = [float(length) for length in box]
    if (count is None) == (spacing is None):
        raise ValueError("give the lattice either a count or a spacing")
    if spacing is not None:
        if spacing <= 0:
            raise ValueError(f"lattice spacing must be positive, got {spacing}")
        return tuple(max(1, round(length / spacing)) for length in box)
    assert count is not None
    if count < 1:
        raise ValueError(f"particle count must be at least 1, got {count}")
    per_length = (count / math.prod(box)) ** (1 / len(box))
    shape = tuple(max(1, round(length * per_length)) for length in box)
    if math.prod(shape) != count:
        sides = " x ".join(f"{length:g}" for length in box)
        raise ValueError(
            f"{count} particles do not form a lattice filling the {sides} box (the sites per "
            "axis must be proportional to the box lengths, e.g. a perfect "
            f"{'square' if len(box) == 2 else 'cube'} for a square or cubic box); "
            f"give spacing = {1 / per_length:.4g} instead"
        )
    return shape


def _grid(origin: Sequence[float], extent: Sequence[float], shape: Sequence[int]) -> Array:
    """Sites (i + 1/2) extent / n from ``origin`` on each axis, shape (prod(shape), d)."""
    axes = [o + (np.arange(n) + 0.5) * (e / n) for o, e, n in zip(origin, extent, shape,
                                                                  strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def lattice_positions(box: Sequence[float], shape: Sequence[int]) -> Array:
    """Sites of a lattice with ``shape`` sites per axis filling ``box``; (N, d)."""
    return _grid([0.0] * len(box), box, shape)


def _wrap(x: Array, box: Array, periodic: NDArray[np.bool_]) -> None:
    for a in np.flatnonzero(periodic):
        col = x[:, a]
        np.mod(col, box[a], out=col)
        col[col >= box[a]] = 0.0  # mod can round up to L itself


def random_positions(
    box: Sequence[float],
    periodic: Sequence[bool],
    count: int,
    min_separation: float,
    rng: np.random.Generator,
    max_tries: int = 1000,
) -> Array:
    """``count`` uniform positions in ``box``, pairwise at least ``min_separation`` apart.

    Candidates closer than ``min_separation`` to a placed particle (minimum image
    on periodic axes) are rejected; a cell grid keeps each test local.  Raises
    ``ValueError`` after ``max_tries * count`` candidates.
    """
    box_a = np.asarray(box, dtype=np.float64)
    per = np.asarray(periodic, dtype=bool)
    dim = box_a.size
    if min_separation <= 0:
        return rng.uniform(0.0, 1.0, (count, dim)) * box_a
    n_cells = np.maximum(1, np.floor(box_a / min_separation).astype(int))
    cell_size = box_a / n_cells
    cells: dict[tuple[int, ...], list[int]] = {}
    x = np.empty((count, dim))
    r2 = min_separation**2
    offsets = list(itertools.product((-1, 0, 1), repeat=dim))
    placed = tries = 0
    while placed < count:
        tries += 1
        if tries > max_tries * count:
            raise ValueError(
                f"placed only {placed} of {count} particles at least {min_separation} apart "
                f"after {tries - 1} tries; lower the count or the minimum separation"
            )
        p = rng.uniform(0.0, 1.0, dim) * box_a
        home = np.minimum((p / cell_size).astype(int), n_cells - 1)
        if not _far_enough(p, home, offsets, n_cells, per, cells, x, box_a, r2):
            continue
        x[placed] = p
        cells.setdefault(tuple(home.tolist()), []).append(placed)
        placed += 1
    return x


def _far_enough(
    p: Array, home: NDArray[np.int_], offsets: list[tuple[int, ...]], n_cells: NDArray[np.int_],
    per: NDArray[np.bool_], cells: dict[tuple[int, ...], list[int]], x: Array, box: Array,
    r2: float,
) -> bool:
    seen = set()
    for off in offsets:
        c = home + off
        c[per] %= n_cells[per]
        key = tuple(c.tolist())
        if key in seen or np.any((c < 0) | (c >= n_cells)):
            continue
        seen.add(key)
        for j in cells.get(key, ()):
            d = p - x[j]
            d[per] -= box[per] * np.rint(d[per] / box[per])
            if d @ d < r2:
                return False
    return True


@dataclass(frozen=True)
class SlabLayout:
    """Geometry of a slab initial state (see the module docstring).

    Attributes:
        axis: slab normal (0 = x).
        liquid: (start, width) of the liquid along ``axis``; width adjusted so
            the liquid density is exact.
        liquid_shape: liquid sites per axis (layers along ``axis``).
        vapour_shape: vapour sites per axis of each of the two vapour layers
            (below and above the liquid); an axis count may be 0 (no vapour there).
        liquid_density, vapour_density: the densities the lattices realise.
        count: total number of particles.
        min_spacing: smallest site spacing of either lattice on any axis.
    """

    axis: int
    liquid: tuple[float, float]
    liquid_shape: tuple[int, ...]
    vapour_shape: tuple[tuple[int, ...], tuple[int, ...]]
    liquid_density: float
    vapour_density: float
    count: int
    min_spacing: float


def slab_layout(
    box: Sequence[float], axis: int, width: float, mass: float, rho_liquid: float,
    rho_vapour: float,
) -> SlabLayout:
    """Lattices of a liquid slab of nominal ``width`` normal to ``axis`` in vapour.

    Raises ``ValueError`` when the liquid does not fit in the box.
    """
    box = [float(length) for length in box]
    dim, length = len(box), box[axis]
    others = [a for a in range(dim) if a != axis]
    area = math.prod(box[a] for a in others)

    def transverse(rho: float) -> list[int]:
        s = (mass / rho) ** (1 / dim)
        return [max(1, round(box[a] / s)) for a in others]

    def with_axis(counts: list[int], n_axis: int) -> tuple[int, ...]:
        shape = list(counts)
        shape.insert(axis, n_axis)
        return tuple(shape)

    t_liquid = transverse(rho_liquid)
    per_layer = math.prod(t_liquid)
    layers = max(1, round(rho_liquid * width * area / (mass * per_layer)))
    w = layers * per_layer * mass / (rho_liquid * area)
    if w >= length:
        raise ValueError(
            f"the liquid slab ({layers} layers of {per_layer} particles) needs a width {w:.4g} "
            f"that does not fit in the box length {length} along the axis"
        )
    gap = length - w
    t_vapour = transverse(rho_vapour)
    per_vlayer = math.prod(t_vapour)
    v_layers = round(rho_vapour * gap * area / (mass * per_vlayer))
    low, high = v_layers // 2, v_layers - v_layers // 2
    spacings = [box[a] / n for a, n in zip(others, t_liquid, strict=True)] + [w / layers]
    if v_layers:
        spacings += [box[a] / n for a, n in zip(others, t_vapour, strict=True)]
        spacings += [gap / 2 / n for n in (low, high) if n]
    count = layers * per_layer + v_layers * per_vlayer
    return SlabLayout(
        axis=axis,
        liquid=((length - w) / 2, w),
        liquid_shape=with_axis(t_liquid, layers),
        vapour_shape=(with_axis(t_vapour, low), with_axis(t_vapour, high)),
        liquid_density=rho_liquid,
        vapour_density=v_layers * per_vlayer * mass / (gap * area),
        count=count,
        min_spacing=min(spacings),
    )


def slab_positions(layout: SlabLayout, box: Sequence[float]) -> tuple[Array, NDArray[np.bool_]]:
    """Lattice sites of a slab layout and a mask of the liquid ones."""
    box = [float(length) for length in box]
    a = layout.axis
    start, w = layout.liquid
    gap = box[a] - w

    def region(lo: float, extent: float, shape: tuple[int, ...]) -> Array:
        if math.prod(shape) == 0:
            return np.empty((0, len(box)))
        origin, size = [0.0] * len(box), list(box)
        origin[a], size[a] = lo, extent
        return _grid(origin, size, shape)

    liquid = region(start, w, layout.liquid_shape)
    below = region(0.0, gap / 2, layout.vapour_shape[0])
    above = region(start + w, gap / 2, layout.vapour_shape[1])
    x = np.concatenate([liquid, below, above])
    mask = np.zeros(len(x), dtype=bool)
    mask[: len(liquid)] = True
    return x, mask


def initial_state(scene: Scene, density: Callable[[State], Array] | None = None) -> State:
    """The initial :class:`State` of ``scene`` (see the module docstring).

    Args:
        scene: a validated scene.
        density: optional function returning the long summation density rho_L
            (N,) of a state; when given, u = c_v T - a rho_L exactly.

    Raises ``SceneError`` when an ``init = "file"`` source is missing or does not
    match the scene's domain.
    """
    p, dom, fluid = scene.particles, scene.domain, scene.fluid
    box = np.array(dom.box, dtype=np.float64)
    periodic = np.array(dom.periodic, dtype=bool)
    if p.init == "file":
        return _from_file(scene, box, periodic)
    assert p.mass is not None and p.temperature is not None
    rng = np.random.default_rng(p.seed)
    volume = float(np.prod(box))
    if p.init == "lattice":
        if p.spacing is not None:
            shape = lattice_shape(dom.box, spacing=p.spacing)
        else:
            shape = lattice_shape(dom.box, count=p.count)
        x = lattice_positions(dom.box, shape)
        rho = np.full(len(x), p.mass * len(x) / volume)
    elif p.init == "random":
        assert p.count is not None and p.min_separation is not None
        x = random_positions(dom.box, dom.periodic, p.count, p.min_separation, rng)
        rho = np.full(len(x), p.mass * len(x) / volume)
    elif p.init == "slab":
        assert p.axis is not None and p.slab_width is not None
        assert p.liquid_density is not None and p.vapour_density is not None
        layout = slab_layout(dom.box, p.axis, p.slab_width, p.mass, p.liquid_density,
                             p.vapour_density)
        x, liquid = slab_positions(layout, dom.box)
        rho = np.where(liquid, p.liquid_density, p.vapour_density)
    else:
        raise ValueError(f"unknown init {p.init!r}")
    if p.glass:
        x = _glass(scene, x, rho if p.init == "slab" else None, rng)
    elif p.jitter:
        x += rng.uniform(-p.jitter, p.jitter, x.shape)
    _wrap(x, box, periodic)
    n = len(x)
    state = State(x, np.zeros_like(x), np.zeros(n), np.full(n, p.mass), box, periodic)
    if density is not None:
        rho = np.asarray(density(state), dtype=np.float64)
        if rho.shape != (n,):
            raise ValueError(f"density function returned shape {rho.shape}, expected {(n,)}")
    state.u[:] = fluid.c_v * p.temperature - fluid.a * rho
    return state


def _glass(scene: Scene, x: Array, rho: Array | None, rng: np.random.Generator) -> Array:
    """Glass positions replacing lattice sites ``x``: each phase region relaxed on its own.

    ``rho`` (slab) marks the phases by their nominal densities, liquid first in ``x``.
    """
    from vdwsph.glass import glass_positions

    p, box = scene.particles, [float(b) for b in scene.domain.box]
    if p.init != "slab":
        return glass_positions(box, len(x), rng)
    assert rho is not None and p.axis is not None and p.liquid_density is not None
    a = p.axis
    layout = slab_layout(box, a, p.slab_width, p.mass, p.liquid_density, p.vapour_density)
    start, w = layout.liquid
    n_liquid = int(np.count_nonzero(rho == p.liquid_density))
    parts = []
    for lo, extent, count in ((start, w, n_liquid),
                              (start + w, box[a] - w, len(x) - n_liquid)):
        if count == 0:
            continue
        sub = list(box)
        sub[a] = extent
        y = glass_positions(sub, count, rng)
        y[:, a] += lo
        parts.append(y)
    return np.concatenate(parts)


def _from_file(scene: Scene, box: Array, periodic: NDArray[np.bool_]) -> State:
    from vdwsph.io.h5md import RunFile
    from vdwsph.scene import SceneError

    p, src = scene.particles, scene.source
    assert p.file is not None and p.frame is not None
    if not Path(p.file).is_file():
        raise SceneError(f"{src}: particles.file: no such file {p.file!r}")
    try:
        with RunFile(p.file) as run:
            state = run.state(p.frame)
    except IndexError as exc:
        raise SceneError(f"{src}: particles.frame: {exc}") from None
    except (OSError, KeyError, ValueError) as exc:
        raise SceneError(f"{src}: particles.file: cannot read a state from {p.file!r}: "
                         f"{exc}") from None
    if state.dim != len(box):
        raise SceneError(f"{src}: domain.dimension: the file holds a {state.dim}D state, "
                         f"the scene is {len(box)}D")
    if not np.array_equal(state.periodic, periodic):
        raise SceneError(f"{src}: domain.boundary: the file's boundaries are "
                         f"{['periodic' if q else 'wall' for q in state.periodic]}")
    if not np.allclose(state.box, box, rtol=1e-12, atol=0.0):
        raise SceneError(f"{src}: domain.box: the file's frame has the box "
                         f"{[float(v) for v in state.box]}; the scene must give the same")
    state.step, state.time = 0, 0.0
    return state
