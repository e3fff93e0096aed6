"""The pressure tensor of a particle configuration by the virial route (NumPy).

Every force of the SPH model is a sum of pair forces.  The force on particle
i from particle j (the momentum equation of :mod:`vdwsph.model` times m_i) is

    F_ij = -m_i m_j [ (P_si/rho_i^2 + P_sj/rho_j^2) . grad_i W(r_ij, h) + Pi_ij grad_i W(r_ij, h)
                      + (P_Li/rho_Li^2 + P_Lj/rho_Lj^2) . grad_i W(r_ij, H) ],   F_ji = -F_ij,

with the pressure tensors P = p 1 + tau of the two scales (short: repulsion
and viscosity; long: cohesion and square gradient) and Monaghan's viscous
pressure Pi_ij when artificial viscosity is on.  The pressure tensor of the
periodic box (Irving-Kirkwood, volume averaged) is then

    P_ab = (sum_i m_i v_ia v_ib + sum_{i<j} r_ij,a F_ij,b) / V,   r_ij = x_i - x_j (minimum image).

A local version distributes each pair's term r_ij F_ij along the straight
segment between the two particles (the Irving-Kirkwood contour) and each
kinetic term at its particle: :func:`pressure_profile` bins it in planes
normal to an axis (P_N and P_T across a planar interface), and
:func:`sphere_pressure` averages it over a sphere (the pressure inside a drop).

For a planar slab with two interfaces normal to axis z the mechanical
surface tension is sigma = (L_z / 2) (P_zz - mean of the transverse P_aa)
(:func:`slab_tension`).

Hard collisions are impulses, not forces.  Their momentum flux is the time
average sum r_ij dp_ij / (V tau) over the bounces of an interval tau, with
dp_ij the momentum given to i: record them with
``integrator.collision_log = []`` (see :func:`vdwsph.integrate.hard_collisions`)
and pass :class:`Impulses` to the functions here.  In this model they matter:
a disordered liquid clusters at the hard-collision distance (Lucy's kernel is
not positive definite in 2D and 3D), and the bounces then carry a sizeable
part of the pressure.

The pair formulas are the NumPy backend's own (:mod:`vdwsph.backends.pair_physics`).

Scaled units: pressure in energy/length^d (4438 Pa in 3D), force in
mass length/time^2, lengths 2.81 nm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import eos
from vdwsph.backends import pair_physics as pp
from vdwsph.backends.numpy_backend import _Pairs
from vdwsph.model import Fields, Model
from vdwsph.state import State

__all__ = [
    "PairForces",
    "Impulses",
    "pair_forces",
    "pair_accelerations",
    "kinetic_tensor",
    "virial_tensor",
    "pressure_tensor",
    "PressureProfile",
    "pressure_profile",
    "sphere_pressure",
    "slab_tension",
]

Array = NDArray[np.float64]
Index = NDArray[np.int64]


@dataclass(frozen=True)
class PairForces:
    """Pair forces of one configuration.

    Attributes:
        i, j: particle indices of each pair, i < j.
        dx: r_ij = x_i - x_j, minimum image, shape (P, d) (scaled length).
        force: F_ij, the force on i from j (on j it is -F_ij), shape (P, d).
        n: number of particles.
    """

    i: Index
    j: Index
    dx: Array
    force: Array
    n: int


@dataclass(frozen=True)
class Impulses:
    """Hard-collision bounces over a time interval.

    Attributes:
        x: position of particle i at each bounce, (C, d).
        dx: r_ij = x_i - x_j (minimum image), (C, d).
        dp: momentum given to i (j received -dp), (C, d).
        duration: the interval tau the bounces were recorded over (time).
    """

    x: Array
    dx: Array
    dp: Array
    duration: float

    @classmethod
    def from_log(cls, log: list, dim: int, duration: float) -> Impulses:
        """From the tuples ``(i, j, x_i, r_ij, dp_i)`` of an integrator's collision log."""
        if duration <= 0:
            raise ValueError(f"the recording interval must be positive, got {duration}")
        if not log:
            empty = np.zeros((0, dim))
            return cls(empty, empty, empty, float(duration))
        x, dx, dp = (np.array([entry[k] for entry in log], dtype=np.float64).reshape(-1, dim)
                     for k in (2, 3, 4))
        return cls(x, dx, dp, float(duration))

    def virial(self) -> Array:
        """sum r_ij dp_ij / tau, shape (d, d) (energy)."""
        return np.einsum("pa,pb->ab", self.dx, self.dp) / self.duration


def _listed_pairs(state: State, model: Model) -> tuple[Index, Index, Array, Array]:
    """All pairs of the model's neighbour list (brought up to date) with r_ij and |r_ij|."""
    nl = model.neighbours
    nl.update(state.x, state.box, state.periodic)
    p = _Pairs.listed(state.x, state.box, state.periodic, nl.offsets, nl.nbrs)
    return p.i, p.j, p.dx, p.r


