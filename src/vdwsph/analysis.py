"""Phase analysis of a frame: vapour and liquid densities, liquid fraction, liquid shape.

Three steps, each usable on its own:

- :func:`phase_split` separates the particles into vapour and liquid by their
  densities alone, at the deepest valley of the smoothed histogram of log(rho)
  (Gaussian smoothing with Silverman's bandwidth; the vapour density is often
  a hundredth of the liquid's, so log spacing suits both peaks).  The frame is
  two-phase when that valley falls to at most half the lower of the two peaks
  and each side holds at least a few particles.  Silverman's bandwidth
  oversmooths rather than undersmooths, so a unimodal distribution (skewed or
  not) shows no valley.
  Each phase is summarised by the median of its particle densities, a bootstrap
  standard error of that median, and the peak (mode) of its smoothed histogram.
- :func:`liquid_shape` thresholds an interpolated density field
  (:mod:`vdwsph.grid`) at the mid density (:func:`shape_threshold`), finds the
  connected liquid region with periodic wrapping, and classifies it by the
  number of independent periodic directions along which it wraps around the
  box: 0 drop, 1 cylinder, 2 slab, 3 liquid everywhere ("bubble" when the
  vapour is enclosed, "bicontinuous" when both phases percolate).  In 2D:
  0 drop, 1 slab (a band), 2 bubble or bicontinuous.  For a slab,
  :func:`fit_slab` fits a tanh profile along its normal.
- :func:`compare_with_binodal` sets the measured densities against the Maxwell
  binodal (:func:`vdwsph.thermo.binodal`) at the run's mean temperature.

:func:`analyse_run` ties them together for one frame of a run file.

The uncertainties treat particle densities as independent samples; neighbouring
SPH densities are correlated over the kernel support, so the true uncertainty is
larger (by about the square root of the number of particles within h).
Densities are in scaled units (mass / length^d; 562 kg m^-3 in 3D).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from dataclasses import field as _field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage, optimize, signal

from vdwsph import kernels, thermo, units
from vdwsph.fluid import Fluid
from vdwsph.grid import GridField, cells_for_spacing, density_field

__all__ = [
    "PhaseStats",
    "PhaseSplit",
    "LiquidShape",
    "SlabFit",
    "BinodalComparison",
    "RunAnalysis",
    "phase_split",
    "liquid_shape",
    "slab_profile",
    "fit_slab",
    "compare_with_binodal",
    "analyse_run",
    "frame_field",
    "grid_spacing",
    "field_phase_densities",
    "shape_threshold",
]

Array = NDArray[np.float64]

_MAX_VALLEY = 0.5  # deepest valley / lower peak of the smoothed log-density histogram
_MIN_PHASE_PARTICLES = 5
_BOOTSTRAP = 200
_MIN_REGION = 0.01  # smallest liquid region counted, as a share of all liquid cells
_TANH_10_90 = 2.0 * math.atanh(0.8)  # 10-90 width of rho = c + s tanh(z / w), in units of w


# ------------------------------------------------------------------ densities and phases


@dataclass(frozen=True)
class PhaseStats:
    """Density statistics of the particles of one phase (scaled density units).

    ``median_se`` and ``peak_se`` are bootstrap standard errors; ``spread`` is the
    standard deviation of the particle densities; ``mass`` the phase's total mass.
    """

    median: float
    median_se: float
    peak: float
    peak_se: float
    mean: float
    spread: float
    count: int
    mass: float

    def __str__(self) -> str:
        return (f"median {self.median:.4g} +- {self.median_se:.2g}, peak {self.peak:.4g} "
                f"+- {self.peak_se:.2g}, spread {self.spread:.3g} ({self.count} particles)")


@dataclass(frozen=True)
class PhaseSplit:
    """Result of :func:`phase_split`.

    For a single-phase frame ``vapour`` and ``liquid`` are ``None``, ``single``
    describes all particles, ``threshold`` is ``nan`` and the fractions are
    1 or 0 according to whether the density is above the critical one (when
    known) — they stay ``nan`` otherwise.  ``is_liquid`` marks each particle.
    ``valley`` is the depth ratio of the deepest valley of the smoothed
    log-density histogram (valley height over the lower of the two peaks; 1 when
    there is no valley).
    """

    two_phase: bool
    threshold: float
    vapour: PhaseStats | None
    liquid: PhaseStats | None
    single: PhaseStats | None
    liquid_mass_fraction: float
    liquid_volume_fraction: float
    valley: float
    is_liquid: NDArray[np.bool_] = _field(repr=False)

    def __str__(self) -> str:
        if not self.two_phase:
            return f"single phase: {self.single} (histogram valley ratio {self.valley:.2f})"
        return "\n".join([
            f"two phases (histogram valley ratio {self.valley:.2f}, "
            f"threshold rho = {self.threshold:.4g})",
            f"  vapour: {self.vapour}",
            f"  liquid: {self.liquid}",
            f"  liquid fraction: {self.liquid_mass_fraction:.3f} by mass, "
            f"{self.liquid_volume_fraction:.3f} by volume",
        ])


def _smoothed(values: Array, bins: int = 2048) -> tuple[Array, Array]:
    """(centres, density) of a Gaussian-smoothed histogram with Silverman's bandwidth."""
    spread = np.std(values)
    iqr = np.subtract(*np.percentile(values, [75, 25])) / 1.349
    if 0 < iqr < spread:
        spread = iqr
    if spread <= 0:
        spread = max(abs(float(values[0])), 1.0) * 1e-6
    bandwidth = 0.9 * spread * len(values) ** -0.2
    lo, hi = values.min() - 4 * bandwidth, values.max() + 4 * bandwidth
    hist, edges = np.histogram(values, bins=bins, range=(lo, hi))
    width = edges[1] - edges[0]
    smooth = ndimage.gaussian_filter1d(hist.astype(float), bandwidth / width, mode="constant")
    return 0.5 * (edges[:-1] + edges[1:]), smooth / (len(values) * width)


