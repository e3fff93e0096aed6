"""Variable smoothing length (grad-h SPH): kernel sums, forces, conservation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import positional

from vdwsph import adaptive, kernels
from vdwsph.adaptive_model import AdaptiveModel
from vdwsph.adaptive_neighbours import AdaptiveNeighbourList, per_particle_pairs
from vdwsph.fluid import water
from vdwsph.initial import lattice_positions
from vdwsph.model import Model
from vdwsph.simulation import Simulation
from vdwsph.state import State

ref = positional("numpy")


def contrast_config(dim: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dense jittered block beside a sparse one, and one particle far from both (walls)."""
    rng = np.random.default_rng(seed)
    side = 4 if dim == 2 else 3
    count = (side**dim, dim)
    dense = lattice_positions([0.7 * side] * dim, [side] * dim) + rng.uniform(-0.1, 0.1, count)
    sparse = lattice_positions([2.0 * side] * dim, [side] * dim) + rng.uniform(-0.3, 0.3, count)
    sparse[:, 0] += 0.7 * side + 0.4
    lone = np.full((1, dim), 0.5 * side)
    lone[0, 0] = 0.7 * side + 2.0 * side + 9.0
    x = np.vstack([dense, sparse, lone]) + 1.0
    m = 0.4 * (1.0 + 0.1 * rng.uniform(-1, 1, len(x)))
    box = x.max(axis=0) + 1.0
    return x, m, box


def all_pairs(x: np.ndarray, box: np.ndarray, periodic: np.ndarray):
    offsets, nbrs = ref.neighbours(x, box, periodic, 0.49 * float(box.min()) if periodic.any()
                                   else float(np.ptp(x, axis=0).max()) * 2.0, "all_pairs")
    return adaptive.listed_pairs(x, box, periodic, offsets, nbrs)


# ------------------------------------------------------------ kernel sums


@pytest.mark.parametrize("kernel", ["lucy", "wendland_c2"])
@pytest.mark.parametrize("dim", [2, 3])
def test_uniform_lattice_gives_the_fixed_h_density(dim: int, kernel: str) -> None:
    """On a perfect lattice every particle solves the same h; its density is the fixed-h one."""
    k, spacing, eta = (10, 0.8, 2.0) if dim == 2 else (7, 0.8, 1.6)
    if kernel != "lucy":
        eta *= 1.4  # a Wendland kernel needs more neighbours for the same accuracy
    L = k * spacing
    x = lattice_positions([L] * dim, [k] * dim)
    n = len(x)
    m = np.full(n, 0.4)
    box, per = np.full(dim, L), np.ones(dim, bool)
    p = all_pairs(x, box, per)
    kid = kernels.kernel_id(kernel)
    s = adaptive.solve_smoothing(p, m, eta, dim, 0.5, 0.45 * L, kernel=kid)
    assert np.ptp(s.h) < 1e-12 * s.h[0]
    assert (s.clamped == 0).all()
    # the relation the solve imposes, and the closed form at the lattice density
    np.testing.assert_allclose(s.h, eta * (m / s.rho) ** (1 / dim), rtol=1e-12)
    # with 13 (2D) and 17 (3D) neighbours a Wendland C2 lattice sum was 2% and 8.5% off
    assert abs(s.h[0] / (eta * spacing) - 1) < 0.01
    offsets, nbrs = ref.neighbours(x, box, per, float(s.h[0]) + 0.1, "all_pairs")
    rho_fixed = ref.densities(x, m, box, per, offsets, nbrs, float(s.h[0]), None, False, False,
                              kernel=kid)[0]
    np.testing.assert_allclose(s.rho, rho_fixed, rtol=1e-12)


