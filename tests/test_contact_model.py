"""Tests of the three-point contact model (Ch. 2) and its LeafSystem, each against a second computation."""
import math

import numpy as np
import pytest

from leafsystems.alignment.contact_model import (
    PegHole, chamfer_capture, closed_form_error, contact_forces, end_face_force_ratio, end_face_ratio_at,
    errors_within_bounds, estimate_tilt, estimate_tilt_end_face, fit_end_face_ratio,
    estimate_tilt_flagged, fit_friction, hole_offset_in_peg, hole_pose_in_tcp, misalignment_from_tcp_wrench,
    planar_wrench_from_tcp, position_error_bound, three_point_geometry, three_point_possible,
    three_point_wrench, tilt_error_bound,
)

G = PegHole(hole_radius=0.0127, peg_radius=0.012685, chamfer=0.001)
CALIBRATION_TILTS = np.radians([10.36, 15.75, 20.38, 26.47])  # Sec. 2.4


def _random_contacts(rng, n, mu_max=0.6):
    alpha = rng.uniform(G.alpha_min + np.radians(0.5), np.radians(40.0), n)
    mu = rng.uniform(0.0, mu_max, n)
    return alpha, mu, rng.uniform(1.0, 60.0, n), rng.uniform(0.5, 20.0, n)


def _R_HP(a):
    """Eq. (2.13)'s rotation: peg coordinates to hole coordinates."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])


def test_geometry_puts_the_three_contacts_on_the_rim_and_matches_2_25_to_2_32():
    rng = np.random.default_rng(0)
    R, r = G.hole_radius, G.peg_radius
    for a in rng.uniform(G.alpha_min + 1e-3, np.radians(60), 50):
        h, beta = three_point_geometry(a, G)
        d_P = hole_offset_in_peg(a, G)
        R_HP = _R_HP(a)
        p_HP = -R_HP @ d_P  # O_P in H from O_H in P
        # (2.25)-(2.27), transcribed from the text
        np.testing.assert_allclose(p_HP, [R - r * math.cos(a), 0, (r * math.cos(a) ** 2 - 2 * R * math.cos(a) + r)
                                          / math.sin(a)], atol=1e-12)
        for p_P in ([-r, 0, h], [-r * math.sin(beta), -r * math.cos(beta), 0], [-r * math.sin(beta),
                                                                                r * math.cos(beta), 0]):
            p_H = R_HP @ np.array(p_P) + p_HP  # (2.20)-(2.22)
            assert abs(p_H[2]) < 1e-12 and abs(np.hypot(p_H[0], p_H[1]) - R) < 1e-12
        # the side contact is at -x^H, the end-face contacts are symmetric about x^H-z^H
        np.testing.assert_allclose(R_HP @ np.array([-r, 0, h]) + p_HP, [-R, 0, 0], atol=1e-12)
        # the peg's lowest end-face point is inside the bore, below the rim
        low = R_HP @ np.array([-r, 0, 0]) + p_HP
        assert low[2] < 0 and abs(low[0]) < R


def _penetration(a, shift_P=np.zeros(3)):
    """Deepest penetration (m) of the peg's surface into the wall below the rim or into the 45° chamfer above it, for
    the model's pose shifted by ``shift_P`` (in P); sampled densely around the three contacts."""
    R, r, w = G.hole_radius, G.peg_radius, G.chamfer
    h, beta = three_point_geometry(a, G)
    th_e = math.atan2(-math.cos(beta), -math.sin(beta))  # P_e1 on the end-face rim
    rim = np.concatenate([np.linspace(-np.pi, np.pi, 721), th_e + np.linspace(-0.02, 0.02, 4001),
                          -th_e + np.linspace(-0.02, 0.02, 4001)])
    pts = [np.stack([r * np.cos(rim), r * np.sin(rim), np.zeros_like(rim)], -1)]
    side_th = np.concatenate([np.linspace(-np.pi, np.pi, 361), np.pi + np.linspace(-0.02, 0.02, 81)])
    for z in np.concatenate([np.linspace(0, 0.02, 81), h + np.linspace(-2e-4, 2e-4, 401)]):
        pts.append(np.stack([r * np.cos(side_th), r * np.sin(side_th), np.full_like(side_th, z)], -1))
    R_HP = _R_HP(a)
    q = (np.concatenate(pts) + shift_P) @ R_HP.T - R_HP @ hole_offset_in_peg(a, G)
    rho = np.hypot(q[:, 0], q[:, 1])
    depth = np.where(q[:, 2] < 0, rho - R, np.where(q[:, 2] <= w, rho - R - q[:, 2], -np.inf))
    return depth.max()


def test_three_point_pose_touches_but_does_not_penetrate_the_bore_or_the_chamfer():
    for a in np.radians([3.5, 5.0, 10.0, 20.0, 30.0, 40.0]):
        assert -1e-7 < _penetration(a) < 1e-9  # touching (a sample within 0.1 µm of the wall), not inside
        # the check can fail: pushed 2 µm further into the wedge, or sideways, the peg is inside the wall
        for push in ([-2e-6, 0, 0], [0, 0, -2e-6], [0, 2e-6, 0]):
            assert _penetration(a, np.array(push)) > 5e-8


