import pytest

from autopilot.control.gain_check import Envelope, check_gains, w2_matrix

TABLE_2 = dict(k_x=5.6, k_v=2.8, k_i=1.2, k_R=12.8, k_Omega=7.2)
MASS = 1.12


def test_table_2_passes_with_a_certificate():
    r = check_gains(**TABLE_2, mass=MASS)
    assert r.ok, r.reason
    assert r.w1_min_eig == pytest.approx(6.16, abs=0.01)  # docs/flight-model.md: eigenvalues 6.16 and 12.84
    assert r.c1 > 0 and r.c2 > 0 and r.margin > 0
    # the certificate really is one: recompute W2 and M1 at (c1, c2)
    import numpy as np

    assert np.linalg.eigvalsh(w2_matrix(MASS, 5.6, 2.8, 1.2, r.c1, r.c2))[0] > 0
    assert r.c1 * r.c2 > MASS**2 * 1.2 / 2  # det M1 > 0


def test_table_2_without_integrator_passes():
    assert check_gains(**{**TABLE_2, "k_i": 0.0}, mass=MASS).ok


@pytest.mark.parametrize("k_Omega", [1.0, 0.99, 0.5, 0.0])
def test_k_omega_at_or_below_one_is_rejected(k_Omega):
    r = check_gains(**{**TABLE_2, "k_Omega": k_Omega}, mass=MASS)
    assert not r.ok
    assert "W1" in r.reason or "k_Omega" in r.reason


def test_integrator_beyond_routh_hurwitz_is_rejected():
    # s^3 + k_v s^2 + k_x s + k_i is unstable for k_i > k_x k_v = 15.68
    r = check_gains(**{**TABLE_2, "k_i": 16.0}, mass=MASS)
    assert not r.ok and "W2" in r.reason


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0])
def test_non_finite_or_negative_gains_are_rejected(bad):
    r = check_gains(**{**TABLE_2, "k_x": bad}, mass=MASS)
    assert not r.ok and "k_x" in r.reason


def test_condition_21_is_reported_for_an_envelope():
    r = check_gains(**TABLE_2, mass=MASS, envelope=Envelope(B_max=9.81, chi_max=2.0, alpha_0=0.1))
    assert r.time_scale_ratio is not None and r.time_scale_ratio < 1.0
    assert not r.ok and "(21)" in r.reason
    fast = check_gains(**{**TABLE_2, "k_R": 1e5, "k_Omega": 1e5}, mass=MASS, envelope=Envelope(1.0, 0.5, 0.0))
    assert fast.ok and fast.time_scale_ratio > 1.0


def test_the_verdict_without_the_refinement_is_the_refined_one_and_its_grid_point_a_certificate():
    """refine=False (parameter validation, the campaign report's gain plane) skips Nelder-Mead when the
    grid already proves the conditions: the same verdict and reasons across the k_i boundary (between
    1.2 and 4 with Table 2's k_x, k_v), and the grid's (c1, c2) makes W2, M1 and M2 positive definite."""
    import numpy as np

    verdicts = set()
    for k_x in (2.0, 5.6):
        for k_i in np.linspace(0.0, 4.0, 9):
            gains = {**TABLE_2, "k_x": k_x, "k_i": float(k_i)}
            full, fast = check_gains(**gains, mass=MASS), check_gains(**gains, mass=MASS, refine=False)
            assert (fast.ok, fast.reasons) == (full.ok, full.reasons), gains
            assert 0.0 < fast.margin <= full.margin if full.ok else fast.margin == full.margin, gains
            verdicts.add(full.ok)
            if fast.ok:
                c1, c2, m, k_v = fast.c1, fast.c2, MASS, TABLE_2["k_v"]
                W2 = w2_matrix(m, k_x, k_v, k_i, c1, c2)
                M1 = np.array([[c1 * k_i / 2, m * k_i / 2], [m * k_i / 2, c2]])
                M2 = np.array([[m * k_x + c1 * k_v + c2, c1 / 2], [c1 / 2, m / 2]])
                assert np.linalg.eigvalsh(W2)[0] > 0 and np.linalg.eigvalsh(M2)[0] > 0, gains
                assert k_i == 0.0 or np.linalg.eigvalsh(M1)[0] > 0, gains
    assert verdicts == {True, False}  # the sweep crosses the boundary