def test_density_step_gives_h_in_each_phase_from_eta() -> None:
    """Lattices of spacings 0.7 and 2.1 side by side (2D): h_i = eta s in each, away from steps."""
    dim, eta = 2, 2.0
    dense = lattice_positions([0.7 * 30, 0.7 * 30], [30, 30])
    dense = dense[dense[:, 0] < 0.7 * 15]
    sparse = lattice_positions([2.1 * 10, 2.1 * 10], [10, 10])
    sparse = sparse[sparse[:, 0] < 2.1 * 5] + [0.7 * 15, 0.0]
    x = np.vstack([dense, sparse])
    box, per = np.full(2, 21.0), np.ones(2, bool)
    m = np.full(len(x), 0.4)
    offsets, nbrs = per_particle_pairs(x, box, per, np.full(len(x), 9.0))
    p = adaptive.listed_pairs(x, box, per, offsets, nbrs)
    s = adaptive.solve_smoothing(p, m, eta, dim, 0.3, 9.0)
    xs = x[:, 0]
    inner_dense = (np.abs(xs - 5.25) < 1.5)          # > 3.5 from both steps, h there ~ 1.4
    inner_sparse = (np.abs(xs - 15.75) < 0.5)        # > 4.7 from both steps, h there ~ 4.2
    for sel, spacing in ((inner_dense, 0.7), (inner_sparse, 2.1)):
        assert sel.sum() > 5
        assert np.ptp(s.h[sel]) < 1e-9 * s.h[sel].mean()
        assert abs(s.h[sel].mean() / (eta * spacing) - 1) < 0.01
    assert s.h[inner_sparse].mean() / s.h[inner_dense].mean() == pytest.approx(3.0, rel=0.01)


@pytest.mark.parametrize("dim", [2, 3])
def test_omega_is_one_minus_dh_drho_times_the_h_derivative(dim: int) -> None:
    """Omega from the solve against a finite difference of the summation density in h."""
    x, m, box = contrast_config(dim)
    per = np.zeros(dim, bool)
    p = all_pairs(x, box, per)
    s = adaptive.solve_smoothing(p, m, 2.0, dim, 0.3, 6.0)
    free = s.clamped == 0
    eps = 1e-6 * s.h
    up = adaptive._sums(p, m, s.h + eps, dim, False)[0]
    down = adaptive._sums(p, m, s.h - eps, dim, False)[0]
    drho_dh = (up - down) / (2 * eps)
    omega = 1.0 + s.h / (dim * s.rho) * drho_dh
    np.testing.assert_allclose(s.omega[free], omega[free], rtol=1e-7)
    assert s.clamped[-1] == 1 and s.omega[-1] == 1.0  # the lone particle sits at h_max


def test_bad_bracket_is_a_clear_error() -> None:
    x, m, box = contrast_config(2)
    p = all_pairs(x, box, np.zeros(2, bool))
    with pytest.raises(ValueError, match="below h_min"):
        adaptive.solve_smoothing(p, m, 2.0, 2, 1.0, 6.0, cap=np.full(len(m), 0.5))


# ------------------------------------------------------------ forces


def _energy_and_rates(x, v, m, box, per, dim, eta, ratio, K, gamma, a, h_min, h_max, kernel=0):
    p = all_pairs(x, box, per)
    s = adaptive.solve_smoothing(p, m, eta, dim, h_min, h_max, kernel=kernel)
    L = adaptive.solve_smoothing(p, m, eta * ratio, dim, h_min * ratio, h_max * ratio,
                                 kernel=kernel)
    energy = float(np.sum(m * (K * s.rho ** (gamma - 1) / (gamma - 1) - a * L.rho)))
    acc, dudt = adaptive.rates(p, v, m, dim, s.rho, s.omega, s.h, K * s.rho**gamma, None,
                               L.rho, L.omega, L.h, -a * L.rho**2, kernel=kernel)
    return energy, acc, dudt, s, L


