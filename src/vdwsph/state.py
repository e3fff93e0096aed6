"""Particle state: structure of arrays, float64, in scaled units."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["State"]

Array = NDArray[np.float64]


@dataclass
class State:
    """Everything that defines a configuration at one instant.

    Attributes (scaled units, N particles in ``dim`` dimensions):
        x: positions, shape (N, dim); periodic coordinates in [0, box).
        v: velocities, shape (N, dim).
        u: specific internal energy, shape (N,).
        m: masses, shape (N,).
        box: box lengths, shape (dim,).
        periodic: per-axis periodicity, shape (dim,) bool; other axes are walls.
        step: number of time steps taken.
        time: simulated time.
    """

    x: Array
    v: Array
    u: Array
    m: Array
    box: Array
    periodic: NDArray[np.bool_]
    step: int = 0
    time: float = 0.0
    extra: dict[str, Array] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        self.v = np.ascontiguousarray(self.v, dtype=np.float64)
        self.u = np.ascontiguousarray(self.u, dtype=np.float64)
        self.m = np.ascontiguousarray(self.m, dtype=np.float64)
        self.box = np.ascontiguousarray(self.box, dtype=np.float64)
        self.periodic = np.ascontiguousarray(self.periodic, dtype=bool)
        n, dim = self.x.shape
        if dim not in (2, 3):
            raise ValueError(f"positions must have 2 or 3 columns, got {dim}")
        for name, arr, shape in (
            ("v", self.v, (n, dim)),
            ("u", self.u, (n,)),
            ("m", self.m, (n,)),
            ("box", self.box, (dim,)),
            ("periodic", self.periodic, (dim,)),
        ):
            if arr.shape != shape:
                raise ValueError(f"state.{name} has shape {arr.shape}, expected {shape}")

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return self.x.shape[1]

    def copy(self) -> State:
        """A deep copy."""
        return State(
            self.x.copy(), self.v.copy(), self.u.copy(), self.m.copy(), self.box.copy(),
            self.periodic.copy(), self.step, self.time,
            {k: a.copy() for k, a in self.extra.items()},
        )
