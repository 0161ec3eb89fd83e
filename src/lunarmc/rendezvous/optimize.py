"""Optimisation of the maneuver positions and the map of total delta-v (rendezvous.md).

Cost (rendezvous.md): ``J = |dv1T| + |dv2N| + |dv3T| + sqrt(dv4R^2 + dv4T^2)``, a function
of the fixed positions ``(u1, u3, u4)`` through the converged plan.

Surrogate
---------
Every grid point of the map, and every trial point of the optimiser, needs a converged
plan. That is done on a *biased two-body surrogate*: the closed-form Kepler chain of
:mod:`lunarmc.rendezvous._kepler`, vectorised over points, solved by Newton with a
complex-step Jacobian, aiming at ``E_aim - b`` where the bias
``b = E_f,model(C*) - E_f,Kepler(C*)`` is measured once at a plan ``C*`` converged in
the planning model. At the calibration point the surrogate reproduces that plan
exactly; elsewhere it keeps the first-order effect of the perturbations (node and
apsis drift, mean-motion change) and misses only its variation with the maneuver
positions. The optimum is then re-converged in the planning model (and optionally
polished there), and both costs are reported. With a two-body planning model the bias
is zero and the surrogate is exact.

Map
---
:func:`dv_map` solves the surrogate on a full periodic grid of ``(u1, u3, u4)`` (windows
ignored), reports the unconstrained optimum, the near-optimal set (``J <= (1 + frac)
J_min``) and the distinct local minima of the grid (26-neighbourhood, periodic).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from lunarmc.rendezvous import deviation as dev
from lunarmc.rendezvous._kepler import lambda_to_u, mean_motion, u_to_lambda
from lunarmc.rendezvous.correct import Problem, Solution, correct, weights
from lunarmc.rendezvous.elements import TWO_PI, elements_to_state, state_to_elements, wrap_pi
from lunarmc.rendezvous.jacobian import design_map
from lunarmc.rendezvous.trajectory import elements_mce

__all__ = [
    "cost_J",
    "Surrogate",
    "make_surrogate",
    "batch_chain",
    "batch_solve",
    "optimize_positions",
    "polish_candidate",
    "MapResult",
    "dv_map",
    "map_figures",
]


def cost_J(dv_rtn) -> np.ndarray:
    """``|dv1T| + |dv2N| + |dv3T| + sqrt(dv4R^2 + dv4T^2)`` for (..., 4, 3) impulses, m/s."""
    d = np.asarray(dv_rtn)
    return np.abs(d[..., 0, 1]) + np.abs(d[..., 1, 2]) + np.abs(d[..., 2, 1]) + np.hypot(d[..., 3, 0], d[..., 3, 1])


# ---------------------------------------------------------------------------------------
# Vectorised two-body chain (complex-step safe)
# ---------------------------------------------------------------------------------------
def _rtn_vectors(r, v):
    rn = np.sqrt(np.sum(r * r, axis=-1))[..., None]
    e_r = r / rn
    h = np.cross(r, v)
    e_n = h / np.sqrt(np.sum(h * h, axis=-1))[..., None]
    return e_r, np.cross(e_n, e_r), e_n


def batch_chain(E0, U0, t0, revs, u, dv, t_f, mu):
    """Aim elements of many plans by closed-form two-body flight (MCE).

    Parameters
    ----------
    E0 : array_like (6,)
        Insertion elements (MCE).
    U0 : float
        Unwrapped insertion argument of latitude, rad.
    t0, t_f : float
        Insertion and aim times, s.
    revs : sequence of 4 int
    u : ndarray (M, 4)
        Arguments of latitude of the impulses (real or complex).
    dv : ndarray (M, 4, 3)
        RTN impulses, m/s (real or complex).
    mu : float

    Returns
    -------
    ndarray (M, 6)
        ``[a, ex, ey, i, Omega, U_f]`` at ``t_f`` (``U_f`` unwrapped).
    """
    M = u.shape[0]
    dtype = np.result_type(u, dv, float)
    E = np.broadcast_to(np.asarray(E0, float), (M, 6)).astype(dtype)
    E[:, 5] = U0
    t = np.full(M, float(t0), dtype=dtype)
    for k in range(4):
        Ut = TWO_PI * (int(revs[k]) - 1) + u[:, k]
        lam0 = u_to_lambda(E)
        E1 = E.copy()
        E1[:, 5] = Ut
        t = t + (u_to_lambda(E1) - lam0) / mean_motion(E[:, 0], mu)
        r, v = elements_to_state(E1, mu, strict=False)
        e_r, e_t, e_n = _rtn_vectors(r, v)
        v = v + dv[:, k, 0:1] * e_r + dv[:, k, 1:2] * e_t + dv[:, k, 2:3] * e_n
        E = state_to_elements(r, v, mu, strict=False)
        # (a trial that leaves the ellipse gives NaN rows: strict=False)
        E[:, 5] = Ut + wrap_pi(E[:, 5] - Ut)
    lam = u_to_lambda(E) + mean_motion(E[:, 0], mu) * (t_f - t)
    E[:, 5] = lambda_to_u(E[:, 0], E[:, 1], E[:, 2], lam)
    return E


def _unpack_batch(C, u_fixed, strategy):
    M = C.shape[0]
    u = np.array(u_fixed, dtype=np.result_type(C, float)).copy()
    dv = np.zeros((M, 4, 3), dtype=u.dtype)
    for j, (k, comp) in enumerate(design_map(strategy)):
        if comp == 3:
            u[:, k] = C[:, j]
        else:
            dv[:, k, comp] = C[:, j]
    return u, dv


@dataclass
class Surrogate:
    """Biased two-body surrogate of one planning problem (see the module docstring)."""

    problem: Problem
    E0: np.ndarray
    target: np.ndarray
    bias: np.ndarray

    @property
    def mu(self):
        return self.problem.mu_m3ps2


def make_surrogate(problem: Problem, solution: Solution | None = None) -> Surrogate:
    """Surrogate calibrated at ``solution`` (None: no bias, i.e. pure two-body)."""
    p = problem
    E0 = elements_mce(p.x0_mci, p.mu_m3ps2)
    bias = np.zeros(6)
    if solution is not None:
        u = solution.u_rad[None, :]
        dv = solution.dv_rtn[None, :, :]
        E_k = batch_chain(E0, p.U0_rad, p.t0_tdb_s, p.revs, u, dv, p.t_f_tdb_s, p.mu_m3ps2)[0]
        bias = solution.flight.E_f - E_k
        bias[4] = float(wrap_pi(bias[4]))
    return Surrogate(problem=p, E0=E0, target=np.asarray(p.E_aim, float) - bias, bias=bias)


def _batch_guess(sur: Surrogate, u_fixed, strategy):
    """Deviation-equation guesses for many position sets (vectorised)."""
    p = sur.problem
    ref = dev.reference_orbit(sur.E0, p.E_aim, p.mu_m3ps2)
    M = u_fixed.shape[0]
    U1 = TWO_PI * (p.revs[0] - 1) + u_fixed[:, 0]
    dphi0 = float(p.E_aim[5]) - p.U0_rad
    dphi1 = float(p.E_aim[5]) - U1
    dtheta = 1.5 * (ref.a - sur.E0[0]) / ref.a * dphi0
    dv1 = dtheta * ref.V / (3.0 * dphi1)
    V = ref.V
    rem = np.stack([p.E_aim[0] - sur.E0[0] - 2 * ref.a * dv1 / V,
                    p.E_aim[1] - sur.E0[1] - 2 * np.cos(u_fixed[:, 0]) * dv1 / V,
                    p.E_aim[2] - sur.E0[2] - 2 * np.sin(u_fixed[:, 0]) * dv1 / V], axis=-1)
    dv2, u2 = dev.outofplane_solve(p.E_aim[3] - sur.E0[3], float(wrap_pi(p.E_aim[4] - sur.E0[4])), ref,
                                   p.u2_range)
    C = np.zeros((M, 6))
    C[:, 0] = dv1
    C[:, 1] = dv2
    C[:, 2] = u2
    u3, u4 = u_fixed[:, 2], u_fixed[:, 3]
    if strategy == "fixed_u":
        A = np.zeros((M, 3, 3))
        A[:, 0, 0] = A[:, 0, 2] = 2 * ref.a / V
        A[:, 1, 0] = 2 * np.cos(u3) / V
        A[:, 1, 1] = np.sin(u4) / V
        A[:, 1, 2] = 2 * np.cos(u4) / V
        A[:, 2, 0] = 2 * np.sin(u3) / V
        A[:, 2, 1] = -np.cos(u4) / V
        A[:, 2, 2] = 2 * np.sin(u4) / V
        x = np.full((M, 3), np.nan)
        ok = np.abs(np.cos(u3 - u4) - 1.0) > 1e-9
        x[ok] = np.linalg.solve(A[ok], rem[ok][..., None])[..., 0]
        C[:, 3], C[:, 4], C[:, 5] = x[:, 0], x[:, 1], x[:, 2]
    else:
        for m in range(M):
            try:
                dv3, _, dv4, u4m = dev.inplane_solve(*rem[m], u3[m], u4[m], ref, "classical")
            except ValueError:
                dv3 = dv4 = u4m = np.nan
            C[m, 3], C[m, 4], C[m, 5] = dv3, dv4, u4m
    return C


def batch_solve(sur: Surrogate, u_fixed, strategy=None, C0=None, max_iter: int = 15,
                tol_dv_mps: float = 1e-7, tol_u_rad: float = 1e-10, chunk: int = 4096, miss_tol_m: float = 1.0,
                node_pass: bool = True):
    """Converge the surrogate plan at many position sets at once.

    Parameters
    ----------
    sur : Surrogate
    u_fixed : array_like (M, 4)
        ``u1..u4`` (rad); design-variable entries are ignored.
    strategy : str, optional
    C0 : array_like (M, 6), optional
        Starting designs (default: deviation-equation guesses).
    max_iter, tol_dv_mps, tol_u_rad :
        Newton controls.
    miss_tol_m : float
        A point counts as converged only if its scaled aim miss (m) is below this too.
    node_pass : bool
        Re-solve points whose ``u2`` converged outside ``problem.u2_range`` from the
        other line-of-nodes crossing (as :func:`lunarmc.rendezvous.correct.correct`).
    chunk : int
        Points per vectorised block.

    Returns
    -------
    C : ndarray (M, 6)
    converged : ndarray (M,) bool
    miss_m : ndarray (M,)
        Weighted aim miss (m) after the last iteration.
    """
    p = sur.problem
    strategy = strategy or p.strategy
    u_fixed = np.asarray(u_fixed, float)
    M = u_fixed.shape[0]
    C_all = _batch_guess(sur, u_fixed, strategy) if C0 is None else np.array(C0, float)
    conv = np.zeros(M, bool)
    miss = np.full(M, np.inf)
    W = weights(p.E_aim)
    dmap = design_map(strategy)
    is_u = np.array([c == 3 for _, c in dmap])
    h = 1e-20
    for s in range(0, M, chunk):
        sl = slice(s, min(M, s + chunk))
        C = C_all[sl].copy()
        uf = u_fixed[sl]
        m = C.shape[0]
        active = np.all(np.isfinite(C), axis=1)
        done = np.zeros(m, bool)
        for _ in range(max_iter):
            idx = np.nonzero(active & ~done)[0]
            if idx.size == 0:
                break
            Cc = np.repeat(C[idx].astype(complex)[:, None, :], 6, axis=1)
            Cc[:, np.arange(6), np.arange(6)] += 1j * h
            Cc = Cc.reshape(-1, 6)
            u_c, dv_c = _unpack_batch(Cc, np.repeat(uf[idx], 6, axis=0), strategy)
            with np.errstate(all="ignore"):
                Ef = batch_chain(sur.E0, p.U0_rad, p.t0_tdb_s, p.revs, u_c, dv_c, p.t_f_tdb_s, p.mu_m3ps2)
            Ef = Ef.reshape(idx.size, 6, 6)
            J = np.transpose(Ef.imag, (0, 2, 1)) / h  # (n, 6 rows E, 6 cols C)
            d = sur.target[None, :] - Ef[:, 0, :].real
            d[:, 4] = wrap_pi(d[:, 4])
            bad = ~np.all(np.isfinite(d), axis=1) | ~np.all(np.isfinite(J), axis=(1, 2))
            # freeze idle u columns (u with a near-zero maneuver)
            for j, (k, comp) in enumerate(dmap):
                if comp == 3:
                    mag = np.sqrt(sum(C[idx, i] ** 2 for i, (kk, cc) in enumerate(dmap) if kk == k and cc != 3))
                    J[mag < 1e-9, :, j] = 0.0  # exactly no plane change: u2 is undefined
            J[bad] = 0.0
            d[bad] = 0.0
            WJ = W[None, :, None] * J
            with np.errstate(all="ignore"):
                dC = np.einsum("nij,nj->ni", np.linalg.pinv(WJ, rcond=1e-12), W[None, :] * d)
            # limit wild steps (far from convergence): 50 m/s, 0.5 rad
            scale = np.ones(idx.size)
            big_dv = np.max(np.abs(dC[:, ~is_u]), axis=1) / 50.0
            big_u = np.max(np.abs(dC[:, is_u]), axis=1) / 0.5 if is_u.any() else np.zeros(idx.size)
            scale = 1.0 / np.maximum(1.0, np.maximum(big_dv, big_u))
            C[idx] += scale[:, None] * dC
            miss[s + idx] = np.linalg.norm(W[None, :] * d, axis=1)
            small = (np.max(np.abs(dC[:, ~is_u]), axis=1) < tol_dv_mps) & (
                np.max(np.abs(dC[:, is_u]), axis=1) < tol_u_rad if is_u.any() else True) & (scale == 1.0) \
                & (miss[s + idx] < miss_tol_m)
            done[idx[small]] = True
            active[idx[bad]] = False
        C_all[sl] = C
        conv[sl] = done & active
    if node_pass and p.u2_range is not None and (1, 3) in dmap:
        # maneuver 2 on the node outside its window: re-solve from the other node
        j2, jn = dmap.index((1, 3)), dmap.index((1, 2))
        u2 = np.mod(C_all[:, j2], TWO_PI)
        out = conv & ((u2 < p.u2_range[0]) | (u2 > p.u2_range[1])) & (np.abs(C_all[:, jn]) > 1e-9)
        if out.any():
            Cf = C_all[out].copy()
            Cf[:, jn] *= -1.0
            Cf[:, j2] += math.pi
            C2, c2, m2 = batch_solve(sur, u_fixed[out], strategy, C0=Cf, max_iter=max_iter, tol_dv_mps=tol_dv_mps,
                                     tol_u_rad=tol_u_rad, chunk=chunk, miss_tol_m=miss_tol_m, node_pass=False)
            u2b = np.mod(C2[:, j2], TWO_PI)
            good = c2 & (u2b >= p.u2_range[0]) & (u2b <= p.u2_range[1])
            idx = np.nonzero(out)[0][good]
            C_all[idx], miss[idx] = C2[good], m2[good]
    return C_all, conv, miss


# ---------------------------------------------------------------------------------------
# Bound-constrained optimisation of the positions
# ---------------------------------------------------------------------------------------
def _free_positions(strategy):
    """Indices of the maneuvers whose u is a fixed parameter to optimise."""
    fixed = [k for k in range(4) if (k, 3) not in design_map(strategy)]
    return fixed


def polish_candidate(problem: Problem, backend, sur: Surrogate, u0, C0, strategy, bounds, correct_kw,
                     rounds: int = 2, maxfev: int = 400):
    """Local optimum of ``J`` near ``u0``: surrogate Nelder-Mead, model re-solve, re-calibration.

    Each round minimises the surrogate from the current point (bounded by ``bounds``, a
    list of (lo, hi) per free position, or periodic when None), converges the plan there
    in the planning model and re-calibrates the surrogate at that plan, so that the
    bias is measured where the optimum is. Returns a dict with ``u_rad``, ``solution``
    (planning model), ``J_surrogate`` (last round), ``surrogate``, ``history`` (per round
    ``(u_deg, J_surrogate, J_model)``) and the evaluation counts.
    """
    from scipy.optimize import minimize

    free = _free_positions(strategy)
    u_best = np.array(u0, float).copy()
    C_best = np.array(C0, float)
    n_sur, n_mod = 0, 0
    hist = []
    sol = None
    J_sur = math.nan
    for _ in range(max(1, int(rounds))):
        def f_sur(x, sur=sur, C_ref=C_best):
            Uq = u_best.copy()
            Uq[free] = x
            Cq, cq, _ = batch_solve(sur, Uq[None, :], strategy, C0=C_ref[None, :])
            if not cq[0]:
                return 1e6
            return float(cost_J(_unpack_batch(Cq, Uq[None, :], strategy)[1])[0])

        res = minimize(f_sur, u_best[free], method="Nelder-Mead", bounds=bounds,
                       options=dict(xatol=1e-5, fatol=1e-6, maxfev=int(maxfev)))
        n_sur += int(res.nfev)
        x = np.asarray(res.x, float)
        if bounds is not None:
            x = np.clip(x, [b[0] for b in bounds], [b[1] for b in bounds])
        u_new = u_best.copy()
        u_new[free] = x
        J_sur = float(res.fun)
        C_start, _, _ = batch_solve(sur, u_new[None, :], strategy, C0=C_best[None, :])
        s_new = correct(problem.with_u(u_new), backend, C0=C_start[0], strategy=strategy, **correct_kw)
        n_mod += 1
        hist.append((np.degrees(np.mod(u_new[free], TWO_PI)).tolist(), J_sur, s_new.J_mps))
        if not s_new.converged:
            break
        moved = float(np.max(np.abs(np.mod(u_new[free] - u_best[free] + math.pi, TWO_PI) - math.pi)))
        u_best, C_best, sol = u_new, s_new.C, s_new
        sur = make_surrogate(problem.with_u(u_best), s_new)
        if moved < 1e-4:
            break
    if sol is None:
        sol = s_new
        u_best = u_new
    return {"u_rad": u_best, "solution": sol, "J_surrogate": J_sur, "surrogate": sur, "history": hist,
            "evaluations_surrogate": n_sur, "evaluations_model": n_mod}


def optimize_positions(problem: Problem, backend, bounds_rad, solution0: Solution | None = None,
                       strategy: str | None = None, grid_step_deg: float = 4.0, polish_full: bool = False,
                       maxfev_full: int = 60, correct_kw: dict | None = None, rounds: int = 2):
    """Minimise ``J`` over the fixed positions within bounds (bound-constrained).

    Parameters
    ----------
    problem : Problem
    backend :
        Planning model (used for the calibration plan and the final convergence).
    bounds_rad : dict {maneuver index 0..3: (lo, hi)}
        Bounds of the positions to optimise (``u1, u3, u4`` for ``fixed_u``;
        ``u1, u3`` for ``classical``), rad.
    solution0 : Solution, optional
        A converged plan in the planning model (calibrates the surrogate); computed at
        ``problem.u_rad`` when None.
    grid_step_deg : float
        Step of the surrogate grid search inside the bounds.
    polish_full : bool
        Also run a bounded Nelder-Mead in the planning model from the surrogate optimum.
    maxfev_full : int
        Evaluation budget of that polish.
    rounds : int
        Surrogate optimisations, each followed by a re-convergence in the planning
        model and a re-calibration of the surrogate at that plan (see
        :func:`polish_candidate`).

    Returns
    -------
    dict
        ``u_rad`` (4,), ``solution`` (Solution in the planning model), ``J_surrogate``,
        ``J_model``, ``evaluations``, ``runtime_s``, ``calibration`` (the calibration plan).
    """
    from scipy.optimize import minimize

    t_start = time.perf_counter()
    strategy = strategy or problem.strategy
    kw = dict(correct_kw or {})
    free = _free_positions(strategy)
    for k in free:
        if k not in bounds_rad:
            raise ValueError(f"optimize_positions: no bounds for maneuver {k + 1}")
    if solution0 is None:
        solution0 = correct(problem, backend, strategy=strategy, **kw)
    sur = make_surrogate(problem, solution0)
    # 1) surrogate grid inside the bounds
    axes = []
    for k in free:
        lo, hi = bounds_rad[k]
        n = max(2, int(math.ceil((hi - lo) / math.radians(grid_step_deg))) + 1)
        axes.append(np.linspace(lo, hi, n))
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(free))
    U = np.tile(problem.u_rad, (mesh.shape[0], 1))
    U[:, free] = mesh
    C, conv, _ = batch_solve(sur, U, strategy)
    u_, dv_ = _unpack_batch(C, U, strategy)
    Jg = np.where(conv, cost_J(dv_), np.inf)
    if not np.isfinite(Jg).any():
        raise RuntimeError("optimize_positions: the surrogate converged at no grid point inside the bounds")
    i0 = int(np.argmin(Jg))
    n_eval = mesh.shape[0]

    # 2) Nelder-Mead on the surrogate from the best grid point, re-converged in the
    #    planning model and re-calibrated there (``rounds`` times)
    bnds = [bounds_rad[k] for k in free]
    u0 = problem.u_rad.copy()
    u0[free] = mesh[i0]
    pol = polish_candidate(problem, backend, sur, u0, C[i0], strategy, bnds, kw, rounds=rounds)
    n_eval += pol["evaluations_surrogate"]
    u_best, sol, J_sur, sur = pol["u_rad"], pol["solution"], pol["J_surrogate"], pol["surrogate"]
    x_best = u_best[free]
    n_full = pol["evaluations_model"]
    if polish_full:
        cache = {"C": sol.C}

        def f_full(x):
            Uq = problem.u_rad.copy()
            Uq[free] = x
            try:
                s = correct(problem.with_u(Uq), backend, C0=cache["C"], strategy=strategy, **kw)
            except (ValueError, RuntimeError):
                return 1e6
            if not s.converged:
                return 1e6
            cache["C"] = s.C
            return s.J_mps

        res2 = minimize(f_full, x_best, method="Nelder-Mead", bounds=bnds,
                        options=dict(xatol=1e-4, fatol=1e-4, maxfev=int(maxfev_full),
                                     initial_simplex=_simplex(x_best, bnds, 0.01)))
        n_full += int(res2.nfev)
        if res2.fun < sol.J_mps:
            u_best[free] = np.clip(res2.x, [b[0] for b in bnds], [b[1] for b in bnds])
            sol = correct(problem.with_u(u_best), backend, C0=cache["C"], strategy=strategy, **kw)
    return {"u_rad": np.mod(u_best, TWO_PI), "solution": sol, "J_surrogate": J_sur, "J_model": sol.J_mps,
            "evaluations_surrogate": n_eval, "evaluations_model": n_full,
            "runtime_s": time.perf_counter() - t_start, "calibration": solution0, "surrogate": sur}


def _simplex(x0, bnds, step):
    pts = [np.array(x0, float)]
    for j in range(len(x0)):
        x = np.array(x0, float)
        lo, hi = bnds[j]
        x[j] = x[j] + step if x[j] + step <= hi else x[j] - step
        pts.append(x)
    return np.array(pts)


# ---------------------------------------------------------------------------------------
# Map of J over (u1, u3, u4)
# ---------------------------------------------------------------------------------------
@dataclass
class MapResult:
    """Outcome of :func:`dv_map` (angles in degrees in the table)."""

    table: "object"  # pandas.DataFrame
    optimum: dict
    near_optimal: dict
    local_minima: list
    step_deg: float
    runtime_s: float
    surrogate_bias: np.ndarray


def dv_map(sur: Surrogate, step_deg: float = 5.0, strategy: str | None = None, near_optimal_frac: float = 0.01,
           max_local_minima: int = 20) -> MapResult:
    """Map ``J`` over the periodic grid ``(u1, u3, u4)`` in [0, 360) deg, windows ignored.

    Returns
    -------
    MapResult
        ``table`` columns: ``u1_deg, u3_deg, u4_deg, J_mps, dv1T_mps, dv2N_mps, u2_deg, dv3T_mps,
        dv4R_mps, dv4T_mps, converged, miss_m``.
    """
    import pandas as pd

    t_start = time.perf_counter()
    p = sur.problem
    strategy = strategy or p.strategy
    if strategy != "fixed_u":
        raise ValueError("dv_map: the map is defined for the fixed_u strategy (u1, u3, u4 fixed)")
    n = int(round(360.0 / step_deg))
    if n < 3 or abs(n * step_deg - 360.0) > 1e-9:
        raise ValueError(f"dv_map: step_deg = {step_deg!r} must divide 360 into at least 3 steps")
    g = np.radians(np.arange(n) * step_deg)
    G1, G3, G4 = np.meshgrid(g, g, g, indexing="ij")
    U = np.tile(p.u_rad, (G1.size, 1))
    U[:, 0], U[:, 2], U[:, 3] = G1.ravel(), G3.ravel(), G4.ravel()
    C, conv, miss = batch_solve(sur, U, strategy)
    _, dv = _unpack_batch(C, U, strategy)
    J = np.where(conv, cost_J(dv), np.nan)
    df = pd.DataFrame({
        "u1_deg": np.degrees(U[:, 0]), "u3_deg": np.degrees(U[:, 2]), "u4_deg": np.degrees(U[:, 3]),
        "J_mps": J, "dv1T_mps": C[:, 0], "dv2N_mps": C[:, 1], "u2_deg": np.degrees(np.mod(C[:, 2], TWO_PI)),
        "dv3T_mps": C[:, 3], "dv4R_mps": C[:, 4], "dv4T_mps": C[:, 5], "converged": conv, "miss_m": miss,
    })
    if not np.isfinite(J).any():
        raise RuntimeError("dv_map: no grid point converged")
    i = int(np.nanargmin(J))
    Jmin = float(J[i])
    opt = {"u1_deg": float(df.u1_deg[i]), "u3_deg": float(df.u3_deg[i]), "u4_deg": float(df.u4_deg[i]),
           "J_mps": Jmin}
    near = np.isfinite(J) & (J <= Jmin * (1.0 + near_optimal_frac))
    near_info = {"frac": near_optimal_frac, "threshold_mps": Jmin * (1.0 + near_optimal_frac),
                 "count": int(near.sum()), "share_of_grid": float(near.sum() / J.size)}
    # local minima on the periodic grid
    Jc = np.where(np.isfinite(J), J, np.inf).reshape(n, n, n)
    is_min = np.isfinite(Jc)
    for d1 in (-1, 0, 1):
        for d3 in (-1, 0, 1):
            for d4 in (-1, 0, 1):
                if d1 == d3 == d4 == 0:
                    continue
                is_min &= Jc <= np.roll(Jc, (d1, d3, d4), axis=(0, 1, 2))
    idx = np.argwhere(is_min)
    mins = sorted(({"u1_deg": float(df.u1_deg.iat[i]), "u3_deg": float(df.u3_deg.iat[i]),
                    "u4_deg": float(df.u4_deg.iat[i]), "J_mps": float(Jc[a, b, c]), "row": int(i)}
                   for a, b, c in idx for i in [int((a * n + b) * n + c)]),
                  key=lambda m: m["J_mps"])
    near_info["local_minima_within_frac"] = int(sum(m["J_mps"] <= near_info["threshold_mps"] for m in mins))
    near_info["local_minima_total"] = len(mins)
    return MapResult(table=df, optimum=opt, near_optimal=near_info, local_minima=mins[:max_local_minima],
                     step_deg=float(step_deg), runtime_s=time.perf_counter() - t_start,
                     surrogate_bias=sur.bias.copy())


def map_figures(result: MapResult, out_dir, u1_slice_deg: float | None = None, windows_deg=None):
    """Write the two map figures (PNG): J(u1) with u3, u4 optimised; J(u3, u4) at u1.

    Parameters
    ----------
    result : MapResult
    out_dir : path-like
    u1_slice_deg : float, optional
        ``u1`` of the (u3, u4) slice (default: the grid optimum's ``u1``; the nearest
        grid value is used).
    windows_deg : dict, optional
        ``{1: (lo, hi), 3: ..., 4: ...}`` whole-maneuver ranges to draw.

    Returns
    -------
    list of pathlib.Path
    """
    from pathlib import Path

    from lunarmc.io import save_figure

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = result.table
    prof = df.groupby("u1_deg")["J_mps"].min()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(prof.index, prof.values, "-o", ms=3)
    ax.axhline(result.near_optimal["threshold_mps"], ls=":", c="gray", label=f"J_min (1 + {result.near_optimal['frac']:g})")
    if windows_deg and 1 in windows_deg:
        ax.axvspan(*windows_deg[1], color="green", alpha=0.1, label="maneuver-1 window")
    ax.set_xlabel("u1 (deg, MCE)")
    ax.set_ylabel("J = min over (u3, u4)  (m/s)")
    ax.set_title("Total delta-v J vs u1 (u3, u4 optimised on the grid)")
    finite = prof.values[np.isfinite(prof.values)]
    if finite.size:
        ax.set_ylim(0.98 * finite.min(), min(finite.max(), 3.0 * finite.min()))
    ax.legend(fontsize=8)
    fig.tight_layout()
    p1 = out / "dv_map_J_vs_u1.png"
    save_figure(fig, p1, dpi=120)
    plt.close(fig)

    u1s = np.unique(df.u1_deg.values)
    target = result.optimum["u1_deg"] if u1_slice_deg is None else float(u1_slice_deg) % 360.0
    u1 = float(u1s[np.argmin(np.abs(((u1s - target) + 180.0) % 360.0 - 180.0))])
    sl = df[df.u1_deg == u1].pivot(index="u4_deg", columns="u3_deg", values="J_mps")
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    Jmin = result.optimum["J_mps"]
    im = ax.pcolormesh(sl.columns.values, sl.index.values, sl.values, shading="nearest", cmap="viridis",
                       vmin=Jmin, vmax=2.0 * Jmin)
    fig.colorbar(im, ax=ax, label="J (m/s)")
    if windows_deg and 3 in windows_deg and 4 in windows_deg:
        (a, b), (c, d) = windows_deg[3], windows_deg[4]
        ax.plot([a, b, b, a, a], [c, c, d, d, c], "w--", lw=1, label="windows")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("u3 (deg)")
    ax.set_ylabel("u4 (deg)")
    ax.set_title(f"J over (u3, u4) at u1 = {u1:g} deg")
    fig.tight_layout()
    p2 = out / "dv_map_J_u3_u4.png"
    save_figure(fig, p2, dpi=120)
    plt.close(fig)
    return [p1, p2]