def test_wrench_equals_the_sum_of_the_contact_forces_and_moments():
    rng = np.random.default_rng(1)
    alpha, mu, F_c, F_e = _random_contacts(rng, 40)
    Fx, Fz, My = three_point_wrench(alpha, G, mu, F_c, F_e)
    h, beta = three_point_geometry(alpha, G)
    r = G.peg_radius
    for i in range(alpha.size):
        points = [np.array([-r, 0, h[i]]), np.array([-r * np.sin(beta[i]), -r * np.cos(beta[i]), 0]),
                  np.array([-r * np.sin(beta[i]), r * np.cos(beta[i]), 0])]
        forces = [F_c[i] * np.array([1, 0, mu[i]])] + [F_e[i] * np.array([mu[i], 0, 1])] * 2  # Fig. 2.3
        f = sum(forces)
        m = sum(np.cross(p, q) for p, q in zip(points, forces))
        np.testing.assert_allclose([f[0], f[2], m[1]], [Fx[i], Fz[i], My[i]], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([f[1], m[0], m[2]], 0, atol=1e-12)
    np.testing.assert_allclose(contact_forces(Fx, Fz, mu), (F_c, F_e), rtol=1e-10)


def _explicit_wrench(alpha, mu, F_c, F_e, kappa, y=1.0):
    """[F_x, F_z, M_y] summed from hand-placed contact forces: P_c with friction μ along +z^P, P_e1/P_e2 with
    x^P/z^P ratio κ and opposite y^P parts (the rims' radial squeeze)."""
    h, beta = three_point_geometry(alpha, G)
    r = G.peg_radius
    points = [np.array([-r, 0, h]), np.array([-r * np.sin(beta), -r * np.cos(beta), 0]),
              np.array([-r * np.sin(beta), r * np.cos(beta), 0])]
    forces = [F_c * np.array([1, 0, mu]), F_e * np.array([kappa, y, 1]), F_e * np.array([kappa, -y, 1])]
    f = sum(forces)
    m = sum(np.cross(p, q) for p, q in zip(points, forces))
    return f[0], f[2], m[1]


def test_end_face_force_ratio_recovers_the_lateral_share_of_explicit_contact_forces():
    """From hand-placed contact forces (``_explicit_wrench``) the ratio comes back; the planar model's own wrench
    gives κ = μ."""
    rng = np.random.default_rng(11)
    alpha, mu, F_c, F_e = _random_contacts(rng, 30)
    np.testing.assert_allclose(end_face_force_ratio(*three_point_wrench(alpha, G, mu, F_c, F_e), alpha, G, mu), mu,
                               atol=1e-9)
    kappa = rng.uniform(0.0, 1.0, alpha.size)
    for i in range(alpha.size):
        W = _explicit_wrench(alpha[i], mu[i], F_c[i], F_e[i], kappa[i], rng.uniform(0.0, 5.0))
        assert end_face_force_ratio(*W, alpha[i], G, mu[i]) == pytest.approx(kappa[i], abs=1e-8)
    with pytest.raises(ValueError, match="M_y"):
        end_face_force_ratio(30.0, 10.0, np.nan, 0.3, G, 0.25)


def test_end_face_estimate_inverts_hand_placed_forces_and_is_the_exact_root_at_kappa_mu():
    rng = np.random.default_rng(12)
    alpha, mu, F_c, F_e = _random_contacts(rng, 30)
    kappa = rng.uniform(0.0, 0.9, alpha.size)
    for i in range(alpha.size):
        W = _explicit_wrench(alpha[i], mu[i], F_c[i], F_e[i], kappa[i], rng.uniform(0, 5))
        a, valid = estimate_tilt_end_face(*W, G, mu[i], kappa[i])
        assert valid and a == pytest.approx(alpha[i], abs=1e-6)
    W = three_point_wrench(alpha, G, mu, F_c, F_e)
    np.testing.assert_allclose(estimate_tilt_end_face(*W, G, mu, mu)[0], estimate_tilt_flagged(*W, G, mu)[0],
                               atol=1e-12)
    a, valid = estimate_tilt_end_face([30.0, np.nan, 30.0], [10.0, 10.0, 5.0], [0.2, 0.2, 0.2], G, 0.25, 0.3)
    assert list(valid) == [True, False, False] and np.isnan(a[1:]).all()  # NaN input; F_z − μF_x < 0
    with pytest.raises(ValueError, match="end_face_ratio"):
        estimate_tilt_end_face(30.0, 10.0, 0.2, G, 0.5, 2.0)


def test_fit_end_face_ratio_recovers_the_cos_2phi_pattern():
    rng = np.random.default_rng(13)
    coeffs = np.array([0.3, -0.2])
    phi = np.radians([0.0, 90.0, 180.0, -90.0, 0.0, 0.0, 45.0, 30.0])
    alpha = rng.uniform(np.radians(8), np.radians(30), phi.size)
    kappa = end_face_ratio_at(phi, coeffs)
    np.testing.assert_allclose(kappa[:4], [0.1, 0.5, 0.1, 0.5])
    W = np.array([_explicit_wrench(a, 0.25, rng.uniform(20, 30), rng.uniform(1, 2), k) for a, k in zip(alpha, kappa)])
    np.testing.assert_allclose(fit_end_face_ratio(W, alpha, phi, G, 0.25), coeffs, atol=1e-9)
    with pytest.raises(ValueError, match="cos 2φ"):
        fit_end_face_ratio(W[:2], alpha[:2], np.radians([0.0, 180.0]), G, 0.25)


def test_exact_inverts_the_forward_model_to_1e_6_rad():
    rng = np.random.default_rng(2)
    alpha, mu, F_c, F_e = _random_contacts(rng, 5000)
    Fx, Fz, My = three_point_wrench(alpha, G, mu, F_c, F_e)
    est = estimate_tilt(Fx, Fz, My, G, mu, method="exact")
    assert np.max(np.abs(est - alpha)) < 1e-6
    # the dissertation's testbed press, 30 N / 10 N
    Fc, Fe = contact_forces(30.0, 10.0, 0.289)
    a = np.linspace(G.alpha_min + np.radians(0.5), np.radians(40), 200)
    assert np.max(np.abs(estimate_tilt(*three_point_wrench(a, G, 0.289, Fc, Fe), G, 0.289) - a)) < 1e-6


def test_exact_is_a_root_of_the_quartic_in_tan_half_alpha():
    """Second computation: (2.28) times (1 + t²)² / 2 in t = tan(α/2), solved by numpy's companion matrix."""
    rng = np.random.default_rng(3)
    R, r = G.hole_radius, G.peg_radius
    alpha, mu, F_c, F_e = _random_contacts(rng, 30)
    Fx, Fz, My = three_point_wrench(alpha, G, mu, F_c, F_e)
    # measured-looking perturbation: the root moves but stays in range
    My = My * (1 + rng.uniform(-0.02, 0.02, My.shape))
    est, valid = estimate_tilt_flagged(Fx, Fz, My, G, mu)
    for i in np.flatnonzero(valid):
        A, B = Fz[i] - mu[i] * Fx[i], Fx[i] - mu[i] * Fz[i]
        C = (r * Fz[i] - My[i]) * mu[i] ** 2 - r * Fx[i] * mu[i] + My[i]
        roots = np.roots([A * (R + r), 2 * B * (R + r), -2 * C, 2 * B * (R - r), -A * (R - r)])
        t = roots[np.abs(roots.imag) < 1e-9].real
        t = t[(t > math.tan(G.alpha_min / 2)) & (t < 1)]
        assert t.size == 1
        assert abs(2 * math.atan(t[0]) - est[i]) < 1e-8
    assert valid.sum() >= 25


def _eq_2_29(Fx, Fz, My, mu, r):
    """Eq. (2.29) transcribed from the dissertation, scalar by scalar (NaN for a negative square root)."""
    disc = r ** 2 * (Fx - mu * Fz) ** 2 + r * (Fz - mu * Fx) * ((r * Fz - My) * mu ** 2 - r * Fx * mu + My)
    if disc < 0:
        return math.nan
    num = math.sqrt(disc)
    return 2 * math.atan(-(Fx - mu * Fz) / (Fz - mu * Fx) + num / (r * (Fz - mu * Fx)))


def test_closed_form_is_eq_2_29_literally():
    rng = np.random.default_rng(4)
    alpha, mu, F_c, F_e = _random_contacts(rng, 300)
    Fx, Fz, My = three_point_wrench(alpha, G, mu, F_c, F_e)
    est, _ = estimate_tilt_flagged(Fx, Fz, My, G, mu, method="closed_form")
    ref = np.array([_eq_2_29(*v, G.peg_radius) for v in zip(Fx, Fz, My, mu)])
    np.testing.assert_allclose(est, ref, rtol=1e-13, atol=1e-15)  # NaN where both have no value
    assert np.isfinite(ref).mean() > 0.5
    # with R = r the approximation is exact: it inverts the forward model of a zero-clearance geometry
    g0 = PegHole(0.0127, 0.0127 * (1 - 1e-12), 0.001)
    a = rng.uniform(np.radians(2), np.radians(40), 100)
    w = three_point_wrench(a, g0, mu[:100], F_c[:100], F_e[:100])
    np.testing.assert_allclose(estimate_tilt(*w, g0, mu[:100], method="closed_form"), a, atol=1e-6)


def test_closed_form_error_grows_near_the_three_point_threshold():
    a = np.radians([5.0, 10.0, 20.0])
    err_exact, err_closed = closed_form_error(a, G, 0.0)
    assert np.max(np.abs(err_exact)) < 1e-9
    # measured: -4.33 deg at 5 deg, -0.67 deg at 10 deg (mu = 0, 30 N / 10 N)
    assert abs(np.degrees(err_closed[0])) > 4.0 and abs(np.degrees(err_closed[2])) < 0.2


def test_plot_closed_form_error(tmp_path):
    from scenarios.peg_alignment import plot_closed_form_error

    fig = plot_closed_form_error(G, [0.0, 0.289])
    fig.savefig(tmp_path / "e.png")
    assert (tmp_path / "e.png").stat().st_size > 1000


def _calibration_wrenches(mu):
    Fc, Fe = contact_forces(30.0, 10.0, mu)
    return np.stack(three_point_wrench(CALIBRATION_TILTS, G, mu, Fc, Fe), axis=-1)


@pytest.mark.parametrize("mu", [0.289, 0.1, 0.32])
def test_fit_friction_noiseless_four_points(mu):
    assert abs(fit_friction(_calibration_wrenches(mu), CALIBRATION_TILTS, G, mu0=0.4) - mu) < 0.005


def test_fit_friction_with_1N_force_noise():
    """σ = 1 N on F_x and F_z of the four calibration wrenches (M_y exact), 40 independent calibration sets.

    Measured over 200 sets: mean |μ̂ − μ| = 0.0097, 95th percentile 0.021, 3 % of sets beyond 0.03.
    """
    rng = np.random.default_rng(5)
    W = _calibration_wrenches(0.289)
    err = [abs(fit_friction(W + rng.normal(size=W.shape) * [1.0, 1.0, 0.0], CALIBRATION_TILTS, G) - 0.289)
           for _ in range(40)]
    assert np.mean(err) < 0.03 and np.percentile(err, 90) < 0.03


def test_degenerate_and_bad_inputs_raise():
    mu = 0.3
    with pytest.raises(ValueError, match="three-point"):
        estimate_tilt(30.0, mu * 30.0, 0.2, G, mu)  # F_z - mu F_x = 0: no end-face force
    with pytest.raises(ValueError, match="three-point"):
        estimate_tilt(30.0, 5.0, 0.2, G, mu)  # F_z - mu F_x < 0
    Fc, Fe = contact_forces(30.0, 10.0, 0.2)
    _, _, My_min = three_point_wrench(G.alpha_min + 1e-9, G, 0.2, Fc, Fe)
    with pytest.raises(ValueError, match="three-point"):
        estimate_tilt(30.0, 10.0, 0.9 * My_min, G, 0.2)  # below the threshold tilt: no root
    with pytest.raises(ValueError, match="three-point"):
        estimate_tilt(30.0, 10.0, -5.0, G, 0.2, method="closed_form")  # negative discriminant
    for args, name in (((np.nan, 10.0, 0.2), "F_x"), ((30.0, 10.0, np.inf), "M_y")):
        with pytest.raises(ValueError, match=name):
            estimate_tilt(*args, G, 0.2)
    with pytest.raises(ValueError, match="mu"):
        estimate_tilt(30.0, 10.0, 0.2, G, 1.0)
    with pytest.raises(ValueError, match="method"):
        estimate_tilt(30.0, 10.0, 0.2, G, 0.2, method="newton")
    with pytest.raises(ValueError, match="alpha"):
        three_point_wrench(G.alpha_min * 0.9, G, 0.2, 10.0, 1.0)
    with pytest.raises(ValueError, match="F_c"):
        three_point_wrench(0.2, G, 0.2, -1.0, 1.0)
    with pytest.raises(ValueError, match="peg_radius"):
        PegHole(0.0127, 0.0128)
    with pytest.raises(ValueError, match="wrenches"):
        fit_friction(np.ones((4, 2)), CALIBRATION_TILTS, G)
    with pytest.raises(ValueError, match="alphas"):
        fit_friction(np.ones((4, 3)), CALIBRATION_TILTS[:3], G)
    # the flag variant reports instead of raising
    a, ok = estimate_tilt_flagged([30.0, 30.0, np.nan], [10.0, 9.0, 10.0], [0.2, 0.2, 0.2], G, 0.3)
    assert ok.tolist() == [True, False, False] and np.isnan(a[2])


def test_contact_conditions_and_bounds():
    assert math.isclose(math.degrees(tilt_error_bound(G)), 2.785, abs_tol=5e-4)  # Sec. 2.4
    assert math.isclose(tilt_error_bound(G), math.acos(G.peg_radius / G.hole_radius), rel_tol=1e-12)
    assert three_point_possible(np.radians([2.7, 2.9]), G).tolist() == [False, True]
    a = np.radians(10.0)
    bound = G.hole_radius - G.peg_radius * math.cos(a) + G.chamfer
    assert math.isclose(position_error_bound(a, G), bound)
    assert chamfer_capture([bound - 1e-6, bound + 1e-6], a, G).tolist() == [True, False]
    assert errors_within_bounds([0.0005, 0.0015], [0.0, 0.0], np.radians([11, 11]), a, G).tolist() == [True, False]
    assert not errors_within_bounds(0.0, 0.0, a + 1.01 * tilt_error_bound(G), a, G)


def _tcp_wrench(Fx, Fz, My, psi, rng):
    """A 3-D TCP wrench for a hole leaning along azimuth psi (x^P = [cos, sin, 0]_T, z^P = -z_T)."""
    x = np.array([math.cos(psi), math.sin(psi), 0.0])
    y = np.array([math.sin(psi), -math.cos(psi), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.concatenate([My * y, Fx * x + Fz * z])


def test_azimuth_round_trip_and_hole_pose_in_3d():
    rng = np.random.default_rng(6)
    R = G.hole_radius
    for _ in range(30):
        a, mu = rng.uniform(np.radians(5), np.radians(30)), rng.uniform(0.0, 0.3)
        psi = rng.uniform(-math.pi, math.pi)
        Fc, Fe = contact_forces(30.0, 10.0, mu)
        Fx, Fz, My = three_point_wrench(a, G, mu, Fc, Fe)
        w = _tcp_wrench(float(Fx), float(Fz), float(My), psi, rng)
        fx, fz, my, psi_hat, off, ok = planar_wrench_from_tcp(w)
        assert ok and abs(math.remainder(psi_hat - psi, 2 * math.pi)) < 1e-12
        np.testing.assert_allclose([fx, fz, my], [Fx, Fz, My], rtol=1e-12)
        np.testing.assert_allclose(off, 0.0, atol=1e-12)
        alpha, psi2, p_TH, valid = misalignment_from_tcp_wrench(w, G, mu)
        assert valid and abs(alpha - a) < 1e-9 and psi2 == psi_hat
        R_TH, p = hole_pose_in_tcp(a, psi, G)
        np.testing.assert_allclose(p_TH, p, atol=1e-15)
        np.testing.assert_allclose(R_TH.T @ R_TH, np.eye(3), atol=1e-12)
        assert math.isclose(R_TH[2, 2], -math.cos(a), rel_tol=1e-12)  # hole axis out of the hole, against z_T
        # the three contacts, built in T from the peg geometry, lie on the rim circle of H
        h, beta = three_point_geometry(a, G)
        r = G.peg_radius
        x = np.array([math.cos(psi), math.sin(psi), 0.0])
        y = np.array([math.sin(psi), -math.cos(psi), 0.0])
        z = np.array([0.0, 0.0, -1.0])
        for q in (-r * x + h * z, -r * math.sin(beta) * x - r * math.cos(beta) * y,
                  -r * math.sin(beta) * x + r * math.cos(beta) * y):
            q_H = R_TH.T @ (q - p_TH)
            assert abs(q_H[2]) < 1e-12 and abs(np.hypot(q_H[0], q_H[1]) - R) < 1e-12
    # no lateral force: no azimuth
    assert not planar_wrench_from_tcp(np.array([0, 0, 0, 0, 0, -10.0]))[-1]


def test_press_azimuth_error_is_the_moment_angle_off_y():
    from leafsystems.alignment.contact_model import press_azimuth_error

    rng = np.random.default_rng(11)
    for _ in range(20):
        psi, e, My = rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0), rng.uniform(0.05, 0.3)
        w = _tcp_wrench(30.0, 10.0, My, psi, rng)
        assert abs(press_azimuth_error(w)) < 1e-12
        x = np.array([math.cos(psi), math.sin(psi), 0.0])
        w[:3] = My * (w[:3] / My * math.cos(e) + x * math.sin(e))  # the moment turned by e about z^P, in T
        assert abs(press_azimuth_error(w) - e) < 1e-12
        _, _, _, ok = misalignment_from_tcp_wrench(w, G, 0.2, max_press_error=abs(e) * 0.99)
        assert not ok


def test_estimator_leafsystem_on_fixed_inputs():
    from pydrake.systems.analysis import Simulator

    from leafsystems.alignment.estimator import ESTIMATE_LAYOUT, FtMisalignmentEstimator

    rng = np.random.default_rng(7)
    mu, a, psi = 0.25, np.radians(15.0), 0.7
    Fc, Fe = contact_forces(30.0, 10.0, mu)
    w = _tcp_wrench(*(float(v) for v in three_point_wrench(a, G, mu, Fc, Fe)), psi, rng)
    dut = FtMisalignmentEstimator(G, mu, period=1e-3, window=0.02)
    assert dut.window_samples == 20
    sim = Simulator(dut)
    ctx = sim.get_mutable_context()
    wrench_port, hold_port = dut.GetInputPort("wrench_tcp"), dut.GetInputPort("hold")
    wrench_port.FixValue(ctx, w)
    hold_port.FixValue(ctx, [1.0])
    out = dut.GetOutputPort("estimate")
    sim.AdvanceTo(0.010)  # window half full: nothing yet
    assert out.Eval(ctx)[ESTIMATE_LAYOUT["valid"]] == 0 and np.isnan(out.Eval(ctx)[0])
    sim.AdvanceTo(0.030)
    e = out.Eval(ctx).copy()
    assert e[ESTIMATE_LAYOUT["valid"]] == 1 and e[ESTIMATE_LAYOUT["samples"]] == 20
    assert abs(e[ESTIMATE_LAYOUT["press_error"]]) < 1e-12
    assert abs(e[ESTIMATE_LAYOUT["alpha"]] - a) < 1e-9 and abs(e[ESTIMATE_LAYOUT["psi"]] - psi) < 1e-12
    np.testing.assert_allclose(e[ESTIMATE_LAYOUT["p_TH"]], hole_pose_in_tcp(a, psi, G)[1], atol=1e-12)
    # a wrench that is not a three-point contact: the estimate is held, valid drops
    # a press not aimed along the lean plane: the moment turned by 10 deg about the peg axis
    misaimed = w.copy()
    tilt10 = math.radians(10.0)
    misaimed[:3] = w[:3] * math.cos(tilt10) + np.linalg.norm(w[:3]) * math.sin(tilt10) * np.array(
        [math.cos(psi), math.sin(psi), 0.0])
    wrench_port.FixValue(ctx, misaimed)
    sim.AdvanceTo(0.055)
    e_mis = out.Eval(ctx)
    assert e_mis[ESTIMATE_LAYOUT["valid"]] == 0 and abs(e_mis[ESTIMATE_LAYOUT["press_error"]] - tilt10) < 1e-9
    wrench_port.FixValue(ctx, _tcp_wrench(30.0, 2.0, 0.2, psi, rng))
    sim.AdvanceTo(0.080)  # the window holds only the new wrench since 0.075
    e = out.Eval(ctx).copy()
    assert e[ESTIMATE_LAYOUT["valid"]] == 0 and np.all(np.isfinite(e[:4]))
    sim.AdvanceTo(0.085)
    np.testing.assert_array_equal(out.Eval(ctx)[:4], e[:4])  # the last valid estimate (of a mixed window) is held
    # NaN samples are skipped; releasing the hold keeps the estimate; a new hold invalidates it until refilled
    wrench_port.FixValue(ctx, np.full(6, np.nan))
    sim.AdvanceTo(0.090)
    np.testing.assert_array_equal(out.Eval(ctx)[:4], e[:4])
    wrench_port.FixValue(ctx, w)
    hold_port.FixValue(ctx, [0.0])
    sim.AdvanceTo(0.100)
    np.testing.assert_array_equal(out.Eval(ctx)[:4], e[:4])
    hold_port.FixValue(ctx, [1.0])
    sim.AdvanceTo(0.110)
    assert out.Eval(ctx)[ESTIMATE_LAYOUT["valid"]] == 0
    sim.AdvanceTo(0.130)
    assert out.Eval(ctx)[ESTIMATE_LAYOUT["valid"]] == 1 and abs(out.Eval(ctx)[0] - a) < 1e-9
    with pytest.raises(ValueError, match="method"):
        FtMisalignmentEstimator(G, mu, method="newton")
    with pytest.raises(ValueError, match="window"):
        FtMisalignmentEstimator(G, mu, period=1e-3, window=1e-4)


def test_estimator_leafsystem_rim3d_in_a_diagram():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from leafsystems.alignment.contact_model import rim3d_moment
    from leafsystems.alignment.estimator import FtMisalignmentEstimator

    mu, a, psi, gamma = 0.25, np.radians(20.0), -2.0, np.radians(66.5)
    My = float(rim3d_moment(a, G, mu, 30.0, 10.0, rim_elevation=gamma)[0])
    builder = DiagramBuilder()
    est = builder.AddSystem(FtMisalignmentEstimator(G, mu, window=0.01, method="rim3d", rim_elevation=gamma))
    w = builder.AddSystem(ConstantVectorSource(_tcp_wrench(30.0, 10.0, My, psi, None)))
    hold = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(w.get_output_port(), est.GetInputPort("wrench_tcp"))
    builder.Connect(hold.get_output_port(), est.GetInputPort("hold"))
    builder.ExportOutput(est.GetOutputPort("estimate"), "estimate")
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.02)
    e = sim.get_system().GetOutputPort("estimate").Eval(sim.get_context())
    assert e[4] == 1 and abs(e[0] - a) < 1e-9 and abs(e[5] - psi) < 1e-12


def test_rim_normals_are_the_common_perpendicular_of_the_two_rims():
    """Second computation: the rim tangents by finite differences of the two circles, mapped with Eq. (2.13)."""
    from leafsystems.alignment.contact_model import rim_contact_normals

    R, r = G.hole_radius, G.peg_radius
    for a in np.radians([4.0, 8.0, 15.0, 25.0, 40.0]):
        p_e1, n = rim_contact_normals(a, G)
        _, beta = three_point_geometry(a, G)
        np.testing.assert_allclose(p_e1, [-r * math.sin(beta), -r * math.cos(beta), 0], atol=1e-15)
        R_HP = _R_HP(a)
        d_P = hole_offset_in_peg(a, G)
        th = math.atan2(p_e1[1], p_e1[0])
        p_H = R_HP @ (p_e1 - d_P)
        ph = math.atan2(p_H[1], p_H[0])
        e = 1e-7
        t1 = (np.array([math.cos(th + e), math.sin(th + e), 0]) - np.array([math.cos(th - e), math.sin(th - e), 0]))
        t2 = R_HP.T @ (np.array([math.cos(ph + e), math.sin(ph + e), 0]) - np.array([math.cos(ph - e),
                                                                                     math.sin(ph - e), 0]))
        assert abs(np.linalg.norm(n) - 1) < 1e-12
        assert abs(n @ t1) / np.linalg.norm(t1) < 1e-8 and abs(n @ t2) / np.linalg.norm(t2) < 1e-8
        # inside the peg rim's cone (towards the axis and up z^P) and the bore rim's cone (inwards, up, ≤ 45° chamfer)
        assert n @ np.array([math.sin(beta), math.cos(beta), 0]) > 0 and n[2] > 0
        n_H = R_HP @ n
        assert n_H @ (-p_H / R) > 0 and 0 < n_H[2] < math.sqrt(0.5)
        # a prescribed elevation: still normal to the bore's rim, at that angle above its plane, pointing inwards
        _, n66 = rim_contact_normals(a, G, rim_elevation=np.radians(66.5))
        n66_H = R_HP @ n66
        assert abs(np.linalg.norm(n66) - 1) < 1e-12 and abs(n66 @ t2) / np.linalg.norm(t2) < 1e-8
        assert math.isclose(math.degrees(math.asin(n66_H[2])), 66.5, abs_tol=1e-9) and n66_H @ (-p_H / R) > 0


def test_rim3d_statics_is_the_sum_of_its_contact_forces():
    from leafsystems.alignment.contact_model import rim3d_moment, rim_contact_normals

    rng = np.random.default_rng(8)
    r = G.peg_radius
    for _ in range(20):
        a, mu, Fz = rng.uniform(np.radians(8), np.radians(40)), rng.uniform(0, 0.3), rng.uniform(9.5, 14)
        My, Fc, Fe = rim3d_moment(a, G, mu, 30.0, Fz)
        h, _ = three_point_geometry(a, G)
        p1, n1 = rim_contact_normals(a, G)
        mirror = np.array([1.0, -1.0, 1.0])
        u = np.array([30.0, 0.0, Fz]) / math.hypot(30.0, Fz)
        forces, points = [Fc * np.array([1.0, 0.0, mu])], [np.array([-r, 0.0, h])]
        for p, n in ((p1, n1), (mirror * p1, mirror * n1)):
            t = u - (u @ n) * n
            forces.append(Fe * (n + mu * t / np.linalg.norm(t)))
            points.append(p)
            assert abs(np.linalg.norm(forces[-1] - Fe * n) - mu * Fe) < 1e-9  # friction μF_e, tangential
        f = sum(forces)
        m = sum(np.cross(p, q) for p, q in zip(points, forces))
        np.testing.assert_allclose([f[0], f[2], m[1]], [30.0, Fz, My], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose([f[1], m[0], m[2]], 0, atol=1e-10)


def test_rim3d_inverts_its_own_forward_model_and_the_planar_model_reads_low():
    from leafsystems.alignment.contact_model import rim3d_moment

    rng = np.random.default_rng(9)
    a = rng.uniform(np.radians(10), np.radians(40), 2000)
    mu, Fz = rng.uniform(0, 0.3, a.size), rng.uniform(9.5, 14, a.size)
    My, _, _ = rim3d_moment(a, G, mu, 30.0, Fz)
    assert np.max(np.abs(estimate_tilt(30.0, Fz, My, G, mu, method="rim3d") - a)) < 1e-6
    # the wrench of the rim3d model read by the planar exact root: low by 1.7-2.1 deg for mu = 0.289, 10-30 deg
    a = np.radians([10.0, 20.0, 30.0])
    planar = estimate_tilt(30.0, 10.0, rim3d_moment(a, G, 0.289, 30.0, 10.0)[0], G, 0.289)
    assert np.all(np.degrees(planar - a) < -1.5)
    with pytest.raises(ValueError, match="rim3d"):
        rim3d_moment(np.radians(20), G, 0.4, 30.0, 10.0)  # F_z < μF_x: no positive end-face force
    with pytest.raises(ValueError, match="rim_elevation"):
        estimate_tilt(30.0, 10.0, 0.2, G, 0.2, method="rim3d", rim_elevation=2.0)


def test_rim3d_with_drake_like_normals_explains_the_simulated_bias():
    """With the normals Drake's point contact reported at the rim (elevation ≈ 66.5°, ≈ 30° off the peg axis), the
    planar exact root reads 0.3–1.9° low for 10–30° at μ = 0.289 — the size of the bias seen in simulation."""
    from leafsystems.alignment.contact_model import rim3d_moment

    rng = np.random.default_rng(10)
    gamma = np.radians(66.5)
    a = rng.uniform(np.radians(10), np.radians(40), 1000)
    mu, Fz = rng.uniform(0, 0.3, a.size), rng.uniform(9.5, 14, a.size)
    My, _, _ = rim3d_moment(a, G, mu, 30.0, Fz, rim_elevation=gamma)
    est = estimate_tilt(30.0, Fz, My, G, mu, method="rim3d", rim_elevation=gamma)
    assert np.max(np.abs(est - a)) < 1e-6
    a = np.radians([10.0, 20.0, 30.0])
    bias = np.degrees(estimate_tilt(30.0, 10.0, rim3d_moment(a, G, 0.289, 30.0, 10.0, gamma)[0], G, 0.289) - a)
    assert np.all(bias < -0.2) and np.all(bias > -2.0) and np.all(np.diff(bias) < 0)


def _simulated_press(alpha_deg, mu, tilt_rate_deg_s):
    """A floating peg pressed 30 N along −x^P and 10 N along −z^P into the station's hole block (Drake point
    contact, 0.1 ms steps), its tilt held by a 20 N·m/rad PD whose command rises at ``tilt_rate_deg_s`` after
    0.2 s.  Returns the TCP wrench averaged over the last 10 ms of 0.4 s, the final true tilt and the largest and
    smallest |f_t|/|f_n| over the contacts."""
    from pydrake.geometry import Cylinder
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlantConfig
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem

    from models.testbed import HoleSpec, add_hole_block, contact_properties

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-4, contact_model="point",
                                                      discrete_contact_approximation="sap",
                                                      sap_near_rigid_threshold=0.1), builder)
    spec = HoleSpec()
    instance = plant.AddModelInstance("testbed")
    add_hole_block(plant, instance, RigidTransform(), spec=spec, mu=mu)
    r, length = G.peg_radius, 0.06
    peg = plant.AddRigidBody("peg", instance, SpatialInertia.SolidCylinderWithDensity(2700, r, length, [0, 0, 1]).Shift(
        [0, 0, -length / 2]))  # body frame = P: origin at the end-face centre, z into the peg
    plant.RegisterCollisionGeometry(peg, RigidTransform([0, 0, length / 2]), Cylinder(r, length), "peg",
                                    contact_properties(mu))
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    plant.Finalize()
    a0 = math.radians(alpha_deg)
    damping = 0.3 * min(peg.default_rotational_inertia().CalcPrincipalMomentsOfInertia()) / 1e-4

    class Press(LeafSystem):
        def __init__(self):
            super().__init__()
            self._x = self.DeclareVectorInputPort("x", plant.num_multibody_states())
            self.DeclareAbstractOutputPort("f", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                           self._calc)

        def _calc(self, context, out):
            x = self._x.Eval(context)
            R_WP = RotationMatrix(Quaternion(x[:4] / np.linalg.norm(x[:4])))
            a = a0 + math.radians(tilt_rate_deg_s) * max(0.0, context.get_time() - 0.2)
            Re = (RotationMatrix.MakeYRotation(-a) @ R_WP.inverse()).matrix()
            tau = 20.0 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]]) / 2
            force = ExternallyAppliedSpatialForce()
            force.body_index = peg.index()
            force.F_Bq_W = SpatialForce(tau - damping * x[7:10],
                                        R_WP.matrix() @ np.array([-30.0, 0.0, -10.0]) - 2.0 * x[10:13])
            out.set_value([force])

    press = builder.AddSystem(Press())
    builder.Connect(plant.get_state_output_port(), press.get_input_port())
    builder.Connect(press.get_output_port(), plant.get_applied_spatial_force_input_port())
    sim = Simulator(builder.Build())
    pc = plant.GetMyContextFromRoot(sim.get_mutable_context())
    R_HP = RotationMatrix.MakeYRotation(-a0)
    p_WH = np.array([0.0, 0.0, spec.base_height - spec.chamfer])  # O_H: the bore's rim circle
    start = p_WH - R_HP.matrix() @ hole_offset_in_peg(a0, G) + [1e-3, 0.0, 3e-4]  # slid in from 1 mm away
    plant.SetFreeBodyPose(pc, peg, RigidTransform(R_HP, start))
    wrenches, ratios = [], []
    for k in range(400):
        sim.AdvanceTo((k + 1) * 1e-3)
        if k < 390:
            continue
        X_WP = plant.EvalBodyPoseInWorld(pc, peg)
        f, m = np.zeros(3), np.zeros(3)
        results = plant.get_contact_results_output_port().Eval(pc)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            f_W = info.contact_force() * (1.0 if info.bodyB_index() == peg.index() else -1.0)  # on the peg
            n = info.point_pair().nhat_BA_W
            ratios.append(np.linalg.norm(f_W - (f_W @ n) * n) / abs(f_W @ n))
            f, m = f + f_W, m + np.cross(info.contact_point() - X_WP.translation(), f_W)
        R_PW = X_WP.rotation().inverse().matrix()
        flip = np.diag([1.0, -1.0, -1.0])  # P → TCP frame (z out of the peg)
        wrenches.append(np.concatenate([flip @ R_PW @ m, flip @ R_PW @ f]))
    z_P = plant.EvalBodyPoseInWorld(pc, peg).rotation().matrix()[:, 2]
    return np.mean(wrenches, axis=0), math.acos(z_P[2]), max(ratios), min(ratios)