@pytest.mark.parametrize("dim, kernel", [(2, 0), (3, 0), (3, 2)])
def test_grad_h_force_is_minus_the_gradient_of_the_energy(dim: int, kernel: int) -> None:
    """U = sum m (e(rho) - a rho_L), p = rho^2 de/drho: m_i acc_i = -dU/dx_i (differences)."""
    x, m, box = contrast_config(dim, seed=1)
    per = np.zeros(dim, bool)
    v = np.zeros_like(x)
    args = (dim, 2.0, 2.0, 3.0e3, 2.0, 50.0, 0.3, 6.0, kernel)
    _, acc, _, s, L = _energy_and_rates(x, v, m, box, per, *args)
    assert (s.clamped == 0).sum() > 0.8 * len(m) and s.clamped[-1] == 1  # grad-h terms matter
    assert np.abs(s.omega - 1).max() > 0.05
    eps = 1e-6
    for i in (0, 5, len(m) // 2, len(m) - 3, len(m) - 1):
        for axis in range(dim):
            xp, xm = x.copy(), x.copy()
            xp[i, axis] += eps
            xm[i, axis] -= eps
            up = _energy_and_rates(xp, v, m, box, per, *args)[0]
            down = _energy_and_rates(xm, v, m, box, per, *args)[0]
            force = -(up - down) / (2 * eps)
            scale = np.abs(m[:, None] * acc).max()
            assert m[i] * acc[i, axis] == pytest.approx(force, abs=1e-6 * scale)


@pytest.mark.parametrize("dim", [2, 3])
def test_energy_rate_is_p_over_rho_squared_times_the_density_rate(dim: int) -> None:
    """du_i/dt = (p_i/rho_i^2) drho_i/dt + (p_Li/rho_Li^2) drho_Li/dt (drho/dt by differences)."""
    x, m, box = contrast_config(dim, seed=2)
    per = np.zeros(dim, bool)
    v = np.random.default_rng(5).normal(0, 1, x.shape)
    args = (dim, 2.0, 2.0, 3.0e3, 2.0, 50.0, 0.3, 6.0)
    _, _, dudt, s, L = _energy_and_rates(x, v, m, box, per, *args)
    eps = 1e-6
    up = _energy_and_rates(x + eps * v, v, m, box, per, *args)
    down = _energy_and_rates(x - eps * v, v, m, box, per, *args)
    drho = (up[3].rho - down[3].rho) / (2 * eps)
    drho_l = (up[4].rho - down[4].rho) / (2 * eps)
    expected = 3.0e3 * s.rho ** (2.0 - 2) * drho - 50.0 * drho_l
    np.testing.assert_allclose(dudt, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_every_term_conserves_momentum_and_energy(dim: int) -> None:
    """All pressure parts, heat and Monaghan viscosity: sum m acc = 0, sum m (v.acc + dudt) = 0."""
    x, m, box = contrast_config(dim, seed=3)
    n = len(m)
    rng = np.random.default_rng(9)
    per = np.zeros(dim, bool)
    p = all_pairs(x, box, per)
    s = adaptive.solve_smoothing(p, m, 2.0, dim, 0.3, 6.0)
    L = adaptive.solve_smoothing(p, m, 4.0, dim, 0.6, 12.0)
    v = rng.normal(0, 2, (n, dim))
    tau = rng.normal(0, 1, (n, dim, dim))
    tau = tau + tau.transpose(0, 2, 1)
    acc, dudt = adaptive.rates(
        p, v, m, dim, s.rho, s.omega, s.h, rng.uniform(1, 2, n), tau, L.rho, L.omega, L.h,
        -rng.uniform(1, 2, n), rng.normal(0, 1, (n, dim)), rng.normal(0, 1, (n, dim)),
        rng.uniform(1, 2, n), 1.0, 2.0)
    scale = np.abs(m[:, None] * acc).max()
    assert np.abs(m @ acc).max() < 1e-12 * n * scale
    work = float(np.sum(m * np.einsum("ia,ia->i", v, acc)))
    heat = float(np.sum(m * dudt))
    assert abs(work + heat) < 1e-12 * n * np.abs(m * dudt).max()


def test_equal_h_and_unit_omega_give_the_fixed_h_forces() -> None:
    """With one h for all and Omega = 1 the grad-h momentum equation is the fixed-h one."""
    x, m, box = contrast_config(3, seed=4)
    n, per = len(m), np.zeros(3, bool)
    rng = np.random.default_rng(2)
    offsets, nbrs = ref.neighbours(x, box, per, 4.0, "all_pairs")
    p = adaptive.listed_pairs(x, box, per, offsets, nbrs)
    rho, rho_l, grad_l, _ = ref.densities(x, m, box, per, offsets, nbrs, 2.0, 4.0, True, True)
    v = rng.normal(0, 1, (n, 3))
    ps, pl, w = rng.uniform(1, 2, n), -rng.uniform(1, 2, n), grad_l
    acc_f, _ = ref.rates(x, v, m, rho, rho_l, ps, None, pl, w, None, None, box, per, offsets,
                         nbrs, 2.0, 4.0, 0.0, 0.0)
    one = np.ones(n)
    acc_a, _ = adaptive.rates(p, v, m, 3, rho, one, 2.0 * one, ps, None, rho_l, one, 4.0 * one,
                              pl, w)
    np.testing.assert_allclose(acc_a, acc_f, rtol=1e-11, atol=1e-12 * np.abs(acc_f).max())


# ------------------------------------------------------------ neighbour list


def test_per_particle_list_holds_exactly_the_pairs_within_the_larger_radius() -> None:
    rng = np.random.default_rng(0)
    n, box = 300, np.array([12.0, 10.0, 9.0])
    x = rng.uniform(0, 1, (n, 3)) * box
    per = np.array([True, False, True])
    radius = rng.uniform(0.5, 4.0, n)
    offsets, nbrs = per_particle_pairs(x, box, per, radius)
    o_all, n_all = ref.neighbours(x, box, per, 4.4, "all_pairs")
    p = adaptive.listed_pairs(x, box, per, o_all, n_all)
    want = p.r < np.maximum(radius[p.i], radius[p.j])
    np.testing.assert_array_equal(nbrs, n_all[want])
    np.testing.assert_array_equal(np.diff(offsets), np.bincount(p.i[want], minlength=n))


def test_list_rebuilds_when_a_support_outgrows_its_row() -> None:
    from vdwsph.backends import create
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 10, (50, 2))
    box, per = np.full(2, 10.0), np.ones(2, bool)
    nl = AdaptiveNeighbourList(create("numpy"), 4.0, 0.2)
    support = np.full(50, 1.0)
    assert nl.update(x, box, per, support)
    assert not nl.update(x, box, per, support * 1.1)
    assert nl.update(x, box, per, support * 1.3)


# ------------------------------------------------------------ model


def _two_phase_state(seed: int = 0) -> State:
    """2D periodic: a dense strip (spacing 0.7) in a sparse vapour (spacing 2.1), jittered."""
    rng = np.random.default_rng(seed)
    L = 16.8
    dense = lattice_positions([L, L], [24, 24])
    dense = dense[np.abs(dense[:, 0] - L / 2) < 2.2]
    sparse = lattice_positions([L, L], [8, 8])
    sparse = sparse[np.abs(sparse[:, 0] - L / 2) > 3.5]
    x = np.vstack([dense, sparse])
    x = (x + rng.uniform(-0.1, 0.1, x.shape)) % L
    n = len(x)
    v = rng.normal(0, 3.0, (n, 2))
    v -= v.mean(axis=0)
    return State(x, v, np.full(n, 2.0e4), np.full(n, 0.4), np.full(2, L), np.ones(2, bool))


def test_model_on_a_lattice_matches_the_fixed_h_model_densities() -> None:
    dim, k, spacing = 3, 9, 0.8
    L = k * spacing
    x = lattice_positions([L] * dim, [k] * dim)
    n = len(x)
    st = State(x, np.zeros((n, dim)), np.full(n, 3.0e4), np.full(n, 0.4), np.full(dim, L),
               np.ones(dim, bool))
    fluid = water()
    am = AdaptiveModel(fluid, 1.5, 3.0, 1.5 / spacing, 0.5, 1.6, backend="numpy", skin=0.2)
    fa = am.evaluate(st)
    fm = Model(fluid, float(fa.h[0]), float(fa.H[0]), backend="numpy", skin=0.2)
    ff = fm.evaluate(st)
    np.testing.assert_allclose(fa.rho, ff.rho, rtol=1e-12)
    np.testing.assert_allclose(fa.rho_long, ff.rho_long, rtol=1e-12)
    assert np.abs(fa.acc).max() < 1e-9 * np.abs(fa.p_rep).max()  # a lattice feels no force


def test_box_too_small_for_the_largest_support_is_a_clear_error() -> None:
    st = _two_phase_state()
    model = AdaptiveModel(water(), 1.0, 2.0, 2.0, 0.5, 4.5, backend="numpy", skin=0.3)
    with pytest.raises(ValueError, match="periodic axis x has length 16.8 < 2 .h_max H/h . skin"):
        model.evaluate(st)


def test_run_with_density_contrast_conserves_momentum_and_energy_as_dt_squared() -> None:
    """Kick-drift-kick NVE run, liquid strip in vapour (density ratio 9): drift falls as dt^2."""
    fluid = water().replace(eta=0.0, eta_v=0.0, conductivity=0.0)
    drifts = []
    for dt in (4e-5, 2e-5):
        st = _two_phase_state()
        model = AdaptiveModel(fluid, 1.0, 2.0, 2.0, 0.5, 3.6, backend="numpy", skin=0.3)
        sim = Simulation(st, model, dt=dt, integrator="kick_drift_kick", hard_collision=0.0)
        e0 = _total_energy(st)
        p0 = st.m @ st.v
        sim.run(int(round(4e-4 / dt)))
        drifts.append(abs(_total_energy(st) - e0) / abs(e0))
        assert np.abs(st.m @ st.v - p0).max() < 1e-10 * np.abs(st.m[:, None] * st.v).sum()
    ratio = drifts[0] / drifts[1]
    assert 3.0 < ratio < 5.5, drifts


def _total_energy(st: State) -> float:
    return float(0.5 * np.sum(st.m * np.einsum("ij,ij->i", st.v, st.v)) + st.m @ st.u)


def test_stability_limits_use_each_particles_own_h() -> None:
    st = _two_phase_state()
    fluid = water()
    model = AdaptiveModel(fluid, 1.0, 2.0, 2.0, 0.5, 3.6, backend="numpy", skin=0.3)
    f = model.evaluate(st)
    limits = model.stable_time_step(st, f)
    speed = f.sound_speed + np.linalg.norm(st.v, axis=1)
    assert limits["cfl"] == pytest.approx(0.25 * np.min(f.h / speed), rel=1e-14)
    assert limits["viscous"] == pytest.approx(
        0.125 * np.min(f.h**2 * f.rho) / (fluid.eta + fluid.eta_v), rel=1e-14)
    assert f.h.max() / f.h.min() > 2.0  # the vapour's own h is the larger


def test_energy_drift_is_no_worse_than_fixed_h_at_the_smallest_h() -> None:
    """NVE, jittered uniform liquid (2D, 576 particles), kick-drift-kick at one dt: the
    variable-h drift lies below that of fixed h at the variable run's smallest h_i (the
    drift of fixed h falls steeply with h: at 1.14, 1.26 and 1.4 it was 4.2e-5, 1.5e-5
    and 4.3e-6, against 3.0e-5 with h_i in 1.14-1.34)."""
    fluid = water().replace(eta=0.0, eta_v=0.0, conductivity=0.0)

    def state() -> State:
        rng = np.random.default_rng(0)
        L = 16.8
        x = (lattice_positions([L, L], [24, 24]) + rng.uniform(-0.1, 0.1, (576, 2))) % L
        v = rng.normal(0, 3.0, (576, 2))
        return State(x, v - v.mean(axis=0), np.full(576, 2.0e4), np.full(576, 0.4),
                     np.full(2, L), np.ones(2, bool))

    def drift(model) -> tuple[float, Simulation]:
        st = state()
        sim = Simulation(st, model, dt=4e-5, integrator="kick_drift_kick", hard_collision=0.0)
        e0 = _total_energy(st)
        sim.run(10)
        return abs(_total_energy(st) - e0) / abs(e0), sim

    adaptive_drift, sim = drift(AdaptiveModel(fluid, 1.0, 2.0, 1.8, 0.5, 3.0, backend="cython"))
    h_small = float(sim.fields().h.min())
    fixed_drift, _ = drift(Model(fluid, h_small, 2 * h_small, backend="cython"))
    assert adaptive_drift < fixed_drift, (adaptive_drift, fixed_drift, h_small)


@pytest.mark.parametrize("backend", ["numpy", "fortran"])
def test_extrapolated_first_guess_finds_the_same_roots(backend: str) -> None:
    """The first guess extrapolated from the last two solves moves h, rho and the
    trajectory only at round-off, and takes no more iterations than the last h."""
    fluid = water().replace(M=800.0)
    runs = {}
    for extrapolate in (False, True):
        model = AdaptiveModel(fluid, 1.0, 2.0, 2.0, 0.45, 3.6, backend=backend, skin=0.3)
        model.extrapolate = extrapolate
        sim = Simulation(_two_phase_state(), model, dt=4e-5, integrator="kick_drift_kick",
                         hard_collision=0.0)
        sim.run(2)
        before = model.solve_iterations
        sim.run(6)
        runs[extrapolate] = (sim.fields(), sim.state, model.solve_iterations - before)
    (f0, s0, it0), (f1, s1, it1) = runs[False], runs[True]
    for a, b in ((f1.h, f0.h), (f1.H, f0.H), (f1.rho, f0.rho), (s1.x, s0.x), (s1.v, s0.v)):
        assert np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)) < 1e-10
    assert it1 <= it0