def _valley(y: Array, minimum: int) -> tuple[float, float]:
    """(position, depth ratio) of the valley that separates the phases in y's histogram.

    The histogram is smoothed (:func:`_smoothed`).  For the highest peak and each
    other peak, the depth ratio is the floor between them over the lower of the
    two heights.  Among the other peaks whose valley is deep enough
    (ratio <= ``_MAX_VALLEY``) and leaves at least ``minimum`` samples beyond
    it, the one farthest from the highest peak is taken: a shoulder of
    interfacial particles next to the liquid peak is then not mistaken for the
    vapour.  Without such a peak, the most prominent one gives the (shallow)
    ratio.  The position is the middle of the valley floor, so an empty gap
    between the phases is cut in its middle.  Without a second peak the ratio
    is 1 and the position nan.
    """
    centres, pdf = _smoothed(y)
    peaks, props = signal.find_peaks(pdf, prominence=0.0)
    if len(peaks) < 2:
        return math.nan, 1.0
    main = peaks[np.argmax(pdf[peaks])]
    ys = np.sort(y)
    candidates = []
    for k in np.argsort(-props["prominences"]):
        other = peaks[k]
        if other == main:
            continue
        lo, hi = sorted((main, other))
        floor = pdf[lo:hi + 1].min()
        height = min(pdf[main], pdf[other])
        bottom = np.flatnonzero(pdf[lo:hi + 1] <= floor + 1e-6 * height) + lo
        cut = 0.5 * (centres[bottom[0]] + centres[bottom[-1]])
        below = int(np.searchsorted(ys, cut))
        beyond = below if other < main else len(ys) - below
        if beyond >= minimum:
            candidates.append((float(floor / height), float(cut), abs(other - main)))
    if not candidates:
        return math.nan, 1.0
    deep = [c for c in candidates if c[0] <= _MAX_VALLEY]
    ratio, cut, _ = max(deep, key=lambda c: c[2]) if deep else candidates[0]
    return cut, ratio


def _peak(values: Array) -> float:
    """Mode of the smoothed histogram of the values."""
    if len(values) < 2 or np.ptp(values) == 0:
        return float(np.median(values))
    centres, pdf = _smoothed(values, bins=1024)
    return float(centres[np.argmax(pdf)])