@pytest.mark.slow
def test_planar_estimate_in_simulation_needs_slipping_contacts():
    """Second computation: Drake's contact solution.  With the tilt swept up (2°/s) every contact slips at
    |f_t| = μ|f_n| and the planar exact root with the true μ lands within 1.2° (measured +0.83°, +0.68°); under a
    static press friction is only partly mobilised (|f_t|/|f_n| down to 0.08–0.16) and the estimate is low
    (measured −5.0°, −1.2°)."""
    mu = 0.25
    for alpha_deg in (12.0, 20.0):
        w, a_true, ratio_max, ratio_min = _simulated_press(alpha_deg, mu, tilt_rate_deg_s=2.0)
        assert ratio_min > 0.97 * mu and ratio_max < 1.001 * mu
        alpha, _, _, ok = misalignment_from_tcp_wrench(w, G, mu, max_press_error=np.radians(2.0))
        assert ok and abs(alpha - a_true) < np.radians(1.2)
        w, a_true, _, ratio_min = _simulated_press(alpha_deg, mu, tilt_rate_deg_s=0.0)
        alpha, _, _, ok = misalignment_from_tcp_wrench(w, G, mu)
        assert ratio_min < 0.9 * mu and ok and alpha < a_true - np.radians(0.5)


def test_misalignment_from_tcp_wrench_flags_non_finite_wrenches_instead_of_raising():
    from leafsystems.alignment.contact_model import misalignment_from_tcp_wrench

    W = np.array([[0.0, 0.1, 0.0, np.nan, 0.0, -10.0], [np.nan, 0.1, 0.0, -30.0, 0.0, -10.0], [0.0] * 6])
    alpha, psi, p_TH, valid = misalignment_from_tcp_wrench(W, PegHole(), 0.25)
    assert not valid.any()
    assert np.all(np.isnan(alpha)) and np.all(np.isnan(p_TH))
