"""Argument checks shared by every backend's public functions (see docs/engine.md).

Each check either returns its argument in the form the loops need (C-ordered,
of the dtype the contract fixes) or raises: ``TypeError`` for a wrong dtype,
``ValueError`` for a wrong shape or value.  Every backend's
``neighbours`` and pair passes take their arguments through the per-pass
functions at the end (``neighbour_inputs``, ``density_inputs``, ...), so
every backend rejects the same input with the same message.  All checks cost
O(N) or O(pairs) at most, far below one pair pass.
"""

from __future__ import annotations

import math
import numbers
import weakref
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import choices, kernels, terms

__all__ = [
    "METHODS",
    "as_f64",
    "as_optional_f64",
    "positions",
    "check_box",
    "check_inside",
    "check_lengths",
    "check_positive",
    "check_neighbour_list",
    "check_method",
    "check_threads",
    "coefficient_block",
    "kernel_inputs",
    "BoxInputs",
    "ListInputs",
    "NeighbourInputs",
    "neighbour_inputs",
    "DensityInputs",
    "density_inputs",
    "GradientInputs",
    "gradient_inputs",
    "RateInputs",
    "rate_inputs",
    "ClosePairInputs",
    "close_pair_inputs",
    "ShiftInputs",
    "shift_inputs",
]

METHODS: tuple[str, ...] = choices.NEIGHBOUR_METHODS
_AXES = "xyz"

Shape = tuple[int | None, ...]
Array = NDArray[np.float64]


def _shape_text(shape: Shape) -> str:
    text = ", ".join("any" if s is None else str(s) for s in shape)
    return f"({text},)" if len(shape) == 1 else f"({text})"


def as_f64(name: str, array: ArrayLike, shape: Shape) -> NDArray[np.float64]:
    """``array`` as a C-ordered float64 array of ``shape`` (``None`` matches any length).

    Raises ``TypeError`` unless the data are already float64 (no silent casts:
    positions must stay float64), ``ValueError`` for a wrong shape.
    """
    a = np.asarray(array)
    if a.dtype != np.float64:
        raise TypeError(f"{name} must be float64, got dtype {a.dtype}")
    if a.shape != shape and (a.ndim != len(shape) or any(
        s is not None and s != t for s, t in zip(shape, a.shape, strict=True)
    )):
        raise ValueError(f"{name} has shape {a.shape}, expected {_shape_text(shape)}")
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def as_optional_f64(name: str, array: ArrayLike | None, shape: Shape) -> NDArray[np.float64] | None:
    """:func:`as_f64` for an optional argument: ``None`` passes through."""
    return None if array is None else as_f64(name, array, shape)


def positions(x: ArrayLike) -> tuple[NDArray[np.float64], int, int]:
    """Positions as an (N, d) float64 array with d = 2 or 3; returns ``(x, N, d)``."""
    x = as_f64("x", x, (None, None))
    n, dim = x.shape
    if dim not in (2, 3):
        raise ValueError(f"x must have 2 or 3 columns (the dimension), got {dim}")
    return x, n, dim


def _is_real(value: object) -> bool:
    """A real number and not a bool (floats first: the ABC check is slow)."""
    return type(value) is float or (
        not isinstance(value, bool) and isinstance(value, numbers.Real))


def _length(name: str, value: float) -> float:
    if not _is_real(value):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