def _stats(rho: Array, m: Array, rng: np.random.Generator) -> PhaseStats:
    n = len(rho)
    if n > 1:
        samples = rng.integers(0, n, size=(_BOOTSTRAP, n))
        medians = np.median(rho[samples], axis=1)
        peaks = np.array([_peak(rho[s]) for s in samples])
        median_se, peak_se = float(np.std(medians, ddof=1)), float(np.std(peaks, ddof=1))
    else:
        median_se = peak_se = math.inf
    return PhaseStats(
        median=float(np.median(rho)), median_se=median_se, peak=_peak(rho), peak_se=peak_se,
        mean=float(rho.mean()), spread=float(rho.std(ddof=1)) if n > 1 else 0.0, count=n,
        mass=float(m.sum()),
    )


def phase_split(
    rho: ArrayLike, m: ArrayLike | float = 1.0, rho_critical: float | None = None,
    seed: int = 0,
) -> PhaseSplit:
    """Separate particles into vapour and liquid by their densities.

    Args:
        rho: particle densities, shape (N,), positive (scaled density).
        m: particle masses (scalar or shape (N,)); they weight the fractions.
        rho_critical: when given, a single-phase frame is called liquid
            (fractions 1) above it and vapour (fractions 0) below it.
        seed: seed of the bootstrap resampling, so results are reproducible.

    Returns:
        a :class:`PhaseSplit`.  Liquid volume fraction = sum over liquid of
        m_j / rho_j divided by the same sum over all particles.
    """
    dens = np.asarray(rho, dtype=np.float64)
    if dens.ndim != 1 or len(dens) < 2:
        raise ValueError(f"need a 1-D array of at least 2 particle densities, got {dens.shape}")
    if not np.all(np.isfinite(dens) & (dens > 0)):
        raise ValueError("particle densities must be positive and finite")
    mass = np.broadcast_to(np.asarray(m, dtype=np.float64), dens.shape)
    if not np.all(mass > 0):
        raise ValueError("particle masses must be positive")
    rng = np.random.default_rng(seed)
    cut, ratio = _valley(np.log(dens), _MIN_PHASE_PARTICLES)
    volume = mass / dens
    if ratio <= _MAX_VALLEY:
        threshold = math.exp(cut)
        liquid = dens > threshold
        return PhaseSplit(
            two_phase=True, threshold=threshold,
            vapour=_stats(dens[~liquid], mass[~liquid], rng),
            liquid=_stats(dens[liquid], mass[liquid], rng), single=None,
            liquid_mass_fraction=float(mass[liquid].sum() / mass.sum()),
            liquid_volume_fraction=float(volume[liquid].sum() / volume.sum()),
            valley=ratio, is_liquid=liquid,
        )
    single = _stats(dens, mass, rng)
    if rho_critical is None:
        fraction, flags = math.nan, np.zeros(len(dens), dtype=bool)
    else:
        is_liquid = single.median > rho_critical
        fraction, flags = float(is_liquid), np.full(len(dens), is_liquid)
    return PhaseSplit(
        two_phase=False, threshold=math.nan, vapour=None, liquid=None, single=single,
        liquid_mass_fraction=fraction, liquid_volume_fraction=fraction,
        valley=ratio, is_liquid=flags,
    )


# ------------------------------------------------------------------ shape of the liquid


@dataclass(frozen=True)
class LiquidShape:
    """Result of :func:`liquid_shape`.

    ``kind``: "drop", "cylinder", "slab", "bubble", "vapour cylinder",
    "bicontinuous" (3D; in 2D "drop", "slab", "bubble", "bicontinuous"), or
    "vapour" / "liquid" when one phase fills the whole box.
    ``wraps``: integer winding vectors (in box lengths per axis) spanning the
    directions along which the largest liquid region wraps around the box;
    ``rank`` is their number.  ``normal``: the axis index of a slab's normal
    (the axis it does not wrap along), else ``None``.  ``regions``: number of
    separate liquid regions holding at least 1 % of the liquid cells;
    ``largest``: the largest one's share of the liquid cells;
    ``liquid_fraction``: liquid cells over all cells.
    """

    kind: str
    rank: int
    wraps: tuple[tuple[int, ...], ...]
    vapour_rank: int
    normal: int | None
    regions: int
    largest: float
    liquid_fraction: float
    threshold: float

    def __str__(self) -> str:
        axes = ", ".join("(" + ",".join(str(c) for c in w) + ")" for w in self.wraps) or "none"
        text = (f"{self.kind}: liquid wraps around the box along {self.rank} direction(s) "
                f"[{axes}], {self.regions} liquid region(s), largest {self.largest:.0%} of the "
                f"liquid, liquid {self.liquid_fraction:.1%} of the volume "
                f"(threshold rho = {self.threshold:.4g})")
        if self.normal is not None:
            text += f"; normal along {'xyz'[self.normal]}"
        return text


