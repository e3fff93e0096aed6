"""Time steppers, boundaries and elastic hard collisions.

Two second-order explicit schemes advance (x, v, u):

- ``heun``: the improved Euler predictor-corrector the authors used
  (two rate evaluations per step);
- ``kick_drift_kick`` (formerly ``verlet``, still accepted with a warning):
  velocity Verlet.  The rates at the new positions are evaluated
  with the velocity and energy predicted to the end of the step (the energy
  equation and viscosity depend on v), so the scheme stays second order; one
  evaluation per step when nothing modified the state in between.

Both take an optional ``hook`` that the model calls between the density pass
and the EOS of an evaluation (Heun: the one at the start of the step;
kick-drift-kick: the one at the predicted end of the step); the thermostat
acts there, so it costs no extra evaluation.

Every per-particle pass of a step (kicks and drift, boundaries, the check
for non-finite rates, the bounces) runs through the model's backend
instance, on its threads: the NumPy backend's run without compiled code.
"""

from __future__ import annotations

import numpy as np

from vdwsph import choices
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend
from vdwsph.model import Fields, Hook, Model, StabilityError
from vdwsph.state import State

__all__ = ["INTEGRATORS", "Integrator", "Heun", "KickDriftKick", "make_integrator"]



def apply_boundaries(x: np.ndarray, v: np.ndarray, box: np.ndarray, periodic: np.ndarray,
                     backend: Backend | None = None) -> int:
    """Wrap periodic axes into [0, L); reflect positions and velocities at walls, in place.

    The boundary pass of ``backend`` (the NumPy reference's without one; every
    backend gives the bits of :func:`apply_boundaries_numpy`).  Returns the
    first flat index i * dim + a of a coordinate that is then not finite or
    outside [0, L] (a particle that escaped: see :func:`check_inside`), or -1.
    """
    if backend is None:
        from vdwsph.backends.numpy_backend import NumpyBackend

        backend = NumpyBackend()
    return backend.boundaries(x, v, box, np.ascontiguousarray(periodic, dtype=bool))


def apply_boundaries_numpy(x: np.ndarray, v: np.ndarray, box: np.ndarray,
                           periodic: np.ndarray) -> None:
    """Reference of :func:`apply_boundaries` (without the escape search)."""
    for a in range(x.shape[1]):
        col, vel, length = x[:, a], v[:, a], box[a]
        if periodic[a]:
            np.mod(col, length, out=col)
            col[col >= length] = 0.0  # mod can round up to L itself
            continue
        low, high = col < 0.0, col > length
        col[low] = -col[low]
        col[high] = 2.0 * length - col[high]
        vel[low | high] *= -1.0


def hard_collisions(state: State, model: Model, distance: float,
                    log: list | None = None) -> int:
    """Elastic bounce of approaching pairs closer than ``distance``; returns how many.

    The normal component of the relative velocity is reversed with the impulse
    2 m_i m_j / (m_i + m_j) (v_ij . n), conserving momentum and kinetic energy.
    Pairs are bounced in list order (compiled, :func:`bounce_numpy` is the
    reference); one bounced earlier in a step may no longer approach.  With a
    ``log`` list, each bounce appends ``(i, j, x_i, r_ij, dp_i)``: the
    particles, x_i, the minimum-image r_ij = x_i - x_j and the momentum given
    to i (j receives -dp_i); the collisions' momentum flux is computed from it.
    """
    if distance <= 0:
        return 0
    nl = model.neighbours
    nl.update(state.x, state.box, state.periodic)
    offsets, nbrs = nl.sublist(distance)
    be = model.backend
    i, j = be.close_pairs(chk.close_pair_inputs(
        state.x, state.v, state.box, state.periodic, offsets, nbrs, distance
    ))
    if len(i) == 0:
        return 0
    applied, d, dp = be.bounce(state.x, state.v, state.m, state.box, state.periodic, i, j)
    if log is not None:
        for b in range(len(applied)):
            k = applied[b]
            log.append((int(i[k]), int(j[k]), state.x[i[k]].copy(), d[b].copy(), dp[b].copy()))
    return len(i)


