"""The dissipation validation case: kick-drift-kick's bound and the test level of the case."""

from __future__ import annotations

import pytest

from validation.dissipation import dissipation, kdk_amplification
from validation.record import Context


@pytest.mark.parametrize("z", [-0.01, -0.5, -0.9, -0.99])
def test_kick_drift_kick_damps_a_dissipative_mode_below_the_bound(z):
    assert kdk_amplification(z) < 1.0


@pytest.mark.parametrize("z", [-1.01, -1.2, -1.9])
def test_kick_drift_kick_amplifies_a_dissipative_mode_beyond_the_bound(z):
    """Beyond dt x radius = 1 (Heun's bound would be 2) the predicted rates overshoot."""
    assert kdk_amplification(z) > 1.0


def test_kick_drift_kick_bound_is_exactly_one():
    assert kdk_amplification(-1.0) == pytest.approx(1.0, abs=1e-12)


def test_limits_hold_against_the_measured_stiffest_modes(tmp_path):
    """A quiet 2D lattice: the measured conduction radius equal to the lattice theory's, and
    its fastest wave shrinking at 0.9 / radius and growing at 1.2 / radius as the scheme's map
    says; the paper's start: the conductive and viscous limits below 1 / radius."""
    result = dissipation(Context("test", tmp_path, 1, verbose=False))
    assert len(result.checks) == 5
    assert result.passed, result.failures()