def _clusters(mask: NDArray[np.bool_], periodic: tuple[bool, ...]) -> tuple[Array, list[int]]:
    """Connected regions of ``mask`` with periodic wrapping.

    Returns (cells per region, wrap rank per region).  Regions are labelled on
    the unwrapped grid, then joined across periodic faces with a union-find that
    keeps each label's displacement (in box lengths) from its root; a join that
    closes a loop with a non-zero net displacement is a winding of the region
    around the box.
    """
    labels, n = ndimage.label(mask)
    dim = mask.ndim
    parent = np.arange(n + 1)
    offset = np.zeros((n + 1, dim), dtype=np.int64)
    windings: dict[int, list[NDArray[np.int64]]] = {}

    def find(i: int) -> tuple[int, NDArray[np.int64]]:
        shift = np.zeros(dim, dtype=np.int64)
        while parent[i] != i:
            shift += offset[i]
            i = parent[i]
        return i, shift

    for a in range(dim):
        if not periodic[a]:
            continue
        last = np.take(labels, -1, axis=a).ravel()
        first = np.take(labels, 0, axis=a).ravel()
        both = (last > 0) & (first > 0)
        step = np.zeros(dim, dtype=np.int64)
        step[a] = 1
        for u, v in set(zip(last[both].tolist(), first[both].tolist(), strict=True)):
            # Crossing the face from region u, region v continues one box length on.
            ru, du = find(u)
            rv, dv = find(v)
            if ru == rv:
                loop = du + step - dv
                if loop.any():
                    windings.setdefault(ru, []).append(loop)
            else:
                parent[rv] = ru
                offset[rv] = du + step - dv
                windings.setdefault(ru, []).extend(windings.pop(rv, []))
    sizes = np.bincount(labels.ravel(), minlength=n + 1).astype(float)
    roots = [find(i)[0] for i in range(n + 1)]
    total: dict[int, float] = {}
    for i in range(1, n + 1):
        total[roots[i]] = total.get(roots[i], 0.0) + sizes[i]
    keys = sorted(total, key=lambda r: -total[r])
    ranks = []
    vectors = []
    for r in keys:
        w = np.array(windings.get(r, []), dtype=float).reshape(-1, dim)
        ranks.append(int(np.linalg.matrix_rank(w)) if len(w) else 0)
        vectors.append(_basis(w))
    return np.array([total[r] for r in keys]), list(zip(ranks, vectors, strict=True))


def _basis(w: Array) -> tuple[tuple[int, ...], ...]:
    """A few short integer winding vectors spanning the same directions as the rows of w."""
    chosen: list[Array] = []
    # The sign of a winding only says which way round the loop was followed.
    rows = [r if next(c for c in r if c != 0) > 0 else [-c for c in r] for r in w.tolist()]
    for row in sorted(rows, key=lambda r: (sum(abs(c) for c in r), r)):
        trial = np.array([*chosen, row])
        if np.linalg.matrix_rank(trial) > len(chosen):
            chosen.append(np.array(row))
    return tuple(tuple(int(c) for c in v) for v in chosen)


def field_phase_densities(field: GridField, split: PhaseSplit) -> tuple[float, float]:
    """(vapour, liquid) densities of the interpolated field: the median over the grid
    cells below and above the particle threshold of a two-phase ``split``.

    They are volume averages, so sparse vapour particles (each carrying at least
    m W(0, h)) give the field's vapour density, not their own.
    """
    if not split.two_phase:
        raise ValueError("the frame is single-phase: there are no coexisting densities")
    values = np.asarray(field.values).ravel()
    below, above = values[values <= split.threshold], values[values > split.threshold]
    if not len(below) or not len(above):
        raise ValueError("the field does not cross the vapour/liquid threshold")
    return float(np.median(below)), float(np.median(above))


def shape_threshold(field: GridField, split: PhaseSplit) -> float:
    """The mid density used to outline the liquid: the mean of :func:`field_phase_densities`."""
    return float(np.mean(field_phase_densities(field, split)))


