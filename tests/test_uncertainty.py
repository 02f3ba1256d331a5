import numpy as np
import pytest

from exanav.pipeline.landmarks.uncertainty import estimate_h_o, iterate, limits, monte_carlo


def test_limits_equation_5_3_and_figure_5_3_values():
    assert limits(0.25, 1.0) == pytest.approx((4 / 3, 1 / 3))
    a, b = iterate(1.0, 1.0, 0.25, 1.0, 40)
    assert a[-1] == pytest.approx(4 / 3) and b[-1] == pytest.approx(1 / 3)
    # equation 5.2 follows from 5.1
    np.testing.assert_allclose(a[2:], 0.25 * a[:-2] + 1.0)
    np.testing.assert_allclose(b[2:], 0.25 * (b[:-2] + 1.0))


@pytest.mark.parametrize("a0,b0", [(0.0, 0.0), (5.0, 0.1), (0.3, 7.0)])
def test_limit_does_not_depend_on_the_initial_uncertainty(a0, b0):
    a, b = iterate(a0, b0, 0.4, 0.2, 60)
    assert (a[-1], b[-1]) == pytest.approx(limits(0.4, 0.2))


def test_estimate_recovers_h_and_o_from_the_recursion():
    a, b = iterate(2.0, 1.0, 0.3, 0.15, 12)
    assert estimate_h_o(a, b) == pytest.approx((0.3, 0.15))


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"h=1\.0 must be in"):
        limits(1.0, 0.1)
    with pytest.raises(ValueError, match="o=-1"):
        iterate(0, 0, 0.5, -1, 3)


@pytest.mark.parametrize("initial", [0.05, 1.0, 3.0])
def test_monte_carlo_converges_to_equation_5_3(initial):
    mc = monte_carlo(
        0.3, 0.1, n_seeds=4000, n_segments=40, initial_sigma_m=initial, rng=np.random.default_rng(7)
    )
    # h and o estimated back from the simulated spread are the ones simulated
    assert mc.h == pytest.approx(0.3, abs=0.03) and mc.o == pytest.approx(0.1, rel=0.1)
    a_inf, b_inf = limits(0.3, 0.1)
    assert mc.a[-4:].mean() == pytest.approx(a_inf, rel=0.05)
    assert mc.b[-4:].mean() == pytest.approx(b_inf, rel=0.08)
    assert abs(mc.a[0] - initial) < 0.1 * initial  # it started far from the limit


def test_monte_carlo_diverges_nowhere_even_with_weak_correction():
    mc = monte_carlo(0.8, 0.02, n_seeds=3000, n_segments=120, rng=np.random.default_rng(1))
    assert mc.a[-1] == pytest.approx(0.1, rel=0.08)  # o / (1 - h)
    assert np.all(np.isfinite(mc.errors))