def _short_tau(fields: Fields, model: Model) -> Array | None:
    """-2 eta (grad v)^os, recomputed from the velocity gradient as the model does."""
    if not model.terms.shear_viscosity or fields.grad_v is None:
        return None
    f = model.fluid
    return eos.pressure_parts_numpy(fields.p_rep, None, fields.rho, fields.grad_v, None, None,
                                    f.eta, 0.0, 0.0, False)[1]


def pair_forces(state: State, fields: Fields, model: Model) -> PairForces:
    """Pair forces F_ij of ``state`` from the ``fields`` that ``model.evaluate(state)`` gave.

    The pairs are those of the model's neighbour list within the long support
    H (within h for the short terms); ``pair_accelerations`` of the result
    reproduces ``fields.acc`` to round-off.
    """
    dim, m, kid = state.dim, state.m, model.kernel_id
    i, j, dx, r = _listed_pairs(state, model)
    keep = r < model.H
    i, j, dx, r = i[keep], j[keep], dx[keep], r[keep]
    f = np.zeros_like(dx)

    short = r < model.h
    si, sj, sdx, sr = i[short], j[short], dx[short], r[short]
    g = pp.gradient_term(sr, sdx, model.h, dim, kid)
    p_short = fields.p_rep if fields.p_short is None else fields.p_short
    f[short] = pp.short_pair_force(si, sj, sdx, sr, g, state.v[si] - state.v[sj], model.h,
                                   fields.rho, p_short, _short_tau(fields, model),
                                   fields.sound_speed, model.coefficients)

    if model.terms.long_range:
        g = pp.gradient_term(r, dx, model.H, dim, kid)
        p_long = fields.p_coh if fields.p_long is None else fields.p_long
        f += pp.pressure_force(i, j, g, fields.rho_long, p_long)
        if model.terms.square_gradient:
            root = np.sqrt(model.fluid.M) * fields.grad_rho_long
            f += pp.root_tensor_force(i, j, g, fields.rho_long, root)
    force = -(m[i] * m[j])[:, None] * f
    return PairForces(i, j, dx, force, state.n)


def pair_accelerations(state: State, pairs: PairForces) -> Array:
    """sum_j F_ij / m_i per particle: the acceleration the pair forces give (N, d)."""
    n, d = state.n, state.dim
    total = np.empty((n, d))
    for a in range(d):
        total[:, a] = (np.bincount(pairs.i, pairs.force[:, a], n)
                       - np.bincount(pairs.j, pairs.force[:, a], n))
    return total / state.m[:, None]


def kinetic_tensor(state: State) -> Array:
    """sum_i m_i v_ia v_ib (energy), shape (d, d)."""
    return np.einsum("i,ia,ib->ab", state.m, state.v, state.v)


def virial_tensor(pairs: PairForces) -> Array:
    """sum_{i<j} r_ij,a F_ij,b (energy), shape (d, d)."""
    return np.einsum("pa,pb->ab", pairs.dx, pairs.force)


def pressure_tensor(state: State, pairs: PairForces, impulses: Impulses | None = None) -> Array:
    """Volume-averaged pressure tensor of the box, (kinetic + virial) / V, shape (d, d).

    With ``impulses`` the collisions' momentum flux is added.
    """
    total = kinetic_tensor(state) + virial_tensor(pairs)
    if impulses is not None:
        total = total + impulses.virial()
    return total / float(np.prod(state.box))


def slab_tension(pressure: Array, box: Array, axis: int) -> float:
    """Surface tension of a periodic slab with two interfaces normal to ``axis``.

    sigma = (L_axis / 2) (P_NN - mean_T P_TT) (energy/length^(d-1)).
    """
    p = np.asarray(pressure)
    tangential = [a for a in range(p.shape[0]) if a != axis]
    p_t = float(np.mean([p[a, a] for a in tangential]))
    return 0.5 * float(box[axis]) * (float(p[axis, axis]) - p_t)


@dataclass(frozen=True)
class PressureProfile:
    """Diagonal of the pressure tensor binned in planes normal to ``axis`` (Irving-Kirkwood).

    Attributes:
        edges: bin edges along the axis, (nbins + 1,) from 0 to L (scaled length).
        diagonal: P_aa per bin, (nbins, d) (scaled pressure).
        density: mass per volume per bin, (nbins,).
        axis: the normal.
    """

    edges: Array
    diagonal: Array
    density: Array
    axis: int

    @property
    def centres(self) -> Array:
        """Bin centres."""
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def normal(self) -> Array:
        """P_N(z) = P_axis,axis."""
        return self.diagonal[:, self.axis]

    @property
    def tangential(self) -> Array:
        """P_T(z): mean of the diagonal components along the other axes."""
        others = [a for a in range(self.diagonal.shape[1]) if a != self.axis]
        return self.diagonal[:, others].mean(axis=1)


