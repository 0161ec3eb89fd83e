"""Ground orbit determination of the ascender with a filterpy extended Kalman filter.

The filter (:class:`OrbitDeterminationFilter`, a :class:`filterpy.kalman.ExtendedKalmanFilter`
of filterpy >= 2.0, which does the filter algebra) runs through the tracking arcs from
orbit insertion to the aim point; its solution at the data cutoff before maneuvers 2, 3
and 4 is what the re-planning uses.

State ``[r (3), v (3), b_rho (S), b_rhodot (S)]``: MCI position (m) and velocity (m/s) and
the constant range (m) and range-rate (m/s) bias of each of the ``S`` stations (the bias
blocks can be switched off). Measurements: two-way range and range-rate of every
visible station at an epoch, stacked in one update (:func:`lunarmc.core.tracking.epoch_model`
gives ``h(x)`` and ``H``); the residuals are plain differences (``residual=np.subtract``:
no angle is measured, so nothing needs wrapping).

Prediction: the state and its 6x6 STM with the **onboard** (planning) force model by
fixed-step RK4 (:func:`lunarmc.core.integrators.rk4_propagate_stm`, the kernel behind
:func:`lunarmc.integrate.propagate_stm` with ``method='rk4'``; called directly with a
preallocated work buffer because it sits in the hot loop), step ``<= step_s`` (30 s:
1e-3 m local error over a 60 s interval at 15 km perilune, measured against DOP853).
Process noise: state-noise compensation (SNC) for the unmodelled accelerations (gravity
beyond the onboard degree, SRP, Sun, ...), white acceleration noise of power spectral
density ``q`` (m^2/s^3) per axis::

    Q_rr = q dt^3 / 3 I,   Q_rv = q dt^2 / 2 I,   Q_vv = q dt I

applied over intervals of at most ``max_predict_s``. ``q`` may be given, or derived
(:func:`snc_psd_from_models`) from the difference between the truth and onboard
accelerations along the nominal trajectory: for a first-order Gauss-Markov error of
variance ``sigma^2`` and correlation time ``tau`` the low-frequency PSD is
``2 sigma^2 tau``.

Maneuvers: the estimate receives the commanded delta-v; the covariance the execution
error covariance (:func:`execution_covariance`, magnitude 1 % + 0.02 m/s, pointing
0.5 deg per axis by default).

Consistency: normalised estimation error squared ``NEES = e^T P^-1 e`` (truth known in
a simulation) and normalised innovation squared ``NIS = y^T S^-1 y`` (from filterpy's
``y`` and ``SI``) per update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from lunarmc.core import integrators as ci
from lunarmc.core import tracking as ct
from lunarmc.errors import ConfigError

__all__ = [
    "ODSettings",
    "OrbitDeterminationFilter",
    "snc_q",
    "snc_psd_from_models",
    "execution_covariance",
    "nees",
]

PARAMS_PATH = "montecarlo.rendezvous.error_sources.orbit_determination.params"


@dataclass(frozen=True)
class ODSettings:
    """Orbit-determination settings (the ``orbit_determination`` source ``params``).

    Attributes
    ----------
    process_noise_psd_m2ps3 : float or None
        SNC acceleration PSD per axis, m^2/s^3; None (config ``"auto"``, the default):
        derived per nominal arc from the truth - onboard acceleration difference.
    process_noise_scale : float
        Factor on the derived PSD (2.0: the gravity error is deterministic and correlated
        over revolutions, so its white-noise equivalent is made conservative; with the
        default models, 20 seeded runs: every component within 3 sigma, ensemble NEES
        1.3 / 1.2 / 5.4 before maneuvers 2 / 3 / 4, where 1.0 gives 9.5 before m4).
    process_noise_floor_m2ps3 : float
        Lower bound of the PSD (1e-14). It covers the prediction's own error: RK4 at
        30 s departs from the DOP853 truth by ~0.9 m in 10 h, an acceleration of ~1e-9
        m/s^2 correlated over a revolution (2 sigma^2 tau ~ 1.4e-14). With the truth
        model equal to the onboard model the ensemble NEES is 5.2-5.5 (6 expected) with
        this floor, 9-11 with 1e-16 and ~4 with 1e-13.
    step_s : float
        RK4 step of the prediction, s (30).
    max_predict_s : float
        Longest single prediction interval (the SNC formula is applied per interval), s.
    cutoff_before_maneuver_s : float
        Data cutoff before each re-planned maneuver's predicted impulse time, s
        (1800 s, *assumption*: time to compute and upload the plan).
    estimate_biases : bool
        Estimate the station biases (else the state has only r, v).
    apriori_floor_m, apriori_floor_mps : float
        Added (1-sigma, per axis) to the a-priori covariance from the insertion
        dispersions, so that it is never singular.
    relinearize_updates, relinearize_iterations : int
        After the first ``relinearize_updates`` updates following the a priori and each
        maneuver, that stretch of data is processed again ``relinearize_iterations``
        times about the improved trajectory (see :class:`OrbitDeterminationFilter`);
        0 switches this off.
    """

    process_noise_psd_m2ps3: float | None = None
    process_noise_scale: float = 2.0
    process_noise_floor_m2ps3: float = 1e-14
    step_s: float = 30.0
    max_predict_s: float = 300.0
    cutoff_before_maneuver_s: float = 1800.0
    estimate_biases: bool = True
    apriori_floor_m: float = 1.0
    apriori_floor_mps: float = 1e-3
    relinearize_updates: int = 10
    relinearize_iterations: int = 2

    KEYS = ("process_noise_psd_m2ps3", "process_noise_scale", "process_noise_floor_m2ps3", "step_s",
            "max_predict_s", "cutoff_before_maneuver_s", "estimate_biases", "apriori_floor_m",
            "apriori_floor_mps", "relinearize_updates", "relinearize_iterations")

    @classmethod
    def from_params(cls, params: Mapping | None, path: str = PARAMS_PATH) -> "ODSettings":
        """Settings from the source params (other keys, e.g. the tracking ones, ignored).

        Raises
        ------
        ConfigError
            ``<path>.<key>`` for a wrong type or a value out of range.
        """
        p = dict(params or {})
        kw = {}
        for key in cls.KEYS:
            if key not in p:
                continue
            v = p[key]
            if key == "estimate_biases":
                if not isinstance(v, bool):
                    raise ConfigError(f"{path}.{key}", f"expected true or false, got {v!r}")
                kw[key] = v
                continue
            if key == "process_noise_psd_m2ps3" and (v is None or v == "auto"):
                kw[key] = None
                continue
            if key.startswith("relinearize"):
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise ConfigError(f"{path}.{key}", f"expected an integer >= 0, got {v!r}")
                kw[key] = int(v)
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{path}.{key}", f"expected a finite number"
                                  f"{' or auto' if key == 'process_noise_psd_m2ps3' else ''}, got {v!r}")
            v = float(v)
            positive = key in ("step_s", "max_predict_s")
            if v < 0 or (positive and v == 0):
                raise ConfigError(f"{path}.{key}", f"must be {'>' if positive else '>='} 0, got {v}")
            kw[key] = v
        return cls(**kw)


def snc_q(dt_s: float, q_m2ps3: float) -> np.ndarray:
    """6x6 SNC process noise of white acceleration noise of PSD ``q`` over ``dt_s``."""
    dt = abs(float(dt_s))
    q = float(q_m2ps3)
    Q = np.zeros((6, 6))
    a, b, c = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
    for i in range(3):
        Q[i, i] = a
        Q[i, i + 3] = Q[i + 3, i] = b
        Q[i + 3, i + 3] = c
    return Q


def snc_psd_from_models(t_tdb_s, r_mci_m, v_mci_mps, fa_truth, fa_onboard, mass_kg: float = 750.0) -> float:
    """White-noise-equivalent PSD (m^2/s^3 per axis) of the truth - onboard acceleration.

    Along equally spaced samples ``(t, r, v)`` (one arc), the difference ``da`` of the two
    force models is computed; per MCI axis its variance ``sigma^2`` (mean removed: the
    filter estimates the state, a constant error aliases into it) and its 1/e
    autocorrelation time ``tau`` give ``2 sigma^2 tau``; the result is the mean over the
    axes. Returns 0 when the models agree.
    """
    from lunarmc.core.forces import accel_mci
    from lunarmc.forces import make_work

    t = np.asarray(t_tdb_s, float)
    r = np.asarray(r_mci_m, float)
    v = np.asarray(v_mci_mps, float)
    if t.size < 4:
        raise ValueError("snc_psd_from_models: need at least 4 samples")
    dt = float(np.median(np.diff(t)))
    wt, wo = make_work(fa_truth), make_work(fa_onboard)
    d = np.empty((t.size, 3))
    for k in range(t.size):
        a1 = accel_mci(t[k], r[k, 0], r[k, 1], r[k, 2], v[k, 0], v[k, 1], v[k, 2], mass_kg, fa_truth, wt)
        a2 = accel_mci(t[k], r[k, 0], r[k, 1], r[k, 2], v[k, 0], v[k, 1], v[k, 2], mass_kg, fa_onboard, wo)
        d[k] = np.subtract(a1, a2)
    psd = []
    for ax in range(3):
        x = d[:, ax] - d[:, ax].mean()
        var = float(np.mean(x * x))
        if var == 0.0:
            psd.append(0.0)
            continue
        ac = np.correlate(x, x, "full")[x.size - 1:] / (var * x.size)
        below = np.nonzero(ac < 1.0 / math.e)[0]
        tau = dt * (float(below[0]) if below.size else float(x.size))
        psd.append(2.0 * var * tau)
    return float(np.mean(psd))


def execution_covariance(dv_mci_mps, rtn_rows, sigma_scale: float, sigma_bias_mps: float,
                         sigma_pointing_rad) -> np.ndarray:
    """Covariance (MCI, (m/s)^2) of the executed minus commanded delta-v.

    Model (linearised): ``dv_exec = Rot(theta) dv (1 + s) + b dv / |dv|`` with ``s`` the
    magnitude scale error, ``b`` the magnitude bias (m/s) and ``theta`` a small rotation
    vector with RTN components of 1-sigma ``sigma_pointing_rad``::

        Cov = (sigma_s^2 |dv|^2 + sigma_b^2) e e^T + [dv x] Sigma_theta [dv x]^T

    Parameters
    ----------
    dv_mci_mps : array_like (3,)
        Commanded delta-v, MCI.
    rtn_rows : array_like (3, 3)
        RTN unit vectors (rows) of the state the command refers to, MCI.
    sigma_scale, sigma_bias_mps : float
    sigma_pointing_rad : float or array_like (3,)
        Per RTN axis.
    """
    dv = np.asarray(dv_mci_mps, float)
    mag = float(np.linalg.norm(dv))
    if mag == 0.0:
        return np.zeros((3, 3))
    e = dv / mag
    rows = np.asarray(rtn_rows, float)
    sp = np.broadcast_to(np.asarray(sigma_pointing_rad, float), (3,))
    St = rows.T @ np.diag(sp ** 2) @ rows
    X = np.array([[0.0, -dv[2], dv[1]], [dv[2], 0.0, -dv[0]], [-dv[1], dv[0], 0.0]])
    return (sigma_scale ** 2 * mag ** 2 + sigma_bias_mps ** 2) * np.outer(e, e) + X @ St @ X.T


def nees(err, P) -> float:
    """Normalised estimation error squared ``e^T P^-1 e``."""
    e = np.asarray(err, float).reshape(-1)
    return float(e @ np.linalg.solve(np.asarray(P, float), e))


class _EKF(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction integrates the onboard model (see the module)."""

    def __init__(self, dim_x, fa, mass_kg, step_s):
        super().__init__(dim_x, 2)
        from lunarmc.forces import make_work

        self._fa = fa
        self._work = make_work(fa)
        self._mass = float(mass_kg)
        self._step = float(step_s)
        self.t = 0.0
        self._t_next = 0.0
        self._F = np.eye(dim_x)   # transition matrix buffer (filterpy only reads F)

    def predict_x(self, u=0):
        dt = self._t_next - self.t
        n = max(1, int(math.ceil(abs(dt) / self._step - 1e-9)))
        y0 = np.ascontiguousarray(self.x[:6, 0])
        y, phi = ci.rk4_propagate_stm(self.t, y0, dt / n, n, self._mass, self._fa, self._work)
        self.x[:6, 0] = y
        F = self._F
        F[:6, :6] = phi
        self.F = F