def liquid_shape(field: GridField, threshold: float) -> LiquidShape:
    """Classify the liquid region of a density field (see the module docstring).

    Cells with density above ``threshold`` are liquid; regions connect through
    cell faces and across periodic box faces.
    """
    values = np.asarray(field.values)
    if values.ndim != field.dim:
        raise ValueError("liquid_shape needs a scalar density field")
    if not np.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold}")
    liquid = values > threshold
    fraction = float(liquid.mean())
    dim = field.dim
    if not liquid.any() or liquid.all():
        # One phase fills the box: it wraps along every periodic axis, the other is absent.
        full = int(sum(field.periodic))
        if liquid.all():
            return LiquidShape("liquid", full, (), 0, None, 1, 1.0, fraction, threshold)
        return LiquidShape("vapour", 0, (), full, None, 0, 0.0, fraction, threshold)
    sizes, info = _clusters(liquid, field.periodic)
    rank, wraps = info[0]
    _, vinfo = _clusters(~liquid, field.periodic)
    vapour_rank = vinfo[0][0]
    normal = None
    if rank == 0:
        kind = "drop"
    elif rank == dim - 1:
        kind = "slab"
        # The normal is orthogonal to every winding direction.
        _, _, vt = np.linalg.svd(np.array(wraps, dtype=float).reshape(-1, dim))
        normal = int(np.argmax(np.abs(vt[-1])))
    elif rank == 1:
        kind = "cylinder"
    elif vapour_rank == 0:
        kind = "bubble"
    elif vapour_rank == 1 and dim == 3:
        kind = "vapour cylinder"
    else:
        kind = "bicontinuous"
    # Specks (a lone vapour particle's kernel peak can exceed the threshold) are not regions.
    regions = int(np.count_nonzero(sizes >= _MIN_REGION * sizes.sum()))
    return LiquidShape(kind, rank, wraps, vapour_rank, normal, regions,
                       float(sizes[0] / sizes.sum()), fraction, threshold)


# ------------------------------------------------------------------ slab profile


@dataclass(frozen=True)
class SlabFit:
    """Fit of rho(z) = rho_v + (rho_l - rho_v)/2 [tanh((z - z1)/w) - tanh((z - z2)/w)].

    ``z1`` < ``z2`` (modulo the box) are the interface positions, ``w`` the tanh
    width; ``width_10_90`` = 2 atanh(0.8) w is the 10-90 thickness comparable
    with :func:`vdwsph.thermo.interface_width`.  Uncertainties from the fit's
    covariance.  Lengths scaled (2.81 nm), densities scaled.
    """

    rho_v: float
    rho_l: float
    z1: float
    z2: float
    w: float
    width_10_90: float
    rho_v_err: float
    rho_l_err: float
    w_err: float
    axis: int

    def __str__(self) -> str:
        return (f"slab normal {'xyz'[self.axis]}: rho_v = {self.rho_v:.4g} +- "
                f"{self.rho_v_err:.2g}, rho_l = {self.rho_l:.4g} +- {self.rho_l_err:.2g}, "
                f"interfaces at {self.z1:.3g} and {self.z2:.3g}, 10-90 width "
                f"{self.width_10_90:.3g} +- {_TANH_10_90 * self.w_err:.2g}")


def slab_profile(field: GridField, axis: int) -> tuple[Array, Array]:
    """(z, rho(z)): the field averaged over the planes normal to ``axis``."""
    values = np.asarray(field.values)
    others = tuple(a for a in range(field.dim) if a != axis)
    return field.axis(axis), values.mean(axis=others)


def _slab_model(z: Array, rho_v: float, rho_l: float, z1: float, z2: float, w: float) -> Array:
    return rho_v + 0.5 * (rho_l - rho_v) * (np.tanh((z - z1) / w) - np.tanh((z - z2) / w))


