"""What is specific to the Fortran backend (docs/engine.md): its instances and its buffers.

Agreement with the NumPy reference over every flag and geometry is the
backend contract suite's; here: the neighbour buffers (grown, reused, never
overwritten while held), the close-pair capacity, threads per instance (two
instances with different thread counts, in turns and from two Python
threads, each give their solo bits), the module functions of the former
interface, and the errors f2py raises for arguments the Python layer would
never pass.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vdwsph import kernels
from vdwsph.backends import _checks as chk
from vdwsph.backends import numpy_backend as nb
from vdwsph.backends.base import Backend
from vdwsph.backends.pair_store import PairStore

fb = pytest.importorskip("vdwsph.backends.fortran_backend")
_fortran = pytest.importorskip("vdwsph._fortran")
FortranBackend = fb.FortranBackend

H_SHORT, H_LONG, SKIN = 2.0, 4.0, 0.5
ALL_PAIRS = "all_pairs"
CUTOFF = H_LONG + SKIN


class System:
    """Random particles with random fields, a few tens of neighbours within H each."""

    def __init__(self, dim: int = 3, n: int | None = None, seed: int = 7,
                 box: tuple[float, ...] | None = None,
                 periodic: tuple[bool, ...] | None = None) -> None:
        rng = np.random.default_rng(seed)
        self.box = np.array(box or (12.0, 11.0, 13.0)[:dim])
        self.periodic = np.array(periodic or (True, False, True)[:dim])
        n = n or int((0.6 if dim == 2 else 0.25) * np.prod(self.box))
        self.x = rng.uniform(0.0, 1.0, (n, dim)) * self.box
        self.v = rng.normal(size=(n, dim))
        self.m = rng.uniform(0.3, 0.5, n)
        self.T = rng.uniform(0.4, 1.2, n)
        self.rho = rng.uniform(0.5, 1.5, n)
        self.rho_long = rng.uniform(0.5, 1.5, n)
        self.p_short = rng.normal(size=n)
        self.p_long = rng.normal(size=n)
        self.tau_short = rng.normal(size=(n, dim, dim))
        self.tau_long_root = rng.normal(size=(n, dim))
        self.heat_flux = rng.normal(size=(n, dim))
        self.sound_speed = rng.uniform(1.0, 3.0, n)
        offsets, nbrs = FortranBackend().neighbours(self.neighbour_inputs())
        self.offsets, self.nbrs = offsets.copy(), nbrs.copy()

    def neighbour_inputs(self, cutoff: float = CUTOFF, method: str = "cells"):
        return chk.neighbour_inputs(self.x, self.box, self.periodic, cutoff, method)

    def density_inputs(self, long_range: bool = True, square_gradient: bool = True,
                       kernel: int = 0):
        return chk.density_inputs(self.x, self.m, self.box, self.periodic, self.offsets,
                                  self.nbrs, H_SHORT, H_LONG, long_range, square_gradient,
                                  kernel)

    def gradient_inputs(self, kernel: int = 0):
        return chk.gradient_inputs(self.x, self.v, self.m, self.rho, self.T, self.box,
                                   self.periodic, self.offsets, self.nbrs, H_SHORT, True, True,
                                   kernel)

    def rate_args(self, alpha: float = 0.7, beta: float = 1.3) -> tuple:
        return (self.x, self.v, self.m, self.rho, self.rho_long, self.p_short, self.tau_short,
                self.p_long, self.tau_long_root, self.heat_flux, self.sound_speed, self.box,
                self.periodic, self.offsets, self.nbrs, H_SHORT, H_LONG, alpha, beta)

    def rate_inputs(self, kernel: int = 0):
        return chk.rate_inputs(*self.rate_args(), kernel)

    def close_pair_inputs(self, distance: float = 1.2):
        return chk.close_pair_inputs(self.x, self.v, self.box, self.periodic, self.offsets,
                                     self.nbrs, distance)


def all_outputs(be: FortranBackend, s: System, kernel: int = 0) -> list[np.ndarray]:
    """Every output of the pair passes with every term on."""
    dens = be.densities(s.density_inputs(kernel=kernel))
    grads = be.gradients(s.gradient_inputs(kernel))
    rates = be.rates(s.rate_inputs(kernel))
    pairs = be.close_pairs(s.close_pair_inputs())
    return [*dens, *grads, *rates, *pairs]


def same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f"output {k} differs"


def openmp() -> bool:
    """Whether two threads give other bits than one (the extension was built with OpenMP)."""
    s = System(3, n=900)
    return not all(a.tobytes() == b.tobytes() for a, b in zip(
        all_outputs(FortranBackend(1), s), all_outputs(FortranBackend(2), s), strict=True))


# ---------------------------------------------------------------- the class


def test_is_a_backend_with_its_own_threads() -> None:
    one, two = FortranBackend(), FortranBackend(threads=2)
    assert isinstance(one, Backend) and one.compiled and one.name == "fortran"
    assert (one.threads, two.threads) == (1, 2)
    two.threads = 3
    assert (one.threads, two.threads) == (1, 3)
    with pytest.raises(ValueError, match="at least 1"):
        FortranBackend(0)
    with pytest.raises(TypeError, match="integer"):
        one.threads = 1.5


def test_passes_agree_with_the_numpy_reference() -> None:
    """One all-terms case per dimension (the contract suite covers the flags)."""
    for dim in (2, 3):
        s = System(dim, n=150 if dim == 2 else 200, seed=dim)
        be = FortranBackend(2)
        ref = getattr(nb, "NumpyBackend", None)
        if ref is not None:
            ref = ref()
            want = [*ref.densities(s.density_inputs()), *ref.gradients(s.gradient_inputs()),
                    *ref.rates(s.rate_inputs())]
        else:  # the module functions of the former interface
            want = [*nb.densities(s.x, s.m, s.box, s.periodic, s.offsets, s.nbrs, H_SHORT,
                                  H_LONG, True, True),
                    *nb.gradients(s.x, s.v, s.m, s.rho, s.T, s.box, s.periodic, s.offsets,
                                  s.nbrs, H_SHORT, True, True),
                    *nb.rates(*s.rate_args())]
        got = all_outputs(be, s)[:len(want)]
        for k, (a, b) in enumerate(zip(got, want, strict=True)):
            scale = np.abs(b).max()
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=f"output {k}")


def test_the_pair_store_gives_the_bits_of_gathering() -> None:
    s = System(3, n=400)
    be = FortranBackend(2)
    plain = be.rates(s.rate_inputs())
    store = PairStore.for_list(len(s.x), int(s.offsets[-1]))
    be.densities(s.density_inputs(), store=store)
    assert store.holds(s.x, s.nbrs, H_SHORT, H_LONG, True)
    same_bits(list(be.rates(s.rate_inputs(), store=store)), list(plain))


def test_kernel_matches_numpy_reference() -> None:
    be = FortranBackend()
    r = np.linspace(0.0, 2.5, 51)
    for dim in (1, 2, 3):
        w, dwdr = be.kernel(r, 2.0, dim)
        np.testing.assert_allclose(w, kernels.lucy(r, 2.0, dim), rtol=1e-14, atol=0)
        np.testing.assert_allclose(dwdr, kernels.lucy_dwdr(r, 2.0, dim), rtol=1e-14, atol=0)
        w, dwdr = be.kernel(r, 2.0, dim, "wendland_c4")
        np.testing.assert_allclose(w, kernels.value(r, 2.0, dim, 2), rtol=1e-13, atol=1e-16)


def test_empty_systems_and_lists() -> None:
    be = FortranBackend()
    s = System(3, n=40)
    x = s.x[:0]
    box, per = s.box, s.periodic
    offsets, nbrs = be.neighbours(chk.neighbour_inputs(x, box, per, CUTOFF, "cells"))
    assert offsets.tolist() == [0] and nbrs.size == 0
    d = be.densities(chk.density_inputs(x, s.m[:0], box, per, offsets, nbrs, H_SHORT, H_LONG,
                                        True, True))
    assert d.rho.shape == (0,) and d.grad_rho_long.shape == (0, 3)
    far = np.array([[0.5, 0.5, 0.5], [11.0, 10.0, 6.0]])
    offsets, nbrs = be.neighbours(chk.neighbour_inputs(far, box, per, 1.0, ALL_PAIRS))
    assert nbrs.size == 0
    rho = be.densities(chk.density_inputs(far, np.ones(2), box, per, offsets, nbrs, 1.0, 1.0,
                                          False, False)).rho
    np.testing.assert_allclose(rho, kernels.lucy(0.0, 1.0, 3))


# ---------------------------------------------------------------- neighbours


def ref_neighbours(x, box, periodic, cutoff):
    i, j = np.triu_indices(len(x), k=1)
    dx = x[i] - x[j]
    for a in np.flatnonzero(periodic):
        dx[:, a] -= box[a] * np.round(dx[:, a] / box[a])
    keep = np.einsum("pa,pa->p", dx, dx) < cutoff**2
    offsets = np.zeros(len(x) + 1, np.int64)
    np.cumsum(np.bincount(i[keep], minlength=len(x)), out=offsets[1:])
    return offsets, j[keep].astype(np.int32)


@pytest.mark.parametrize("method", [ALL_PAIRS, "cells"])
def test_neighbour_lists_on_any_thread_count(method: str) -> None:
    rng = np.random.default_rng(3)
    box, per = np.array([14.0, 20.0, 9.5]), np.array([True, False, True])
    x = rng.uniform(0.0, 1.0, (900, 3)) * box
    want = ref_neighbours(x, box, per, 4.5)
    for threads in (1, 2, 3):
        offsets, nbrs = FortranBackend(threads).neighbours(
            chk.neighbour_inputs(x, box, per, 4.5, method))
        assert offsets.dtype == np.int64 and nbrs.dtype == np.int32
        np.testing.assert_array_equal(offsets, want[0])
        np.testing.assert_array_equal(nbrs, want[1])


def test_neighbour_buffers_grow_and_never_overwrite_a_held_list() -> None:
    rng = np.random.default_rng(5)
    box, per = np.full(3, 12.0), np.ones(3, bool)
    sparse = rng.uniform(0.0, 12.0, (40, 3))
    dense = rng.uniform(0.0, 12.0, (1500, 3))
    be = FortranBackend()
    held = be.neighbours(chk.neighbour_inputs(sparse, box, per, 4.0, "cells"))
    kept = (held[0].copy(), held[1].copy())
    for method in ("cells", ALL_PAIRS):
        grown = be.neighbours(chk.neighbour_inputs(dense, box, per, 4.0, method))
        want = ref_neighbours(dense, box, per, 4.0)
        assert len(grown[1]) > 20 * len(kept[1])
        np.testing.assert_array_equal(grown[0], want[0])
        np.testing.assert_array_equal(grown[1], want[1])
        del grown
    np.testing.assert_array_equal(held[0], kept[0])
    np.testing.assert_array_equal(held[1], kept[1])


def test_neighbour_buffers_are_reused_when_released_and_belong_to_the_instance() -> None:
    rng = np.random.default_rng(6)
    box, per = np.full(3, 10.0), np.ones(3, bool)
    a = chk.neighbour_inputs(rng.uniform(0.0, 10.0, (300, 3)), box, per, 4.0, "cells")

    def address(lst):
        return lst[1].__array_interface__["data"][0]

    be, other = FortranBackend(), FortranBackend()
    # The pattern of a simulation: the new list replaces the previous one.
    lst = be.neighbours(a)
    first = address(lst)
    theirs = other.neighbours(a)  # another instance never takes this one's buffers
    lst = be.neighbours(a)
    second = address(lst)
    lst = be.neighbours(a)
    assert second != first and address(theirs) not in (first, second)
    assert address(lst) == first


def test_close_pairs_beyond_initial_capacity() -> None:
    """A collapsing cluster: every pair approaches, far more than the first buffer holds."""
    rng = np.random.default_rng(11)
    box, per = np.full(3, 10.0), np.ones(3, bool)
    x = 5.0 + rng.uniform(-1.0, 1.0, (120, 3))
    v = -(x - 5.0)
    be = FortranBackend(2)
    offsets, nbrs = be.neighbours(chk.neighbour_inputs(x, box, per, 3.0, "cells"))
    i, j = be.close_pairs(chk.close_pair_inputs(x, v, box, per, offsets, nbrs, 1.0))
    rows = np.repeat(np.arange(len(x)), np.diff(offsets))
    dx = x[rows] - x[nbrs]
    hit = (np.einsum("pa,pa->p", dx, dx) < 1.0) & (
        np.einsum("pa,pa->p", v[rows] - v[nbrs], dx) < 0)
    assert hit.sum() > 500 and i.dtype == np.int32 and j.dtype == np.int32
    np.testing.assert_array_equal(i, rows[hit])
    np.testing.assert_array_equal(j, nbrs[hit])


# ---------------------------------------------------------------- threads


def test_threads_agree_and_reruns_are_bit_identical() -> None:
    s = System(3, n=900)
    two = FortranBackend(2)
    first = all_outputs(two, s)
    same_bits(all_outputs(two, s), first)
    one = all_outputs(FortranBackend(1), s)
    for a, b in zip(first, one, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(np.abs(b).max(), 1))


def test_two_instances_with_other_threads_alternating_give_their_solo_bits() -> None:
    s = System(3, n=900)
    solo = {t: all_outputs(FortranBackend(t), s, kernel=2) for t in (1, 2)}
    if not openmp():
        pytest.skip("built without OpenMP: every thread count gives the same bits")
    a, b = FortranBackend(1), FortranBackend(2)
    for _ in range(3):
        same_bits(all_outputs(a, s, kernel=2), solo[1])
        same_bits(all_outputs(b, s, kernel=2), solo[2])


def test_two_instances_in_two_python_threads_give_their_solo_bits() -> None:
    systems = {1: System(3, n=700, seed=1), 2: System(2, n=500, seed=2)}
    solo = {t: all_outputs(FortranBackend(t), systems[t]) for t in (1, 2)}
    failures: list[str] = []

    def work(threads: int) -> None:
        be = FortranBackend(threads)
        try:
            for _ in range(10):
                same_bits(all_outputs(be, systems[threads]), solo[threads])
        except AssertionError as exc:  # pragma: no cover - reported below
            failures.append(f"{threads} thread(s): {exc}")

    workers = [threading.Thread(target=work, args=(t,)) for t in (1, 2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert not failures, failures


# ---------------------------------------------------------------- f2py errors


def test_f2py_rejects_what_the_python_layer_never_passes() -> None:
    """The compiled entry points check ranks and shapes themselves (and take no state)."""
    s = System(3, n=60)
    per = s.periodic.astype(np.int32)
    rho = np.empty(len(s.x))
    args = [s.x.T, s.m, s.box, per, s.offsets, s.nbrs, H_SHORT, H_LONG, 0, 0, rho,
            np.zeros(1), np.zeros((3, 1), order="F"), np.zeros(1), 0,
            np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros((1, 4), order="F")]
    work = np.empty(1)
    need = _fortran.pairs.densities(*args, work, 1)
    assert need > work.size and not hasattr(_fortran.pairs, "set_threads")
    work = np.empty(need)
    assert _fortran.pairs.densities(*args, work, 1) == need
    np.testing.assert_array_equal(rho, FortranBackend().densities(s.density_inputs(
        False, False)).rho)
    with pytest.raises(ValueError):  # masses of the wrong length
        _fortran.pairs.densities(*args[:1], s.m[:-1], *args[2:], work, 1)
    with pytest.raises((ValueError, TypeError)):  # positions of the wrong rank
        _fortran.pairs.densities(s.x.ravel(), *args[1:], work, 1)
    with pytest.raises(TypeError):  # no thread count
        _fortran.pairs.densities(*args, work)
