"""Bad parameters raise ValueError naming the violated condition."""

import control
import numpy as np
import pytest
from cosim.controller import design
from cosim.controller.adaptive import AdaptiveController
from cosim.fmus import plants

W = [37.3, 75.6, 111.9, 303.5]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(lam=0.0), "lam must be > 0"),
        (dict(lam=-3.0), "lam must be > 0"),
        (dict(delta0=0.0), "delta0 must be > 0"),
        (dict(P0=-1.0), "not positive definite"),
        (dict(P0=np.diag([1.0, -1.0, 1.0]), N=2), "not positive definite"),
        (dict(P0=np.array([[1.0, 2.0], [0.0, 1.0]]), N=1), "symmetric"),
        (dict(theta_max=0.0), "theta_max"),
        (dict(p_min=1e9), "p_min"),
        (dict(N=-1), "N must be"),
    ],
)
def test_adaptive_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AdaptiveController(plants.G0(), 1e-4, **kwargs)


def test_G0_not_analytic_in_the_delta0_half_plane():
    G0 = control.tf([1.0], [1.0, 0.004])  # pole at -0.004 > -delta0/2 = -0.005
    with pytest.raises(ValueError, match=r"not analytic in Re s >= -delta0/2.*\(17\)"):
        AdaptiveController(G0, 1e-4, N=5, delta0=0.01)


def test_A_not_hurwitz():
    G0 = control.tf([1.0, 2.0], [1.0, -1.0, 5.0])
    with pytest.raises(ValueError, match="A\\(s\\) not Hurwitz"):
        AdaptiveController(G0, 1e-4, N=5)
    with pytest.raises(ValueError, match="A\\(s\\) not Hurwitz"):
        design.theta_star(G0, W, N=10)


def test_lemma1_order_condition():
    with pytest.raises(ValueError, match="Lemma 1 needs N \\+ 1 >= n_d"):
        design.theta_star(plants.G0(), W, N=6)


def test_B_and_Ds_not_coprime():
    # G0 with a zero pair at +-j 75.6: B(s) shares a factor with D_s(s)
    G0 = control.tf([1.0, 0.0, 75.6**2], [1.0, 300.0, 3e4]) * control.tf([1.0], [1.0, 50.0])
    with pytest.raises(ValueError, match="B\\(s\\) and D_s\\(s\\) not coprime"):
        design.theta_star(G0, W, N=20)


def test_robust_design_needs_a_model_and_rho_below_one():
    with pytest.raises(ValueError, match="needs the full-order G"):
        design.theta_star(plants.G0(), W, N=20, rho=0.8)
    with pytest.raises(ValueError, match="rho must lie in"):
        design.theta_star(plants.G0(), W, N=20, G=plants.beam_sections(), rho=1.2)


def test_fixed_controller_needs_theta_or_frequencies():
    from cosim.controller.design import FixedController

    with pytest.raises(ValueError, match="exactly one of theta or omegas"):
        FixedController(plants.G0(), 1e-4)
    with pytest.raises(ValueError, match="N \\+ 1 = 6 expected"):
        FixedController(plants.G0(), 1e-4, theta=np.zeros(4), N=5)
