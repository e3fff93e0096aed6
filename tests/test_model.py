"""The model: which passes run for which terms, and the short pair sublist."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import Positional

from vdwsph import backends, choices
from vdwsph.fluid import water
from vdwsph.model import Model, Terms
from vdwsph.state import State


def random_state(seed: int = 3) -> State:
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 9.0, (600, 3))
    return State(x, rng.normal(0, 30, x.shape), rng.uniform(2e4, 5e4, 600), np.full(600, 0.4),
                 np.full(3, 9.0), np.ones(3, bool))


@pytest.mark.parametrize("name", backends.available())
def test_gradients_on_the_short_sublist_equal_the_full_list(name: str) -> None:
    state = random_state()
    model = Model(water(), 2.0, 4.0, backend=name, skin=0.3)
    fields = model.evaluate(state)
    nl, be = model.neighbours, Positional(model.backend)
    grad_v, grad_T = be.gradients(state.x, state.v, state.m, fields.rho, fields.temperature,
                                  state.box, state.periodic, nl.offsets, nl.nbrs, 2.0, True, True)
    assert nl.sublist(2.0)[1].size < 0.3 * nl.nbrs.size
    for got, want in ((fields.grad_v, grad_v), (fields.grad_T, grad_T)):
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()


def test_terms_follow_the_fluid() -> None:
    w = water()
    assert Terms.for_fluid(w) == Terms(True, True, True, True, True, False)
    ideal = w.replace(a=0.0, M=0.0, eta=0.0, eta_v=0.0, conductivity=0.0)
    assert Terms.for_fluid(ideal, av_alpha=0.1) == Terms(False, False, False, False, False, True)
    t = Terms.for_fluid(w.replace(M=0.0, eta=0.0))
    assert t.long_range and not t.square_gradient and t.velocity_gradient


def test_switching_a_term_off_skips_its_work() -> None:
    state = random_state()
    ideal = water().replace(a=0.0, M=0.0, eta=0.0, eta_v=0.0, conductivity=0.0)
    fields = Model(ideal, 2.0, 4.0, backend="numpy").evaluate(state)
    assert fields.grad_v is None and fields.grad_T is None and fields.grad_rho_long is None
    np.testing.assert_array_equal(fields.rho_long, fields.rho)  # no long density computed


@pytest.mark.parametrize("name", backends.available())
def test_lists_the_model_built_are_read_only_and_copies_are_checked(name: str) -> None:
    # The passes skip the index scan only for the list objects the model's
    # builder made; they are read-only, and a copy with a bad index is caught.
    state = random_state()
    model = Model(water(), 2.0, 4.0, backend=name, skin=0.3)
    model.evaluate(state)
    nl, be = model.neighbours, Positional(model.backend)
    for offsets, nbrs in ((nl.offsets, nl.nbrs), nl.sublist(2.0)):
        assert not offsets.flags.writeable and not nbrs.flags.writeable
        with pytest.raises(ValueError):
            nbrs[0] = 0
    bad = nl.nbrs.copy()
    bad[-1] = state.n
    with pytest.raises(ValueError, match="outside"):
        be.densities(state.x, state.m, state.box, state.periodic, nl.offsets, bad, 2.0, 4.0,
                     True, False)
    bad_offsets = nl.offsets.copy()
    bad_offsets[1] = bad_offsets[2] + 1  # row 1 would end before it starts
    with pytest.raises(ValueError, match="offsets must rise"):
        be.densities(state.x, state.m, state.box, state.periodic, bad_offsets, nl.nbrs,
                     2.0, 4.0, True, False)


def test_the_backend_is_an_instance_made_from_a_name_or_given() -> None:
    model = Model(water(), 2.0, 4.0, backend="numpy")
    assert model.backend.name == "numpy" and model.backend.threads == choices.DEFAULTS["threads"]
    assert model.neighbours.method == choices.DEFAULTS["neighbour_method"]
    mine = backends.create("numpy", threads=1)
    shared = Model(water(), 2.0, 4.0, backend=mine)
    assert shared.backend is mine and mine.threads == 1
    Model(water(), 2.0, 4.0, backend=mine, threads=3)
    assert mine.threads == 3  # a count given with an instance is that instance's
    other = Model(water(), 2.0, 4.0, backend="numpy", threads=1)
    assert other.backend is not model.backend and model.backend.threads == 2
    with pytest.raises(TypeError, match="backend must be"):
        Model(water(), 2.0, 4.0, backend=3)
    with pytest.raises(ValueError, match="unknown backend"):
        Model(water(), 2.0, 4.0, backend="fortan")


def test_the_old_name_of_the_all_pairs_search_warns_and_works() -> None:
    with pytest.warns(DeprecationWarning, match="'all_pairs'"):
        model = Model(water(), 2.0, 4.0, backend="numpy", neighbour_method="verlet")
    assert model.neighbours.method == "all_pairs"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Model(water(), 2.0, 4.0, backend="numpy", neighbour_method="cells")
    with pytest.raises(ValueError, match="unknown neighbour method"):
        Model(water(), 2.0, 4.0, backend="numpy", neighbour_method="tree")
