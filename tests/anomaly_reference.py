"""Independent references for the per-run gravity anomaly (imported by the Monte Carlo tests).

Nothing here uses lunarmc's coefficient formulas or spherical-harmonic kernel: the degree
<= L part of a point mass comes from the addition theorem collapsed onto the angle between
field point and mass (``sum_n<=L r_k^n / r^(n+1) P_n(cos psi)``, numpy's Legendre series),
differentiated by central differences.
"""

from __future__ import annotations

import numpy as np


def high_pass_point_mass(p, r_k, base_degree, h=1.0):
    """Acceleration (m/s^2 per unit GM) at ``p`` (m) of a point mass at ``r_k`` minus its degree
    <= ``base_degree`` part. Central differences with ``h`` = 1 m: truncation ~1e-25, rounding
    ~1e-22 against gradients ~1e-13 m/s^2 per m^3/s^2."""
    p = np.asarray(p, dtype=float)
    r_k = np.asarray(r_k, dtype=float)
    rk = float(np.linalg.norm(r_k))

    def u_low(x):
        r = float(np.linalg.norm(x))
        mu = float(x @ r_k / (r * rk))
        return float(np.polynomial.legendre.legval(mu, [rk ** n / r ** (n + 1) for n in range(base_degree + 1)]))

    g = np.zeros(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        g[j] = (u_low(p + e) - u_low(p - e)) / (2.0 * h)
    d = p - r_k
    return -d / np.linalg.norm(d) ** 3 - g


def linearised_mean_square(points_pa, r_pa, gm, enu, base_degree, sigma_mass=0.2, sigma_pos_m=20e3,
                           h_pos_m=100.0):
    """Expected ``|da|^2`` (m^2/s^4) at each point of the mascon dispersion (GM x (1 + e), position
    + d, e ~ N(0, sigma_mass^2), d ~ N(0, sigma_pos^2) per east/north/up axis, independent per basin):

    ``sum_k GM_k^2 [sigma_e^2 |u_k|^2 + sigma_d^2 (1 + sigma_e^2) sum_axes |du_k/dr_k . e_axis|^2]``

    with ``u_k`` the high-passed unit field (:func:`high_pass_point_mass`). The first two terms
    are the linearisation; ``sigma_e^2 sigma_d^2`` is the exact mean square of the product term
    ``e (grad u . d)``; what is left is of relative order ``(sigma_d / distance)^2`` (< 0.3 %
    at >= 400 km from the points). Derivatives along the axes by central differences of
    ``h_pos_m``.
    """
    pts = np.asarray(points_pa, dtype=float).reshape(-1, 3)
    out = np.zeros(pts.shape[0])
    for k in range(len(gm)):
        for i, p in enumerate(pts):
            u = high_pass_point_mass(p, r_pa[k], base_degree)
            s = sigma_mass ** 2 * float(u @ u)
            for a in range(3):
                e = enu[k, a] * h_pos_m
                du = (high_pass_point_mass(p, r_pa[k] + e, base_degree)
                      - high_pass_point_mass(p, r_pa[k] - e, base_degree)) / (2.0 * h_pos_m)
                s += sigma_pos_m ** 2 * (1.0 + sigma_mass ** 2) * float(du @ du)
            out[i] += gm[k] ** 2 * s
    return out


def monte_carlo_mean_square(anomaly, force_arrays, points_pa, srcs, n_draws, key):
    """Mean ``|da|^2`` at each point over ``n_draws`` of the mascon sources (the sampler's own draws
    of ``mascon_mass_scale`` / ``mascon_position``; the coefficient source not drawn), through the
    run path: :meth:`TruthAnomaly.run_terms` -> :func:`lunarmc.forces.with_anomaly` ->
    :func:`lunarmc.core.forces.anomaly_pa`."""
    from lunarmc.core import forces as cf
    from lunarmc.forces import make_work, with_anomaly
    from lunarmc.mc.samplers import inputs_by_source, sample_inputs

    msrc = [s for s in srcs if s.name in ("mascon_mass_scale", "mascon_position")]
    table = sample_inputs(msrc, range(n_draws), 20261214, key)
    pts = np.asarray(points_pa, dtype=float).reshape(-1, 3)
    acc = np.zeros(pts.shape[0])
    for row in table.to_dict("records"):
        rows, dC, dS = anomaly.run_terms(inputs_by_source(row, msrc), None, srcs)
        fa = with_anomaly(force_arrays, rows, dC, dS)
        w = make_work(fa)
        for i, p in enumerate(pts):
            a = np.array(cf.anomaly_pa(p[0], p[1], p[2], fa, w))
            acc[i] += float(a @ a)
    return acc / n_draws