@pytest.mark.parametrize("backend", ["cython", "fortran"])
def test_supports_that_outgrow_the_rows_short_parts_widen_the_list(backend: str) -> None:
    """From a first guess far below the roots (the scene's h = 0.3), the short scale's
    solve caps at the rows' short parts and the list is rebuilt wider until it does
    not: the solution is the NumPy model's."""
    fluid = water().replace(M=800.0)
    fields = {}
    for name in ("numpy", backend):
        model = AdaptiveModel(fluid, 0.3, 0.6, 2.0, 0.2, 3.6, backend=name, skin=0.3)
        fields[name] = (model.evaluate(_two_phase_state()), model.neighbours)
    (ref, _), (got, nl) = fields["numpy"], fields[backend]
    assert nl.builds > 1 and np.all(got.h <= nl.short_caps) and np.all(got.H <= nl.caps)
    for key in ("h", "H", "rho", "rho_long", "acc"):
        a, b = getattr(got, key), getattr(ref, key)
        assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_conduction_heats_cold_thin_particles_beside_a_hot_dense_block(dim: int) -> None:
    """The pair's heat over rho_i rho_j: thin particles colder than everything around them
    (T = 0.5 beside a block at T = 1) all gain heat.  The form with each side's own
    1/rho^2 cools one of them in 3D (the instability that stopped slabs at T = 0.8)."""
    x, m, box = contrast_config(dim, seed=5)
    n = len(m)
    p = all_pairs(x, box, np.zeros(dim, bool))
    s = adaptive.solve_smoothing(p, m, 2.0, dim, 0.3, 6.0)
    edge = 0.7 * (4 if dim == 2 else 3) + 1.0
    cold = (x[:, 0] > edge) & (x[:, 0] < edge + 2.5) & (s.rho < 0.5 * s.rho.max())
    T = np.where(cold, 0.5, 1.0)
    short = adaptive.pairs_within(p, s.h)
    _, grad_T = adaptive.gradients(short, None, m, s.rho, s.omega, T, s.h, dim, False, True)
    J = -1e3 * grad_T
    zero = np.zeros(n)
    _, dudt = adaptive.rates(p, np.zeros((n, dim)), m, dim, s.rho, s.omega, s.h, zero, None,
                             heat_flux=J)
    assert cold.sum() >= 4 and np.all(dudt[cold] > 0)
    assert abs(float(m @ dudt)) < 1e-12 * n * float(np.abs(m * dudt).max())
    if dim == 3:
        gi = adaptive.w_grad_factor(short.r, s.h[short.i], dim, 0)[:, None] * short.dx
        gj = adaptive.w_grad_factor(short.r, s.h[short.j], dim, 0)[:, None] * short.dx
        q = J / (s.omega * s.rho**2)[:, None]
        pair = np.einsum("pa,pa->p", q[short.i], gi) + np.einsum("pa,pa->p", q[short.j], gj)
        own = (np.bincount(short.j, m[short.i] * pair, n)
               - np.bincount(short.i, m[short.j] * pair, n))
        assert np.any(own[cold] < 0)
