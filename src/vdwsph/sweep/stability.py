"""Each member's time step against the stability limits of its initial state.

A fixed ``numerics.dt`` above one of the limits the engine estimates for the
initial state (:meth:`vdwsph.model.Model.stable_time_step`: CFL, viscous,
conductive) stops that member at step 0 (``Simulation.check_time_step``).
A sweep is checked before anything runs, so such a member is an error of the
sweep file (naming the member and ``numerics.dt``), not a failed member found
hours later; ``sph-sweep --dry-run`` prints every member's limits against its
dt.  Members with ``numerics.adaptive_dt = true`` choose their steps from the
limits and are never refused.

A dt below the initial limits may still cross them later (the limits fall as
the fluid separates): the run then warns, and stops when dt stays above 1.5 x
a limit for 100 steps (the engine's guard); those members are recorded as
failed when they run.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from vdwsph.sweep.spec import Member, Sweep, SweepError

__all__ = ["MemberLimits", "member_limits", "initial_limits", "check_limits"]


@dataclass(frozen=True)
class MemberLimits:
    """The initial stability limits of one member against its time step.

    ``limits`` maps each cause ("cfl", "viscous", "conductive") to its limit
    (scaled time); ``dt`` is the scene's step (the first step and reference
    step when ``adaptive``); ``first_step`` the step actually taken first
    (``dt`` unless adaptive); ``error`` the message of an initial state that
    cannot even be evaluated (then ``limits`` is empty).
    """

    member: Member
    dt: float
    adaptive: bool
    first_step: float
    limits: dict[str, float] = field(default_factory=dict)
    error: str = ""

    @property
    def cause(self) -> str:
        """The cause of the smallest limit ("" without limits)."""
        return min(self.limits, key=self.limits.__getitem__) if self.limits else ""

    @property
    def limit(self) -> float:
        """The smallest limit (inf without limits)."""
        return min(self.limits.values()) if self.limits else float("inf")

    @property
    def ratio(self) -> float:
        """dt over the smallest limit (0 without limits)."""
        return self.dt / self.limit if self.limits else 0.0

    @property
    def refused(self) -> bool:
        """Whether the member cannot start: a fixed dt above a limit, or a broken state."""
        return bool(self.error) or (not self.adaptive and self.ratio > 1.0)

    def values_text(self) -> str:
        """``cfl 0.00123, viscous 0.0421, conductive 0.000656``."""
        return ", ".join(f"{k} {v:.3g}" for k, v in self.limits.items())

    def summary(self) -> str:
        """One line for the dry run: the limits and dt's place among them."""
        if self.error:
            return f"initial state unusable: {self.error}"
        text = f"limits {self.values_text()}"
        if self.adaptive:
            return text + f"; adaptive, first step {self.first_step:.3g}"
        verdict = " ABOVE: refused" if self.ratio > 1.0 else ""
        return text + f"; dt {self.dt:g} = {self.ratio:.2f} x the {self.cause} limit{verdict}"

    def problem(self) -> str:
        """The error line of a refused member ("" when it may start)."""
        if self.error:
            return f"{self.member_name()}: the initial state is unstable: {self.error}"
        if not self.refused:
            return ""
        return (f"{self.member_name()}: numerics.dt: {self.dt:g} is above the {self.cause} "
                f"stability limit {self.limit:.3g} of the initial state ({self.ratio:.2f} x; "
                f"limits: {self.values_text()}): the member would stop at step 0; use a "
                "smaller numerics.dt or numerics.adaptive_dt = true")

    def member_name(self) -> str:
        return f"member {self.member.index}"


def member_limits(member: Member, sim) -> MemberLimits:
    """The limits of the simulation ``sim`` of ``member`` at its initial state."""
    from vdwsph import StabilityError

    dt, adaptive = float(sim.dt), bool(sim.adaptive_dt)
    try:
        limits = dict(sim.model.stable_time_step(sim.state, sim.fields()))
        first = float(sim.next_dt()) if adaptive else dt
    except StabilityError as exc:
        return MemberLimits(member, dt, adaptive, dt, {}, str(exc))
    return MemberLimits(member, dt, adaptive, first, limits)


def initial_limits(sweep: Sweep, members: Iterable[Member] | None = None
                   ) -> list[MemberLimits]:
    """:func:`member_limits` of every member of ``sweep`` (or of ``members``), each from
    its resolved scene's initial state with the sweep's backend and threads."""
    from vdwsph.runner import simulation_from_scene

    out = []
    for member in sweep.members if members is None else members:
        sim = simulation_from_scene(member.scene, sweep.backend, sweep.threads)
        out.append(member_limits(member, sim))
    return out


def check_limits(sweep: Sweep, members: Iterable[Member] | None = None,
                 found: Iterable[MemberLimits] | None = None) -> list[MemberLimits]:
    """Raise :class:`SweepError` naming every member (of ``members``, default all)
    whose fixed dt is above a limit of its initial state, or whose initial state
    cannot be evaluated; else return the limits.  ``found``: limits already
    computed (by the dry run), instead of computing them."""
    limits = list(found) if found is not None else initial_limits(sweep, members)
    problems = [m.problem() for m in limits if m.refused]
    if problems:
        raise SweepError([f"{sweep.source}: {p}" for p in problems])
    return limits
