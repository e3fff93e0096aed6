"""Backend objects over the function-style backend modules (a bridge, to be removed).

Until ``fortran_backend`` and ``cython_backend`` define their
``FortranBackend`` and ``CythonBackend`` classes, :func:`vdwsph.backends.create`
wraps their module functions in :class:`LegacyModuleBackend`: the same
methods as the classes, taking the input dataclasses of
:mod:`vdwsph.backends._checks`.  Those modules keep their thread count in
module state, so each call sets it first under one lock: two instances with
different thread counts then give their own results, one call at a time.
Once the classes exist this module is not used.
"""

from __future__ import annotations

import threading
from types import ModuleType

from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend, Densities
from vdwsph.backends.particle_passes import CompiledParticlePasses

__all__ = ["LegacyModuleBackend", "adapter_class"]

_LOCK = threading.RLock()


class LegacyModuleBackend(CompiledParticlePasses, Backend):
    """A backend instance whose pair passes are a function-style module's."""

    module: ModuleType

    def _call(self, name: str, *args, **kwargs):
        with _LOCK:
            self.module.set_threads(self.threads)
            return getattr(self.module, name)(*args, **kwargs)

    def release_workspace(self) -> None:
        with _LOCK:
            self.module.release_workspace()

    def kernel(self, r, h, dim, kind=0):
        return self._call("kernel", r, h, dim, kind)

    def neighbours(self, a: chk.NeighbourInputs):
        # The old modules name the all-pairs search "verlet".
        codes = getattr(self.module, "_METHOD_CODES", None)
        if codes is not None:
            codes.setdefault("all_pairs", codes.get("verlet", 0))
        return self._call("neighbours", a.x, a.box, a.periodic, a.cutoff, a.method)

    def densities(self, a: chk.DensityInputs, store=None) -> Densities:
        return Densities(*self._call(
            "densities", a.x, a.m, a.box, a.periodic, a.offsets, a.nbrs, a.h, a.H,
            a.long_range, a.square_gradient, store=store, kernel=a.kernel))

    def gradients(self, a: chk.GradientInputs):
        return self._call("gradients", a.x, a.v, a.m, a.rho, a.T, a.box, a.periodic,
                          a.offsets, a.nbrs, a.h, a.velocity, a.temperature, kernel=a.kernel)

    def rates(self, a: chk.RateInputs, store=None):
        return self._call(
            "rates", a.x, a.v, a.m, a.rho, a.rho_long, a.p_short, a.tau_short, a.p_long,
            a.tau_long_root, a.heat_flux, a.sound_speed, a.box, a.periodic, a.offsets,
            a.nbrs, a.h, a.H, a.av_alpha, a.av_beta, store=store, kernel=a.kernel)

    def close_pairs(self, a: chk.ClosePairInputs):
        return self._call("close_pairs", a.x, a.v, a.box, a.periodic, a.offsets, a.nbrs,
                          a.distance)

    def variable_h_passes(self):
        from vdwsph.adaptive_passes import PASSES

        return PASSES[self.name]


_ADAPTERS: dict[str, type[LegacyModuleBackend]] = {}


def adapter_class(name: str, module: ModuleType) -> type[LegacyModuleBackend]:
    """The backend class over ``module``'s functions (one class per backend name)."""
    cls = _ADAPTERS.get(name)
    if cls is None:
        cls = type(f"Legacy{name.capitalize()}Backend", (LegacyModuleBackend,),
                   {"name": name, "compiled": True, "module": module})
        _ADAPTERS[name] = cls
    return cls