def check_box(
    box: ArrayLike, periodic: ArrayLike, cutoff: float, dim: int
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Box lengths (d,) float64 and per-axis periodicity (d,) bool, checked against ``cutoff``.

    A periodic length below ``2 * cutoff`` is a ``ValueError`` naming the axis:
    the minimum image would then miss pairs that interact through two images.
    """
    key = _box_key(box, periodic, cutoff, dim)
    known = _checked_boxes.get(key) if key is not None else None
    if known is not None:
        return known  # checked before (every pass of every step checks the same boxes)
    box = as_f64("box", box, (dim,))
    if not np.all(np.isfinite(box) & (box > 0)):
        raise ValueError(f"box lengths must be positive and finite, got {box}")
    per = np.asarray(periodic)
    if per.dtype.kind not in "bi":
        raise TypeError(f"periodic must be booleans, got dtype {per.dtype}")
    if per.shape != (dim,):
        raise ValueError(f"periodic has shape {per.shape}, expected ({dim},)")
    per = np.ascontiguousarray(per, dtype=bool)
    cutoff = _length("cutoff", cutoff)
    for a in range(dim):
        if per[a] and box[a] < 2.0 * cutoff:
            raise ValueError(
                f"periodic box length {box[a]:g} along axis {a} ({_AXES[a]}) is below twice "
                f"the cutoff, 2 * {cutoff:g} = {2.0 * cutoff:g}; enlarge the box or shorten "
                "the kernel support"
            )
    if key is not None:
        kept = box.copy(), per.copy()
        for a in kept:
            a.flags.writeable = False
        if len(_checked_boxes) >= 64:
            _checked_boxes.clear()
        _checked_boxes[key] = kept
    return box, per


# Boxes that passed check_box, keyed by the values that decide it (see _box_key),
# with the checked (read-only) arrays.
_checked_boxes: dict[tuple, tuple[NDArray[np.float64], NDArray[np.bool_]]] = {}


def _box_key(box: object, periodic: object, cutoff: object, dim: int) -> tuple | None:
    """Values that decide check_box's answer, when box and periodic are float64/bool arrays."""
    if not (isinstance(box, np.ndarray) and isinstance(periodic, np.ndarray)
            and box.dtype == np.float64 and periodic.dtype == np.bool_
            and isinstance(cutoff, float)):
        return None
    return box.tobytes(), box.shape, periodic.tobytes(), periodic.shape, cutoff, dim


def check_inside(x: NDArray[np.float64], box: NDArray[np.float64]) -> None:
    """Every coordinate finite and in [0, L] (periodic ones are kept in [0, L) by the caller).

    L itself is accepted on every axis: wrapping a tiny negative coordinate
    with ``np.mod`` can round to exactly L.
    """
    bad = ~(np.isfinite(x) & (x >= 0.0) & (x <= box))
    if bad.any():
        i, a = (int(k) for k in np.argwhere(bad)[0])
        raise ValueError(
            f"particle {i} has coordinate {x[i, a]!r} along axis {a} ({_AXES[a]}), "
            f"outside the box [0, {box[a]:g}]"
        )


def check_lengths(h: float, H: float | None, long_range: bool) -> tuple[float, float]:
    """Kernel supports: ``h > 0``; when the long kernel is used also ``H >= h``.

    Returns ``(h, H)`` as floats (``H`` is returned as ``h`` when unused).
    """
    h = _length("h", h)
    if not long_range:
        return h, h
    if H is None:
        raise ValueError("H is required when the long-range kernel is used")
    H = _length("H", H)
    if h > H:
        raise ValueError(f"the long support H must be at least h, got h = {h:g} > H = {H:g}")
    return h, H


def check_positive(name: str, array: NDArray[np.float64]) -> None:
    """All entries > 0 (densities that the pair sums divide by)."""
    if array.size and not array.min() > 0:  # also false for a NaN
        i = int(np.argmin(array > 0))
        raise ValueError(f"{name} must be positive, got {name}[{i}] = {array[i]!r}")


# Neighbour lists produced by the project's own builders: known to be valid
# CSR half lists, so the O(N) and O(pairs) scans below are skipped for them.
# Both arrays are read-only; keyed by the id of nbrs with weak values, so a
# hit is the very same pair of array objects.
_TRUSTED_NBRS: weakref.WeakValueDictionary[int, np.ndarray] = weakref.WeakValueDictionary()
_TRUSTED_OFFSETS: weakref.WeakValueDictionary[int, np.ndarray] = weakref.WeakValueDictionary()


def trust_neighbour_list(
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32]
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """Mark a list a backend built as valid; returns read-only views to pass on.

    A backend may refill the buffers behind them once no view is held (see
    the Fortran backend's buffers), which is why read-only views, not the
    buffers themselves, are trusted.
    """
    offsets, nbrs = offsets.view(), nbrs.view()
    offsets.flags.writeable = False
    nbrs.flags.writeable = False
    _TRUSTED_NBRS[id(nbrs)] = nbrs
    _TRUSTED_OFFSETS[id(nbrs)] = offsets
    return offsets, nbrs


def check_neighbour_list(
    offsets: ArrayLike, nbrs: ArrayLike, n: int
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """A CSR half list for ``n`` particles: offsets int64 (n+1,), nbrs int32 in [0, n)."""
    key = id(nbrs)
    if (_TRUSTED_NBRS.get(key) is nbrs and _TRUSTED_OFFSETS.get(key) is offsets
            and offsets.shape[0] == n + 1):
        return offsets, nbrs
    offsets = np.asarray(offsets)
    nbrs = np.asarray(nbrs)
    if offsets.dtype != np.int64:
        raise TypeError(f"offsets must be int64, got dtype {offsets.dtype}")
    if nbrs.dtype != np.int32:
        raise TypeError(f"nbrs must be int32, got dtype {nbrs.dtype}")
    if offsets.shape != (n + 1,):
        raise ValueError(
            f"offsets has shape {offsets.shape}, expected ({n + 1},) for {n} particles"
        )
    if nbrs.ndim != 1:
        raise ValueError(f"nbrs must be one-dimensional, got shape {nbrs.shape}")
    if offsets[0] != 0 or offsets[-1] != nbrs.shape[0] or np.any(np.diff(offsets) < 0):
        raise ValueError(
            "offsets must rise from 0 to len(nbrs) "
            f"(got offsets[0] = {offsets[0]}, offsets[-1] = {offsets[-1]}, len(nbrs) = {nbrs.size})"
        )
    if nbrs.size and (nbrs.min() < 0 or nbrs.max() >= n):
        raise ValueError(f"nbrs holds indices outside [0, {n})")
    return np.ascontiguousarray(offsets), np.ascontiguousarray(nbrs)


def check_method(method: str) -> str:
    """The neighbour method, ``"all_pairs"`` or ``"cells"`` (old ``"verlet"`` with a warning)."""
    if method in METHODS:
        return method
    return choices.resolve("neighbour_method", method)


def check_threads(n: int) -> int:
    """A thread count: an integer >= 1."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise TypeError(f"thread count must be an integer, got {n!r}")
    if n < 1:
        raise ValueError(f"thread count must be at least 1, got {n}")
    return int(n)


_SLOTS = terms.PAIR_SLOTS


def coefficient_block(av_alpha: float = 0.0, av_beta: float = 0.0,
                      coefficients: Mapping[str, float] | Array | None = None) -> Array:
    """The coefficient block of the rate pass as a read-only float64 array.

    A block this function returned before may be passed as ``coefficients``
    and is returned as it is (a model builds its block once).

    ``coefficients`` maps key names of :func:`vdwsph.terms.pair_coefficients`
    to values (an unknown name is a ``ValueError`` listing the known ones);
    Monaghan's two may instead come as ``av_alpha`` and ``av_beta``.
    """
    if isinstance(coefficients, np.ndarray):  # a block made before: checked once
        if coefficients.dtype != np.float64 or coefficients.shape != (len(_SLOTS),):
            raise ValueError(f"a coefficient block must be float64 of shape ({len(_SLOTS)},), "
                             f"got {coefficients.dtype} {coefficients.shape}")
        if av_alpha != 0.0 or av_beta != 0.0:
            raise ValueError("av_alpha and av_beta go into the coefficient block, not beside it")
        return coefficients
    given = dict(coefficients or {})
    unknown = sorted(set(given) - set(_SLOTS))
    if unknown:
        raise ValueError(f"unknown pair coefficient(s) {', '.join(unknown)}; the rate pass "
                         f"knows {', '.join(_SLOTS)}")
    for name, value in (("av_alpha", av_alpha), ("av_beta", av_beta)):
        if value != 0.0:
            if name in given:
                raise ValueError(f"{name} given twice (as an argument and in coefficients)")
            given[name] = value
    for name, value in given.items():
        if not _is_real(value):
            raise TypeError(f"{name} must be a real number, got {value!r}")
    block = np.array(list(terms.pair_values(given).values()), dtype=np.float64)
    block.flags.writeable = False
    return block


# ---------------------------------------------------------------- per pass
#
# One function per array-taking function of a backend (docs/engine.md): it
# runs that function's checks in a fixed order and returns the checked
# values (for ``neighbours`` and the pair passes together with the particle
# count ``n`` and the dimension ``dim``).


def kernel_inputs(r: ArrayLike, h: float, dim: int) -> Array:
    """Separations ``r`` (float64, >= 0) for the compiled kernels; ``h`` and ``dim`` checked."""
    r = as_f64("r", r, (None,))
    kernels.normalisation(h, dim)  # rejects h <= 0 and dimensions other than 1, 2, 3
    if np.any(r < 0):
        raise ValueError("kernel distances must be non-negative")
    return r


def kernel_id(kernel: int | str) -> int:
    """The kernel id the passes take (an index of vdwsph.kernels.KERNELS, or a name)."""
    return kernels.kernel_id(kernel)


@dataclass(slots=True)
class BoxInputs:
    """Checked positions (n, dim) and box, common to every pass."""

    x: Array
    n: int
    dim: int
    box: Array
    periodic: NDArray[np.bool_]


@dataclass(slots=True)
class ListInputs(BoxInputs):
    """:class:`BoxInputs` and a checked neighbour list, common to the pair passes."""

    offsets: NDArray[np.int64]
    nbrs: NDArray[np.int32]


@dataclass(slots=True)
class NeighbourInputs(BoxInputs):
    """Checked arguments of ``neighbours``."""

    cutoff: float
    method: str


def neighbour_inputs(
    x: ArrayLike, box: ArrayLike, periodic: ArrayLike, cutoff: float, method: str
) -> NeighbourInputs:
    """Positions inside the box, a known method, and a box that fits ``cutoff``."""
    x, n, dim = positions(x)
    method = check_method(method)
    box, periodic = check_box(box, periodic, cutoff, dim)
    check_inside(x, box)
    return NeighbourInputs(x, n, dim, box, periodic, float(cutoff), method)


@dataclass(slots=True)
class DensityInputs(ListInputs):
    """Checked arguments of ``densities``; ``H`` equals ``h`` when the long kernel is unused."""

    m: Array
    h: float
    H: float
    long_range: bool
    square_gradient: bool
    uses_H: bool
    kernel: int = 0


def density_inputs(
    x: ArrayLike, m: ArrayLike, box: ArrayLike, periodic: ArrayLike,
    offsets: ArrayLike, nbrs: ArrayLike,
    h: float, H: float | None, long_range: bool, square_gradient: bool,
    kernel: int | str = 0,
) -> DensityInputs:
    """The box is checked against the larger support in use."""
    x, n, dim = positions(x)
    m = as_f64("m", m, (n,))
    long_range = bool(long_range)
    square_gradient = bool(square_gradient)
    uses_H = long_range or square_gradient
    h, H = check_lengths(h, H, uses_H)
    box, periodic = check_box(box, periodic, max(h, H), dim)
    offsets, nbrs = check_neighbour_list(offsets, nbrs, n)
    return DensityInputs(
        x, n, dim, box, periodic, offsets, nbrs, m, h, H, long_range, square_gradient, uses_H,
        kernel_id(kernel),
    )


@dataclass(slots=True)
class GradientInputs(ListInputs):
    """Checked arguments of ``gradients``; ``v`` resp. ``T`` is ``None`` when not asked for."""

    v: Array | None
    m: Array
    rho: Array
    T: Array | None
    h: float
    velocity: bool
    temperature: bool
    kernel: int = 0


def gradient_inputs(
    x: ArrayLike, v: ArrayLike | None, m: ArrayLike, rho: ArrayLike, T: ArrayLike | None,
    box: ArrayLike, periodic: ArrayLike, offsets: ArrayLike, nbrs: ArrayLike,
    h: float, velocity: bool, temperature: bool, kernel: int | str = 0,
) -> GradientInputs:
    """Positive densities; ``v`` and ``T`` are checked only when their gradient is asked for."""
    x, n, dim = positions(x)
    m = as_f64("m", m, (n,))
    rho = as_f64("rho", rho, (n,))
    check_positive("rho", rho)
    velocity = bool(velocity)
    temperature = bool(temperature)
    v = as_f64("v", v, (n, dim)) if velocity else None
    T = as_f64("T", T, (n,)) if temperature else None
    h, _ = check_lengths(h, None, False)
    box, periodic = check_box(box, periodic, h, dim)
    offsets, nbrs = check_neighbour_list(offsets, nbrs, n)
    return GradientInputs(
        x, n, dim, box, periodic, offsets, nbrs, v, m, rho, T, h, velocity, temperature,
        kernel_id(kernel),
    )


@dataclass(slots=True)
class RateInputs(ListInputs):
    """Checked arguments of ``rates``.

    ``long_range`` tells whether ``p_long`` was given; only then are
    ``rho_long`` and ``tau_long_root`` checked (otherwise ``tau_long_root`` is ``None``
    and ``rho_long`` is passed on as given, unread).  ``H`` equals ``h`` when
    the long scale is off.
    """

    v: Array
    m: Array
    rho: Array
    rho_long: ArrayLike | None
    p_short: Array
    tau_short: Array | None
    p_long: Array | None
    tau_long_root: Array | None
    heat_flux: Array | None
    sound_speed: Array | None
    h: float
    H: float
    coefficients: Array
    """The coefficient block (float64, the order of :func:`vdwsph.terms.pair_coefficients`)."""
    long_range: bool
    kernel: int = 0

    def coefficient(self, name: str) -> float:
        """The value of the pair coefficient ``name`` (a ``[numerics]`` key) in the block."""
        return float(self.coefficients[_SLOTS[name]])

    @property
    def av_alpha(self) -> float:
        """Monaghan's alpha (slot ``av_alpha`` of the block)."""
        return self.coefficient("av_alpha")

    @property
    def av_beta(self) -> float:
        """Monaghan's beta (slot ``av_beta`` of the block)."""
        return self.coefficient("av_beta")


def rate_inputs(
    x: ArrayLike, v: ArrayLike, m: ArrayLike, rho: ArrayLike, rho_long: ArrayLike | None,
    p_short: ArrayLike, tau_short: ArrayLike | None,
    p_long: ArrayLike | None, tau_long_root: ArrayLike | None,
    heat_flux: ArrayLike | None, sound_speed: ArrayLike | None,
    box: ArrayLike, periodic: ArrayLike, offsets: ArrayLike, nbrs: ArrayLike,
    h: float, H: float | None, av_alpha: float = 0.0, av_beta: float = 0.0,
    kernel: int | str = 0, coefficients: Mapping[str, float] | Array | None = None,
) -> RateInputs:
    """Positive densities of each scale in use; ``tau_long_root`` only together with ``p_long``.

    The pair coefficients (:func:`vdwsph.terms.pair_coefficients`) come from
    ``coefficients`` by key name, a name left out at its declared default;
    ``av_alpha`` and ``av_beta`` are the two of Monaghan's viscosity, also
    accepted as arguments of their own (a name given both ways is an error).
    """
    x, n, dim = positions(x)
    v = as_f64("v", v, (n, dim))
    m = as_f64("m", m, (n,))
    rho = as_f64("rho", rho, (n,))
    check_positive("rho", rho)
    p_short = as_f64("p_short", p_short, (n,))
    tau_short = as_optional_f64("tau_short", tau_short, (n, dim, dim))
    heat_flux = as_optional_f64("heat_flux", heat_flux, (n, dim))
    sound_speed = as_optional_f64("sound_speed", sound_speed, (n,))
    block = coefficient_block(av_alpha, av_beta, coefficients)  # checked against the keys
    if block[_SLOTS["av_alpha"]] > 0 and sound_speed is None:
        raise ValueError("av_alpha > 0 needs sound_speed")
    long_range = p_long is not None
    if long_range:
        p_long = as_f64("p_long", p_long, (n,))
        tau_long_root = as_optional_f64("tau_long_root", tau_long_root, (n, dim))
        rho_long = as_f64("rho_long", rho_long, (n,))
        check_positive("rho_long", rho_long)
    elif tau_long_root is not None:
        raise ValueError(
            "tau_long_root was given without p_long; the long-range pass needs both"
        )
    h, H = check_lengths(h, H, long_range)
    box, periodic = check_box(box, periodic, max(h, H), dim)
    offsets, nbrs = check_neighbour_list(offsets, nbrs, n)
    return RateInputs(
        x, n, dim, box, periodic, offsets, nbrs, v, m, rho, rho_long, p_short, tau_short,
        p_long, tau_long_root, heat_flux, sound_speed, h, H, block, long_range,
        kernel_id(kernel),
    )


@dataclass(slots=True)
class ClosePairInputs(ListInputs):
    """Checked arguments of ``close_pairs``."""

    v: Array
    distance: float


def close_pair_inputs(
    x: ArrayLike, v: ArrayLike, box: ArrayLike, periodic: ArrayLike,
    offsets: ArrayLike, nbrs: ArrayLike, distance: float,
) -> ClosePairInputs:
    """The box is checked against ``distance``."""
    x, n, dim = positions(x)
    v = as_f64("v", v, (n, dim))
    box, periodic = check_box(box, periodic, distance, dim)
    offsets, nbrs = check_neighbour_list(offsets, nbrs, n)
    return ClosePairInputs(x, n, dim, box, periodic, offsets, nbrs, v, float(distance))


@dataclass(slots=True)
class ShiftInputs(ListInputs):
    """Checked arguments of ``shifts`` (particle shifting, :mod:`vdwsph.shifting`)."""

    m: Array
    h: float
    strength: float
    on: float
    off: float
    min_density: float
    kernel: int = 0


def shift_inputs(
    x: ArrayLike, m: ArrayLike, box: ArrayLike, periodic: ArrayLike,
    offsets: ArrayLike, nbrs: ArrayLike, h: float, strength: float,
    on: float = 0.05, off: float = 0.1, min_density: float = 0.0, kernel: int | str = 0,
) -> ShiftInputs:
    """Positive masses; a finite strength; switch thresholds 0 <= on < off; min_density >= 0.

    The box is checked against ``h``, the support of the shift's kernel sums.
    """
    x, n, dim = positions(x)
    m = as_f64("m", m, (n,))
    check_positive("m", m)
    h, _ = check_lengths(h, None, False)
    values = []
    for name, value in (("strength", strength), ("on", on), ("off", off),
                        ("min_density", min_density)):
        if not _is_real(value):
            raise TypeError(f"{name} must be a real number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        values.append(float(value))
    strength, on, off, min_density = values
    if not 0.0 <= on < off:
        raise ValueError(f"the switch needs 0 <= on < off, got on = {on:g}, off = {off:g}")
    if min_density < 0.0:
        raise ValueError(f"min_density must be >= 0, got {min_density:g}")
    box, periodic = check_box(box, periodic, h, dim)
    offsets, nbrs = check_neighbour_list(offsets, nbrs, n)
    return ShiftInputs(x, n, dim, box, periodic, offsets, nbrs, m, h, strength, on, off,
                       min_density, kernel_id(kernel))
