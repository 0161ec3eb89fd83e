"""Finite burns: timeline model, thrust arcs, and re-convergence of a plan with them.

Each maneuver (rendezvous.md, "Finite-burn timeline") is an attitude slew from
sun-pointing to the burn attitude (at most 15 min; the timeline uses the configured
value), then the burn on four 120 N engines, the last 0.3 m/s trimmed on two 10 N
engines. The burn is centred in time on the impulse point (the time at which the coast
arc reaches the maneuver's argument of latitude) and the thrust is held fixed in
inertial space along the impulse direction (RTN of the impulse point). Mass flow
``|T| / ve`` (ve = 2900 m/s, ascender 750 kg at insertion: *assumptions*).

:func:`reconverge_finite` re-solves the plan with finite burns (the same design
variables: the delivered ideal delta-v ``ve ln(m0/m1)`` in the impulse's RTN components,
and the free arguments of latitude) by a chord Newton iteration on the impulsive
Jacobian, and reports the *finite-burn loss*: the extra delta-v over the impulsive plan.

:func:`thrust_arc_sampled` flies the same burn on a project force model (the Monte Carlo
truth, :mod:`lunarmc.rendezvous.montecarlo` with ``rendezvous.finite.monte_carlo``) and also
returns the states at given epochs inside the burn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FiniteBurnModel", "thrust_arc", "thrust_arc_sampled", "reconverge_finite"]


@dataclass(frozen=True)
class FiniteBurnModel:
    """Finite-burn timeline of a maneuver.

    Attributes
    ----------
    main_thrust_n : float
        Main phase thrust (4 x 120 N = 480 N), N.
    trim_thrust_n : float
        Trim phase thrust (2 x 10 N = 20 N), N.
    trim_dv_mps : float
        Delta-v delivered by the trim engines at the end of the burn (0.3 m/s), m/s.
    ve_mps : float
        Effective exhaust velocity (2900 m/s, *assumption*), m/s.
    slew_s : float
        Attitude slew before the burn (at most 15 min), s.
    step_s : float
        Upper bound of the RK4 step during thrust, s.
    """

    main_thrust_n: float = 480.0
    trim_thrust_n: float = 20.0
    trim_dv_mps: float = 0.3
    ve_mps: float = 2900.0
    slew_s: float = 900.0
    step_s: float = 1.0

    def phases(self, dv_mps: float, mass_kg: float):
        """Durations (s) of the main and trim phases delivering ``dv_mps`` from ``mass_kg``.

        Rocket equation per phase: ``t = m0 ve / F (1 - exp(-dv / ve))``; a maneuver
        smaller than ``trim_dv_mps`` is flown on the trim engines only.
        """
        dv = abs(float(dv_mps))
        dv_trim = min(dv, self.trim_dv_mps)
        dv_main = dv - dv_trim
        ve = self.ve_mps
        t_main = mass_kg * ve / self.main_thrust_n * (1.0 - math.exp(-dv_main / ve))
        m1 = mass_kg * math.exp(-dv_main / ve)
        t_trim = m1 * ve / self.trim_thrust_n * (1.0 - math.exp(-dv_trim / ve))
        return t_main, t_trim

    def duration(self, dv_mps: float, mass_kg: float) -> float:
        """Total burn time (main + trim), s."""
        a, b = self.phases(dv_mps, mass_kg)
        return a + b

    def impulse_centroid(self, dv_mps: float, mass_kg: float) -> float:
        """Delta-v-weighted mean time of the burn after its start, s: ``int t dv / dv``.

        Per phase of constant thrust ``F`` (mass flow ``q = F / ve``) from mass ``m_a`` to
        ``m_b`` over ``T``: ``int_0^T s dv(s) = ve (m_a / q ln(m_a / m_b) - T)``. A burn whose
        centroid sits on an impulse time is, to first order in the burn duration, that
        impulse (the position it displaces by equals the impulse's); the main phase makes
        it earlier than the middle of the burn (the trim phase is long and weak).
        """
        dv = abs(float(dv_mps))
        if dv == 0.0:
            return 0.0
        t_main, t_trim = self.phases(dv, mass_kg)
        ve = self.ve_mps
        dv_trim = min(dv, self.trim_dv_mps)
        m1 = mass_kg * math.exp(-(dv - dv_trim) / ve)
        m2 = m1 * math.exp(-dv_trim / ve)
        total = 0.0
        for t_a, T, F, ma, mb, dvj in ((0.0, t_main, self.main_thrust_n, mass_kg, m1, dv - dv_trim),
                                       (t_main, t_trim, self.trim_thrust_n, m1, m2, dv_trim)):
            if T > 0.0:
                q = F / ve
                total += t_a * dvj + ve * (ma / q * math.log(ma / mb) - T)
        return total / dv


def thrust_arc(backend, t_s, x_s, mass_kg, dir_mci, model: FiniteBurnModel, dv_mps):
    """Integrate one burn from ``t_s`` with the thrust fixed along ``dir_mci``.

    RK4 with steps of at most ``model.step_s`` that end exactly on the phase boundary;
    the project backend uses :func:`lunarmc.core.integrators.rk4_step_thrust` with its
    force model, the Kepler backend a plain RK4 on point-mass gravity.

    Returns
    -------
    (t_e, x_e, m_e) : float, ndarray (6,), float
        End time (TDB s), MCI state and mass (kg).
    """
    t_main, t_trim = model.phases(dv_mps, mass_kg)
    y = np.concatenate([np.asarray(x_s, float), [float(mass_kg)]])
    t = float(t_s)
    for dur, thrust in ((t_main, model.main_thrust_n), (t_trim, model.trim_thrust_n)):
        if dur <= 0.0:
            continue
        n = max(1, int(math.ceil(dur / model.step_s)))
        h = dur / n
        tv = thrust * np.asarray(dir_mci, float)
        if hasattr(backend, "fa"):
            from lunarmc.core.integrators import rk4_step_thrust
            from lunarmc.forces import make_work

            work = make_work(backend.fa)
            tt = (float(tv[0]), float(tv[1]), float(tv[2]))
            for _ in range(n):
                rk4_step_thrust(t, y, h, tt, model.ve_mps, backend.fa, work, y)
                t += h
        else:
            def f(tq, yq):
                a = backend.accel(tq, yq[:6]) + tv / yq[6]
                return np.concatenate([yq[3:6], a, [-thrust / model.ve_mps]])

            for _ in range(n):
                k1 = f(t, y)
                k2 = f(t + h / 2, y + h / 2 * k1)
                k3 = f(t + h / 2, y + h / 2 * k2)
                k4 = f(t + h, y + h * k3)
                y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                t += h
    return t, y[:6].copy(), float(y[6])


def thrust_arc_sampled(fa, work, t_s, x_s, mass_kg, dir_mci, model: FiniteBurnModel, dv_mps, t_out=None):
    """Integrate one burn on the force arrays ``fa`` and sample it at ``t_out``.

    The burn of :func:`thrust_arc` (main phase ``model.main_thrust_n`` then trim phase
    ``model.trim_thrust_n``, durations :meth:`FiniteBurnModel.phases` of ``dv_mps`` from
    ``mass_kg``, thrust fixed in inertial space along ``dir_mci``, mass flow ``|T| / ve``)
    with classical RK4 (:func:`lunarmc.core.integrators.rk4_step_thrust`, the project
    force model ``accel_mci`` plus ``T / m``). Each phase is cut at the epochs of
    ``t_out`` inside it; every piece takes ``ceil(length / model.step_s)`` equal steps, so
    the phase boundary and every sample epoch are step ends (no interpolation). Since
    ``dm/dt`` is constant in each phase, RK4 integrates the mass exactly: the delivered
    ideal delta-v ``ve ln(m0 / m1)`` equals ``|dv_mps|`` to rounding. The
    phase ends are ``t_main`` and ``t_main + t_trim`` after ``t_s`` (steps are counted from
    the burn start; the returned end epoch ``t_s + t_main + t_trim`` and the sample epochs
    carry the ~1e-7 s spacing of doubles at ``t ~ 7e8 s``, i.e. < 0.2 mm along the orbit).

    Parameters
    ----------
    fa : ForceArrays
        Packed force model (:func:`lunarmc.forces.pack_force_model`).
    work : ndarray
        Its scratch buffer (:func:`lunarmc.forces.make_work`).
    t_s : float
        Burn start, TDB s.
    x_s : array_like (6,)
        State at ``t_s``, MCI (m, m/s).
    mass_kg : float
        Mass at ``t_s``, kg.
    dir_mci : array_like (3,)
        Unit thrust direction, MCI.
    model : FiniteBurnModel
    dv_mps : float
        Ideal delta-v to deliver, m/s (its magnitude is used).
    t_out : array_like (n,), optional
        Sample epochs, TDB s, increasing, in ``(t_s, t_e]``.

    Returns
    -------
    (t_e, x_e, m_e, y_out) : float, ndarray (6,), float, ndarray (n, 7)
        End time (TDB s), MCI state and mass (kg) at the end of the burn, and the rows
        ``(r, v, m)`` at ``t_out``.

    Raises
    ------
    ValueError
        If ``t_out`` is not increasing inside ``(t_s, t_e]``.
    """
    from lunarmc.core.integrators import rk4_step_thrust

    t_main, t_trim = model.phases(dv_mps, mass_kg)
    t0 = float(t_s)
    tau1 = t_main
    tau2 = t_main + t_trim
    t_e = t0 + tau2
    ts = np.zeros(0) if t_out is None else np.asarray(t_out, dtype=np.float64).ravel()
    if ts.size and (ts[0] <= t0 or ts[-1] > t_e or np.any(np.diff(ts) <= 0.0)):
        raise ValueError(f"thrust_arc_sampled: t_out must increase inside the burn ({t0!r}, {t_e!r}]")
    # Steps are taken in the time since the burn start (tau): at t ~ 7e8 s the spacing of
    # doubles is 1.2e-7 s, which would quantise the phase durations (and the delivered
    # delta-v by ~1e-7 m/s); the force model gets t0 + tau.
    taus = np.minimum(ts - t0, tau2)
    y = np.empty(7)
    y[:6] = np.asarray(x_s, dtype=np.float64)
    y[6] = float(mass_kg)
    y_out = np.empty((ts.size, 7))
    d = np.asarray(dir_mci, dtype=np.float64)
    tau = 0.0
    j = 0
    for a, b, thrust in ((0.0, tau1, model.main_thrust_n), (tau1, tau2, model.trim_thrust_n)):
        if not b > a:
            continue
        tt = (float(thrust * d[0]), float(thrust * d[1]), float(thrust * d[2]))
        for c in [float(x) for x in taus[(taus > a) & (taus < b)]] + [b]:
            n = max(1, int(math.ceil((c - tau) / model.step_s)))
            h = (c - tau) / n
            for _ in range(n):
                rk4_step_thrust(t0 + tau, y, h, tt, model.ve_mps, fa, work, y)
                tau += h
            tau = c
            while j < ts.size and taus[j] <= tau:
                y_out[j] = y
                j += 1
    return t_e, y[:6].copy(), float(y[6]), y_out


def reconverge_finite(problem, backend, impulsive, model: FiniteBurnModel, max_iter: int = 25,
                      tol_dv_mps: float = 1e-6, tol_u_rad: float = 1e-9):
    """Re-solve a converged impulsive plan with finite burns.

    Parameters
    ----------
    problem : lunarmc.rendezvous.correct.Problem
    backend :
        Planning model.
    impulsive : lunarmc.rendezvous.correct.Solution
        Converged impulsive plan (its Jacobian is the chord).
    model : FiniteBurnModel

    Returns
    -------
    dict
        ``solution`` (Solution flown with finite burns), ``loss_total_dv_mps`` (sum of the
        delivered delta-v minus the impulsive sum), ``loss_J_mps`` (same for the cost J),
        ``per_maneuver_loss_mps`` (4,).
    """
    from lunarmc.rendezvous.correct import correct

    sol = correct(problem, backend, C0=impulsive.C, finite=model, jacobian=impulsive.jacobian,
                  max_iter=max_iter, tol_dv_mps=tol_dv_mps, tol_u_rad=tol_u_rad)
    per = np.linalg.norm(sol.dv_rtn, axis=1) - np.linalg.norm(impulsive.dv_rtn, axis=1)
    return {"solution": sol, "loss_total_dv_mps": sol.total_dv_mps - impulsive.total_dv_mps,
            "loss_J_mps": sol.J_mps - impulsive.J_mps, "per_maneuver_loss_mps": per}