def _segment_bins(zi: Array, dz: Array, values: Array, length: float, bins: int) -> Array:
    """Share each value among the periodic bins crossed by the segment [z_i - dz, z_i].

    In proportion to the segment's length in each bin; a segment in one plane
    goes to that plane's bin.  Returns (bins, columns) sums.
    """
    width = length / bins
    out = np.zeros((bins, values.shape[1]))
    if len(zi) == 0:
        return out
    lo = np.where(dz >= 0.0, zi - dz, zi)
    span = np.abs(dz)
    flat = span < 1e-12 * length
    inv_span = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, span))
    first = np.floor(lo / width).astype(np.int64)
    for s in range(int(np.ceil(span.max() / width)) + 2):
        b = first + s
        overlap = np.clip(np.minimum(lo + span, (b + 1) * width) - np.maximum(lo, b * width),
                          0.0, None)
        frac = np.where(flat, float(s == 0), overlap * inv_span)
        where = np.mod(b, bins)
        for c in range(values.shape[1]):
            out[:, c] += np.bincount(where, frac * values[:, c], bins)
    return out


def pressure_profile(state: State, pairs: PairForces, axis: int, bins: int,
                     impulses: Impulses | None = None) -> PressureProfile:
    """Irving-Kirkwood P_aa and mass density in ``bins`` planes normal to ``axis``.

    Each pair's r_ij,a F_ij,a (and each bounce's r_ij,a dp_ij,a / tau) is
    shared among the bins its segment crosses in proportion to the length of
    the segment in each; each particle's m v_a^2 and mass go to its own bin.
    The profile integrates exactly to the box tensor: the mean of ``diagonal``
    over the bins is the diagonal of :func:`pressure_tensor`.
    """
    length = float(state.box[axis])
    slab_volume = float(np.prod(state.box)) / bins
    own = np.minimum((state.x[:, axis] / (length / bins)).astype(np.int64), bins - 1)
    kin = state.m[:, None] * state.v**2
    total = np.stack([np.bincount(own, kin[:, a], bins) for a in range(state.dim)], axis=1)
    total += _segment_bins(state.x[pairs.i, axis], pairs.dx[:, axis], pairs.dx * pairs.force,
                           length, bins)
    if impulses is not None:
        zi = np.mod(impulses.x[:, axis], length)
        total += _segment_bins(zi, impulses.dx[:, axis],
                               impulses.dx * impulses.dp / impulses.duration, length, bins)
    mass = np.bincount(own, state.m, bins)
    edges = np.linspace(0.0, length, bins + 1)
    return PressureProfile(edges, total / slab_volume, mass / slab_volume, axis)


def _inside_fraction(start: Array, seg: Array, centre: Array, radius: float) -> Array:
    """Fraction of each segment start + t seg (0 <= t <= 1) inside the sphere."""
    rel = start - centre
    a = np.einsum("pa,pa->p", seg, seg)
    b = 2.0 * np.einsum("pa,pa->p", rel, seg)
    c = np.einsum("pa,pa->p", rel, rel) - radius * radius
    disc = b * b - 4.0 * a * c
    ok = (disc > 0.0) & (a > 0.0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    safe = np.where(a > 0.0, a, 1.0)
    t0 = np.clip((-b - root) / (2.0 * safe), 0.0, 1.0)
    t1 = np.clip((-b + root) / (2.0 * safe), 0.0, 1.0)
    frac = np.where(ok, t1 - t0, 0.0)
    # Zero-length segments: inside when the point is.
    return np.where(a > 0.0, frac, (c < 0.0) * 1.0)


def _relative(x: Array, centre: Array, state: State) -> Array:
    rel = x - centre
    for a in np.flatnonzero(state.periodic):
        rel[:, a] -= state.box[a] * np.rint(rel[:, a] / state.box[a])
    return rel


def sphere_pressure(state: State, pairs: PairForces, centre: ArrayLike, radius: float,
                    impulses: Impulses | None = None) -> Array:
    """Irving-Kirkwood pressure tensor averaged over a sphere (a disc in 2D), (d, d).

    The sphere may wrap across periodic faces; R plus the kernel support must
    stay below half of every box length.  Each pair contributes r_ij F_ij
    times the fraction of its segment inside (each bounce likewise
    r_ij dp_ij / tau); each particle inside contributes m v v.  The volume is
    (4/3) pi R^3 (pi R^2 in 2D).
    """
    centre = np.asarray(centre, dtype=np.float64)
    rel = _relative(state.x, centre, state)
    inside = np.einsum("ia,ia->i", rel, rel) < radius * radius
    kin = np.einsum("i,ia,ib->ab", state.m[inside], state.v[inside], state.v[inside])
    # the segment from x_j to x_i = x_j + r_ij, with x_i's image nearest the centre
    origin = np.zeros(state.dim)
    frac = _inside_fraction(rel[pairs.i] - pairs.dx, pairs.dx, origin, radius)
    vir = np.einsum("p,pa,pb->ab", frac, pairs.dx, pairs.force)
    if impulses is not None and len(impulses.x):
        start = _relative(impulses.x, centre, state) - impulses.dx
        frac = _inside_fraction(start, impulses.dx, origin, radius)
        vir = vir + np.einsum("p,pa,pb->ab", frac, impulses.dx, impulses.dp) / impulses.duration
    volume = (4.0 / 3.0) * np.pi * radius**3 if state.dim == 3 else np.pi * radius**2
    return (kin + vir) / volume