class OrbitDeterminationFilter:
    """Sequential ground orbit determination (filterpy ``ExtendedKalmanFilter`` inside).

    **Re-linearised first passes.** After the a priori and after each maneuver the state
    error is kilometres (insertion dispersion, execution error); the EKF then propagates
    its covariance along a trajectory that is kilometres off, and the STM error
    (relative ~1e-3) leaks the large uncertainty into the few directions the data later
    pin down to micrometres per second, where the filter becomes overconfident (NEES of
    hundreds after a 36 m/s burn, measured with truth = onboard model). So the filter
    keeps a checkpoint (epoch, mean, covariance) and the data since; after the first
    ``relinearize_updates`` updates it re-processes them about the improved trajectory:
    the current estimate is propagated back to the checkpoint (reference ``x_ref``),
    and a linear Kalman filter (:class:`filterpy.kalman.KalmanFilter`) runs the
    deviation ``x - x_ref`` from ``x_prior - x_ref`` with the STMs and measurement
    Jacobians of the reference (Gauss-Newton on the first pass with the a priori, in
    sequential form), ``relinearize_iterations`` times.

    Parameters
    ----------
    fa_onboard : ForceArrays
        Onboard (planning) force model for the prediction.
    t0_tdb_s : float
        Epoch of the a-priori state, TDB s.
    x0_mci : array_like (6,)
        A-priori state, MCI (m, m/s).
    P0 : array_like (6, 6)
        A-priori covariance of ``x0_mci``.
    n_stations : int
    sigma_range_m, sigma_range_rate_mps : float
        Measurement noise (1-sigma).
    sigma_bias_range_m, sigma_bias_range_rate_mps : float
        A-priori 1-sigma of the station biases (when estimated).
    settings : ODSettings
    mass_kg : float
        Mass for SRP/drag in the onboard model (usually off), kg.
    """

    def __init__(self, fa_onboard, t0_tdb_s: float, x0_mci, P0, n_stations: int, sigma_range_m: float,
                 sigma_range_rate_mps: float, sigma_bias_range_m: float = 0.0,
                 sigma_bias_range_rate_mps: float = 0.0, settings: ODSettings | None = None,
                 mass_kg: float = 750.0):
        self.settings = settings or ODSettings()
        self.n_sta = int(n_stations)
        self.with_bias = bool(self.settings.estimate_biases)
        n = 6 + (2 * self.n_sta if self.with_bias else 0)
        self.n = n
        kf = _EKF(n, fa_onboard, mass_kg, self.settings.step_s)
        x = np.zeros((n, 1))
        x[:6, 0] = np.asarray(x0_mci, float)
        P = np.zeros((n, n))
        P[:6, :6] = np.asarray(P0, float)
        if self.with_bias:
            S = self.n_sta
            P[6:6 + S, 6:6 + S] = np.eye(S) * max(sigma_bias_range_m, 1e-6) ** 2
            P[6 + S:, 6 + S:] = np.eye(S) * max(sigma_bias_range_rate_mps, 1e-9) ** 2
        kf.x = x
        kf.P = P
        kf.t = float(t0_tdb_s)
        self.kf = kf
        self._fa = fa_onboard
        self._mass = float(mass_kg)
        self._r_var = np.array([float(sigma_range_m) ** 2, float(sigma_range_rate_mps) ** 2])
        self._h = np.empty(2 * self.n_sta)
        self._H = np.empty((2 * self.n_sta, n))
        self.nis = []  # (t, NIS, dof)
        self.relinearizations = 0
        self._q_cache = {}   # (dt, q) -> process noise (filterpy only reads Q)
        self._r_cache = {}   # stations in view -> measurement noise
        self._checkpoint()

    # --------------------------------------------------------------- state
    @property
    def t(self) -> float:
        """Epoch of the current estimate, TDB s."""
        return float(self.kf.t)

    @property
    def x(self) -> np.ndarray:
        """Full estimate (n,)."""
        return self.kf.x[:, 0].copy()

    @property
    def x_mci(self) -> np.ndarray:
        """Estimated ``[r, v]`` (6,), MCI."""
        return self.kf.x[:6, 0].copy()

    @property
    def P(self) -> np.ndarray:
        """Full covariance (n, n)."""
        return self.kf.P.copy()

    @property
    def P_rv(self) -> np.ndarray:
        """Covariance of ``[r, v]`` (6, 6)."""
        return self.kf.P[:6, :6].copy()

    # ---------------------------------------------------------- operations
    def _checkpoint(self):
        if self.settings.relinearize_updates > 0 and self.settings.relinearize_iterations > 0:
            self._ck = {"t": self.t, "x": self.kf.x.copy(), "P": self.kf.P.copy(), "log": [], "n_upd": 0}
        else:
            self._ck = None

    def _intervals(self, t_start, t_end):
        span = t_end - t_start
        n = max(1, int(math.ceil(abs(span) / self.settings.max_predict_s - 1e-9)))
        return [t_end if k == n else t_start + span * k / n for k in range(1, n + 1)]

    def _Q(self, dt, q):
        key = (float(dt), float(q))
        Q = self._q_cache.get(key)
        if Q is None:
            Q = np.zeros((self.n, self.n))
            Q[:6, :6] = snc_q(dt, max(float(q), self.settings.process_noise_floor_m2ps3))
            if len(self._q_cache) > 256:
                self._q_cache.clear()
            self._q_cache[key] = Q
        return Q

    def predict(self, t_tdb_s: float, q_m2ps3: float) -> None:
        """Propagate estimate and covariance to ``t_tdb_s`` (steps of <= max_predict_s)."""
        kf = self.kf
        t_end = float(t_tdb_s)
        if t_end == kf.t:
            return
        for t_k in self._intervals(kf.t, t_end):
            kf.Q = self._Q(t_k - kf.t, q_m2ps3)
            kf._t_next = t_k
            kf.predict()
            kf.t = t_k
        if self._ck is not None:
            self._ck["log"].append(("p", t_end, float(q_m2ps3)))

    def _model(self, x, stations, st_pos, st_vel):
        m = stations.shape[0]
        h = self._h[:2 * m]
        H = self._H[:2 * m]
        xx = np.ascontiguousarray(x[:, 0])
        ct.epoch_model(xx, st_pos, st_vel, stations, self.n_sta, h, H)
        return h.reshape(-1, 1).copy(), H.copy()

    def update(self, z, stations, st_pos_mci_m, st_vel_mci_mps) -> float:
        """Update with the stacked ``[rho_0, rhodot_0, rho_1, ...]`` of ``stations``.

        Parameters
        ----------
        z : array_like (2 m,)
            Measurements (m, m/s) of the ``m`` stations, in the order of ``stations``.
        stations : array_like (m,) int
            Station indices.
        st_pos_mci_m, st_vel_mci_mps : array_like (S, 3)
            All station states at the epoch, MCI.

        Returns
        -------
        float
            The NIS of the update (``y^T S^-1 y``, ``2 m`` degrees of freedom).
        """
        stations = np.ascontiguousarray(np.asarray(stations, dtype=np.int64))
        sp = np.ascontiguousarray(st_pos_mci_m, dtype=float)
        sv = np.ascontiguousarray(st_vel_mci_mps, dtype=float)
        m = stations.shape[0]
        zz = np.asarray(z, float).reshape(-1, 1)
        R = self._r_cache.get(m)
        if R is None:
            R = self._r_cache[m] = np.diag(np.tile(self._r_var, m))
        cache = {}

        def HJ(x):
            h, H = self._model(x, stations, sp, sv)
            cache["h"] = h
            return H

        def Hx(x):
            return cache["h"]

        self.kf.update(zz, HJ, Hx, R=R, residual=np.subtract)
        y = self.kf.y.reshape(-1)
        v = float(y @ self.kf.SI @ y)
        self.nis.append((self.t, v, 2 * m))
        ck = self._ck
        if ck is not None:
            ck["log"].append(("u", zz, stations, sp, sv, R))
            ck["n_upd"] += 1
            if ck["n_upd"] >= self.settings.relinearize_updates:
                for _ in range(self.settings.relinearize_iterations):
                    self._relinearize(ck)
                self.relinearizations += 1
                self._ck = None
        return v

    def _relinearize(self, ck):
        """Re-process the data since the checkpoint about the current estimate (see class)."""
        from filterpy.kalman import KalmanFilter

        kf = self.kf
        work = kf._work
        step = self.settings.step_s
        # reference: the current estimate propagated back to the checkpoint
        dt = ck["t"] - kf.t
        nst = max(1, int(math.ceil(abs(dt) / step - 1e-9)))
        y_ref, _ = ci.rk4_propagate_stm(kf.t, np.ascontiguousarray(kf.x[:6, 0]), dt / nst, nst, self._mass,
                                        self._fa, work)
        x_ref = kf.x[:, 0].copy()
        x_ref[:6] = y_ref
        lkf = KalmanFilter(dim_x=self.n, dim_z=2)
        lkf.x = ck["x"] - x_ref.reshape(-1, 1)
        lkf.P = ck["P"].copy()
        t = ck["t"]
        F = np.eye(self.n)
        for item in ck["log"]:
            if item[0] == "p":
                _, t_end, q = item
                if t_end == t:
                    continue
                for t_k in self._intervals(t, t_end):
                    h = t_k - t
                    n = max(1, int(math.ceil(abs(h) / step - 1e-9)))
                    y_ref, phi = ci.rk4_propagate_stm(t, np.ascontiguousarray(x_ref[:6]), h / n, n, self._mass,
                                                      self._fa, work)
                    x_ref[:6] = y_ref
                    F[:6, :6] = phi
                    lkf.predict(F=F.copy(), Q=self._Q(h, q))
                    t = t_k
            else:
                _, zz, stations, sp, sv, R = item
                h_ref, H = self._model(x_ref.reshape(-1, 1), stations, sp, sv)
                lkf.update(zz - h_ref, R=R, H=H)
        kf.x = x_ref.reshape(-1, 1) + lkf.x
        kf.P = lkf.P.copy()

    def maneuver(self, dv_mci_mps, Q_exec) -> None:
        """Add a commanded impulse to the estimate and its execution covariance to P."""
        self.kf.x[3:6, 0] += np.asarray(dv_mci_mps, float)
        P = self.kf.P.copy()
        P[3:6, 3:6] += np.asarray(Q_exec, float)
        self.kf.P = P
        self._checkpoint()