def bounce_numpy(x: np.ndarray, v: np.ndarray, m: np.ndarray, box: np.ndarray,
                 periodic: np.ndarray, i: np.ndarray, j: np.ndarray,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference of the compiled bounce loop: pairs (i[k], j[k]) in order, v in place.

    Returns the indices k of the pairs that bounced, their minimum-image
    r_ij = x_i - x_j and the momentum each gave to i.
    """
    applied, ds, dps = [], [], []
    for k, (a, b) in enumerate(zip(i.tolist(), j.tolist(), strict=True)):
        d = x[a] - x[b]
        d[periodic] -= box[periodic] * np.rint(d[periodic] / box[periodic])
        r = np.sqrt(d @ d)
        if r == 0.0:
            continue
        n = d / r
        vn = (v[a] - v[b]) @ n
        if vn >= 0.0:  # an earlier bounce in this list already separated them
            continue
        impulse = 2.0 * m[a] * m[b] / (m[a] + m[b]) * vn
        v[a] -= impulse / m[a] * n
        v[b] += impulse / m[b] * n
        applied.append(k)
        ds.append(d)
        dps.append(-impulse * n)
    dim = x.shape[1]
    return (np.array(applied, np.int32), np.reshape(ds, (-1, dim)), np.reshape(dps, (-1, dim)))


def check_inside(state: State, first_outside: int) -> None:
    """StabilityError for a particle that left the box (a step far too large for it).

    ``first_outside`` is what :func:`apply_boundaries` returned for the state.
    """
    if first_outside < 0:
        return
    k, a = divmod(first_outside, state.dim)
    raise StabilityError(
        f"step {state.step}: particle {k} escaped the box along axis {a} "
        f"(x = {state.x[k, a]:.6g}, box length {state.box[a]:.6g}, speed "
        f"{np.linalg.norm(state.v[k]):.4g}); reduce the time step",
        (k,),
    )


def _check_finite(state: State, fields: Fields, backend: Backend) -> None:
    k = backend.first_nonfinite(np.ascontiguousarray(fields.acc, dtype=np.float64),
                                np.ascontiguousarray(fields.dudt, dtype=np.float64))
    if k < 0:
        return
    raise StabilityError(
        f"step {state.step}: particle {k} has a non-finite acceleration or energy rate; "
        "reduce the time step or strengthen the repulsion (heavier particles)",
        (k,),
    )


class Integrator:
    """Base class: advances a state by one step.

    ``rates`` caches (acc, dudt) valid for the current state when the scheme
    has them (kick-drift-kick); it is part of a checkpoint so a resumed run
    continues with the same numbers.
    """

    name = ""
    hook_at_start = True  # the hook (thermostat) acts in the start-of-step evaluation

    def __init__(self, model: Model,
                 hard_collision: float = choices.DEFAULTS["hard_collision"]):
        self.model = model
        self.hard_collision = float(hard_collision)
        self.rates: tuple[np.ndarray, np.ndarray] | None = None
        self.collisions = 0
        self.collision_log: list | None = None  # a list to record bounces in (hard_collisions)
        # The step's last evaluation, when it was made at the step's final positions.
        self._last: tuple[Fields, np.ndarray, np.ndarray] | None = None

    @property
    def backend(self) -> Backend:
        """The backend instance that runs the per-particle passes: the model's."""
        return self.model.backend

    @property
    def threads(self) -> int:
        """Threads of the per-particle passes: those of the model's backend."""
        return self.model.backend.threads

    def invalidate(self) -> None:
        """The state was modified from outside: cached rates are stale."""
        self.rates = None
        self._last = None

    def evaluated_at(self, state: State) -> Fields | None:
        """The last evaluation's fields if it was made at ``state``'s positions and box.

        Densities in them are those of ``state``; temperature, pressures and
        gradients are those of the v and u the evaluation saw
        (:meth:`Model.refresh` brings them up to date).  ``None`` otherwise.
        """
        if self._last is None:
            return None
        fields, x, box = self._last
        if np.array_equal(x, state.x) and np.array_equal(box, state.box):
            return fields
        return None

    def evaluate(self, state: State, hook: Hook | None = None) -> Fields:
        """Rates of ``state`` (``hook`` may modify u after the densities)."""
        fields = self.model.evaluate(state, hook)
        _check_finite(state, fields, self.backend)
        return fields

    def _start(self, state: State, hook: Hook | None) -> tuple[np.ndarray, np.ndarray]:
        if self.rates is not None and hook is None:
            return self.rates
        f0 = self.evaluate(state, hook)
        return f0.acc, f0.dudt

    def step(self, state: State, dt: float, hook: Hook | None = None) -> None:
        raise NotImplementedError

    def state_dict(self) -> dict:
        """What a checkpoint needs to continue this integrator with the same numbers: its
        name, the collision count and the cached rates (acc, dudt) when it has them.

        The arrays are the cached ones (not copies); :meth:`load_state` takes the dict back.
        """
        d: dict = {"name": self.name, "collisions": int(self.collisions)}
        if self.rates is not None:
            d["rates_acc"], d["rates_dudt"] = self.rates
        return d

    def load_state(self, d: dict) -> None:
        """Continue from :meth:`state_dict` (as read back from a checkpoint).

        Raises ``ValueError`` for the state of another integrator (its rates would not be
        this one's).  The fields of the last evaluation are not kept: the next query
        evaluates them.
        """
        from vdwsph.choices import RENAMED

        renamed = RENAMED.get("integrator", {})
        name = d.get("name")
        if name is not None and renamed.get(name, name) != renamed.get(self.name, self.name):
            raise ValueError(f"the checkpoint holds the state of the {name!r} integrator, "
                             f"not of {self.name!r}")
        self.collisions = int(d.get("collisions", 0))
        if "rates_acc" in d:
            self.rates = (np.asarray(d["rates_acc"]), np.asarray(d["rates_dudt"]))
        else:
            self.rates = None
        self._last = None


class Heun(Integrator):
    """Improved Euler: y* = y + dt f(y); y' = y + dt/2 (f(y) + f(y*))."""

    name = "heun"

    def step(self, state: State, dt: float, hook: Hook | None = None) -> None:
        acc0, dudt0 = self._start(state, hook)
        be = self.backend
        pred = State(state.x + dt * state.v, state.v + dt * acc0, state.u + dt * dudt0,
                     state.m, state.box, state.periodic, state.step, state.time)
        check_inside(pred, apply_boundaries(pred.x, pred.v, pred.box, pred.periodic, be))
        f1 = self.evaluate(pred)
        # Corrector from the start state; positions move with the mean velocity.
        new = State(state.x + dt * state.v + (0.5 * dt * dt) * acc0,
                    state.v + 0.5 * dt * (acc0 + f1.acc), state.u + 0.5 * dt * (dudt0 + f1.dudt),
                    state.m, state.box, state.periodic, state.step, state.time)
        check_inside(new, apply_boundaries(new.x, new.v, new.box, new.periodic, be))
        state.x[:], state.v[:], state.u[:] = new.x, new.v, new.u
        self.collisions += hard_collisions(state, self.model, self.hard_collision,
                                           self.collision_log)
        self.rates = None
        self._last = None
        state.step += 1
        state.time += dt


class KickDriftKick(Integrator):
    """Velocity Verlet (kick-drift-kick) with predicted v and u for the new rates.

    One evaluation per step, also under a thermostat: the hook acts on the
    predicted end-of-step state inside that evaluation, and the energy it adds
    or removes is carried over to the final u, so the cached rates stay
    consistent with the state to the order of the scheme.
    """

    name = "kick_drift_kick"
    hook_at_start = False

    def step(self, state: State, dt: float, hook: Hook | None = None) -> None:
        acc0, dudt0 = (np.ascontiguousarray(a, dtype=np.float64)
                       for a in self._start(state, None))
        # The last evaluation's other fields may go before the next one is made (at 10^6
        # particles they are a third of a run's memory); a later query re-evaluates.
        self._last = None
        half = 0.5 * dt
        be = self.backend
        # Work on a new state so that a failed evaluation leaves ``state`` as it was.
        # v + dt/2 a, then x + dt v (the backend's drift_step, in one pass when compiled).
        new = State(np.empty_like(state.x), np.empty_like(state.v), np.empty_like(state.u),
                    state.m, state.box, state.periodic, state.step, state.time)
        pred = State(new.x, np.empty_like(new.v), np.empty_like(new.u), new.m,
                     new.box, new.periodic, new.step, new.time)
        # Kick, drift, boundaries and the predictor kick in one pass (the bits
        # of the four in turn).
        escaped = be.drift_step(
            state.x, state.v, state.u, acc0, dudt0, dt, new.box,
            np.ascontiguousarray(new.periodic, dtype=bool), new.x, new.v, new.u,
            pred.v, pred.u)
        check_inside(new, escaped)
        collisions = hard_collisions(new, self.model, self.hard_collision, self.collision_log)
        if collisions:  # bounces changed new.v: predict from the bounced velocities
            be.kick(new.v, new.u, acc0, dudt0, half, pred.v, pred.u)
        u_pred = pred.u.copy() if hook is not None else None
        f1 = self.evaluate(pred, hook)
        # state.x = new.x and the last kick, in one pass.
        be.end_step(new.x, new.v, new.u, f1.acc, f1.dudt, half, state.x, state.v, state.u)
        if u_pred is not None:
            state.u += pred.u - u_pred  # the thermostat's change of the predicted energy
        state.step += 1
        state.time += dt
        self.collisions += collisions
        self.rates = (f1.acc, f1.dudt)
        self._last = (f1, new.x, state.box.copy())


INTEGRATORS: dict[str, type[Integrator]] = {
    cls.name: cls for cls in (Heun, KickDriftKick)
}
assert tuple(INTEGRATORS) == choices.INTEGRATORS


def make_integrator(name: str, model: Model,
                    hard_collision: float = choices.DEFAULTS["hard_collision"]) -> Integrator:
    """Integrator by name: ``"heun"`` or ``"kick_drift_kick"`` (old ``"verlet"`` with a warning)."""
    return INTEGRATORS[choices.resolve("integrator", name)](model, hard_collision)