def fit_slab(z: ArrayLike, rho: ArrayLike, length: float, axis: int = 2) -> SlabFit:
    """Fit the two-interface tanh profile to a periodic profile rho(z) over ``length``.

    The profile is first shifted so that the liquid's centre (circular mean of
    rho - min rho) sits at length/2, which keeps both interfaces inside the
    fitting window.
    """
    zz, rr = np.asarray(z, dtype=np.float64), np.asarray(rho, dtype=np.float64)
    if zz.shape != rr.shape or zz.ndim != 1 or len(zz) < 6:
        raise ValueError("z and rho must be 1-D arrays of the same length (at least 6)")
    angle = 2 * np.pi * zz / length
    weight = rr - rr.min()
    centre = (np.angle(np.sum(weight * np.exp(1j * angle))) / (2 * np.pi) * length) % length
    shift = 0.5 * length - centre
    zs = (zz + shift) % length
    order = np.argsort(zs)
    zs, rs = zs[order], rr[order]
    lo, hi = float(rs.min()), float(rs.max())
    extent = length * float(np.mean(rs > 0.5 * (lo + hi)))
    guess = (lo, hi, 0.5 * (length - extent), 0.5 * (length + extent), 0.05 * length)
    bounds = ([0.0, 0.0, 0.0, 0.0, 1e-6 * length],
              [np.inf, np.inf, length, length, length])
    popt, pcov = optimize.curve_fit(_slab_model, zs, rs, p0=guess, bounds=bounds,
                                    maxfev=20000)
    err = np.sqrt(np.maximum(np.diag(pcov), 0.0))
    rho_v, rho_l, z1, z2, w = (float(p) for p in popt)
    return SlabFit(
        rho_v=rho_v, rho_l=rho_l, z1=(z1 - shift) % length, z2=(z2 - shift) % length, w=w,
        width_10_90=_TANH_10_90 * w, rho_v_err=float(err[0]), rho_l_err=float(err[1]),
        w_err=float(err[4]), axis=axis,
    )


# ------------------------------------------------------------------ theory


@dataclass(frozen=True)
class BinodalComparison:
    """Measured coexisting densities against the Maxwell binodal at temperature T.

    Deviations are relative, (measured - theory) / theory, with the measured
    standard error divided by the theory value as their uncertainty.
    """

    T: float
    rho_v_theory: float
    rho_l_theory: float
    vapour: PhaseStats
    liquid: PhaseStats

    def deviation(self, phase: str, estimate: str = "median") -> tuple[float, float]:
        """(relative deviation, its uncertainty) of ``phase`` ("vapour" or "liquid")
        using the ``estimate`` "median" or "peak"."""
        if phase not in ("vapour", "liquid") or estimate not in ("median", "peak"):
            raise ValueError("phase is 'vapour' or 'liquid'; estimate is 'median' or 'peak'")
        stats = self.vapour if phase == "vapour" else self.liquid
        theory = self.rho_v_theory if phase == "vapour" else self.rho_l_theory
        value = getattr(stats, estimate)
        se = getattr(stats, f"{estimate}_se")
        return (value - theory) / theory, se / theory

    def __str__(self) -> str:
        lines = [f"binodal at T = {self.T:.4g} ({self.T * units.TEMPERATURE:.0f} K): "
                 f"rho_v = {self.rho_v_theory:.4g}, rho_l = {self.rho_l_theory:.4g}"]
        for phase in ("vapour", "liquid"):
            dm, sm = self.deviation(phase, "median")
            dp, sp = self.deviation(phase, "peak")
            lines.append(f"  {phase}: median {dm:+.1%} +- {sm:.1%}, peak {dp:+.1%} +- {sp:.1%}")
        return "\n".join(lines)


def compare_with_binodal(result: PhaseSplit, fluid: Fluid, T: float) -> BinodalComparison:
    """Compare the densities of a two-phase split with the binodal of ``fluid`` at ``T``.

    Raises ``ValueError`` for a single-phase split or a temperature at or above T_c.
    """
    if not result.two_phase or result.vapour is None or result.liquid is None:
        raise ValueError("the frame is single-phase: there are no coexisting densities")
    rho_v, rho_l, _ = thermo.binodal(fluid, T)
    return BinodalComparison(float(T), float(rho_v), float(rho_l), result.vapour, result.liquid)


# ------------------------------------------------------------------ a run file


@dataclass(frozen=True)
class RunAnalysis:
    """Phase analysis of one frame of a run file (see :func:`analyse_run`)."""

    path: str
    frame: int
    step: int
    time: float
    dim: int
    n: int
    box: Array
    mean_temperature: float
    mean_density: float
    h: float
    split: PhaseSplit
    shape: LiquidShape | None
    slab: SlabFit | None
    comparison: BinodalComparison | None
    grid: GridField = _field(repr=False)
    notes: tuple[str, ...] = ()

    def __str__(self) -> str:
        box = " x ".join(f"{b:g}" for b in self.box)
        lines = [
            f"{self.path}, frame {self.frame} (step {self.step}, t = {self.time:.4g} ns): "
            f"{self.n} particles in {self.dim}D, box {box}",
            f"mean temperature {self.mean_temperature:.4g} "
            f"({self.mean_temperature * units.TEMPERATURE:.1f} K), "
            f"mean density {self.mean_density:.4g}",
            str(self.split),
        ]
        if self.shape is not None:
            lines.append(f"shape: {self.shape}")
        if self.slab is not None:
            lines.append(str(self.slab))
        if self.comparison is not None:
            lines.append(str(self.comparison))
        lines.extend(self.notes)
        return "\n".join(lines)


def grid_spacing(h: float) -> float:
    """Default spacing of the analysis grid: a quarter of the kernel support h."""
    return 0.25 * h


def frame_field(frame: dict[str, Any], mass: Array, h: float, periodic: Any,
                kernel: str = "lucy") -> GridField:
    """Density field of a run-file frame on the default analysis grid, with the run's kernel."""
    box = np.asarray(frame["box"], dtype=np.float64)
    return density_field(frame["position"], mass, h, box, tuple(bool(p) for p in periodic),
                         cells_for_spacing(box, grid_spacing(h)), kernel)


def analyse_run(path: str | os.PathLike[str], frame: int = -1) -> RunAnalysis:
    """Phase split, liquid shape, slab fit and binodal comparison of one frame of a run.

    The fluid and the smoothing length h come from the scene stored in the run
    file; the binodal is taken at the frame's mass-weighted mean temperature.
    The density field is interpolated with h on a grid of spacing h/4; the
    shape threshold is :func:`shape_threshold`.
    """
    from vdwsph.io import RunFile
    from vdwsph.scene import parse_scene

    with RunFile(path) as run:
        n_frames = run.n_frames
        if not -n_frames <= frame < n_frames:
            raise IndexError(f"{path}: frame {frame} out of range for {n_frames} frames")
        k = frame % n_frames
        fr = run.frame(k)
        mass = run.mass
        periodic = run.periodic
        scene = parse_scene(run.scene_text, source=str(path))
    fluid, h = scene.fluid, scene.numerics.h
    rho = np.asarray(fr["density"])
    box = np.asarray(fr["box"], dtype=np.float64)
    mean_t = float(np.dot(mass, fr["temperature"]) / mass.sum())
    rho_c = thermo.critical_point(fluid)[1] if fluid.a > 0 and fluid.b > 0 else None
    split = phase_split(rho, mass, rho_critical=rho_c)
    grid_field = frame_field(fr, mass, h, periodic, scene.numerics.kernel)
    shape = slab = comparison = None
    notes: list[str] = []
    if split.two_phase and split.vapour is not None and split.liquid is not None:
        shape = liquid_shape(grid_field, shape_threshold(grid_field, split))
        if shape.kind == "slab" and shape.normal is not None:
            z, profile = slab_profile(grid_field, shape.normal)
            try:
                slab = fit_slab(z, profile, float(box[shape.normal]), shape.normal)
            except (RuntimeError, ValueError) as exc:
                notes.append(f"slab profile fit failed: {exc}")
        try:
            comparison = compare_with_binodal(split, fluid, mean_t)
        except ValueError as exc:
            notes.append(f"no binodal comparison: {exc}")
        else:
            # A particle counts itself: no SPH density falls below m W(0, h).
            own = float(np.mean(mass)) * float(
                kernels.value(0.0, h, len(box), scene.numerics.kernel))
            if own > comparison.rho_v_theory:
                notes.append(
                    f"resolution limit: a particle alone has the SPH density m W(0, h) = "
                    f"{own:.3g} > binodal vapour density {comparison.rho_v_theory:.3g}, so "
                    f"the vapour density cannot be resolved with this mass and h")
    return RunAnalysis(
        path=str(path), frame=k, step=int(fr["step"]), time=float(fr["time"]),
        dim=len(box), n=len(rho), box=box, mean_temperature=mean_t,
        mean_density=float(mass.sum() / np.prod(box)), h=h, split=split, shape=shape,
        slab=slab, comparison=comparison, grid=grid_field, notes=tuple(notes),
    )
