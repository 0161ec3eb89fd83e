"""Public propagation API over the numba integrators of :mod:`lunarmc.core.integrators`.

States are MCI (Moon-centred, ICRF axes): position ``r_mci_m`` (m) and velocity
``v_mci_mps`` (m/s); times are TDB seconds past J2000. The force model is a packed
:data:`~lunarmc.core.forces.ForceArrays` from :func:`lunarmc.forces.pack_force_model`.

Methods: ``'rk4'`` (fixed step ``dt_s``) and ``'dop853'`` (adaptive, Hairer's
Dormand-Prince 8(5,3) with 7th-order dense output, tolerances ``rtol``/``atol`` on
each component in m and m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lunarmc.core import integrators as ci
from lunarmc.core.forces import ForceArrays
from lunarmc.errors import InputError
from lunarmc.forces import ephemeris_span, make_work

__all__ = [
    "Trajectory",
    "EventResult",
    "IntegrationError",
    "propagate",
    "propagate_stm",
    "propagate_batch",
    "propagate_to_event",
]

_STATUS = {ci.ST_OK: "ok", ci.ST_EVENT: "event", ci.ST_MAX_STEPS: "max_steps",
           ci.ST_STEP_TOO_SMALL: "step_too_small"}


class IntegrationError(RuntimeError):
    """The adaptive integrator failed (too many steps, or the step became too small)."""


@dataclass(frozen=True)
class Trajectory:
    """Sampled trajectory.

    Attributes
    ----------
    t_tdb_s : ndarray (n,)
        Sample times, TDB s past J2000.
    r_mci_m, v_mci_mps : ndarray (n, 3)
        Position (m) and velocity (m/s), MCI.
    method : str
        ``'rk4'`` or ``'dop853'``.
    n_steps : int
        Integration steps taken (accepted steps for DOP853).
    status : str
        ``'ok'`` (or ``'event'`` for :func:`propagate_to_event`).
    """

    t_tdb_s: np.ndarray
    r_mci_m: np.ndarray
    v_mci_mps: np.ndarray
    method: str
    n_steps: int
    status: str = "ok"

    @property
    def state(self) -> np.ndarray:
        """(n, 6) array of ``[r, v]``."""
        return np.hstack([self.r_mci_m, self.v_mci_mps])


@dataclass(frozen=True)
class EventResult:
    """Outcome of :func:`propagate_to_event`.

    Attributes
    ----------
    found : bool
        True when the event occurred before the maximum duration.
    t_tdb_s : float
        Event time (or the final time when not found), TDB s.
    r_mci_m, v_mci_mps : ndarray (3,)
        State at that time, MCI.
    n_steps : int
        Accepted DOP853 steps.
    """

    found: bool
    t_tdb_s: float
    r_mci_m: np.ndarray
    v_mci_mps: np.ndarray
    n_steps: int


def _vec3(x, name):
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name}: expected 3 finite numbers, got {np.asarray(x).tolist()!r}")
    return a


def _check_fa(fa):
    if not isinstance(fa, ForceArrays):
        raise InputError(f"force_arrays: expected ForceArrays from pack_force_model, got {type(fa).__name__}")


def _check_span(fa, t0, t1):
    span = ephemeris_span(fa)
    if span is None:
        return
    lo, hi = min(t0, t1), max(t0, t1)
    if lo < span[0] or hi > span[1]:
        raise InputError(f"propagation span {lo:.3f} .. {hi:.3f} TDB s lies outside the ephemeris "
                         f"table coverage {span[0]:.3f} .. {span[1]:.3f}; build the table over "
                         "the whole study span")


def _positive(x, name):
    x = float(x)
    if not (np.isfinite(x) and x > 0):
        raise InputError(f"{name} = {x!r}: expected a finite value > 0")
    return x


def _duration(x, name):
    """``float(x)``, which must be finite and non-zero (a propagation time, s)."""
    dur = float(x)
    if not np.isfinite(dur) or dur == 0.0:
        raise InputError(f"{name} = {x!r}: expected a finite non-zero value")
    return dur


def _start(t0_tdb_s, r0_mci_m, v0_mci_mps, duration_s, duration_name, force_arrays):
    """Check the force arrays, ``r0``/``v0`` (3 finite numbers each) and the duration
    (finite, non-zero), in this order; returns ``(t0, dur, r0, v0)`` as floats/arrays."""
    _check_fa(force_arrays)
    r0 = _vec3(r0_mci_m, "r0_mci_m")
    v0 = _vec3(v0_mci_mps, "v0_mci_mps")
    return float(t0_tdb_s), _duration(duration_s, duration_name), r0, v0


def _initial_value(t0_tdb_s, r0_mci_m, v0_mci_mps, duration_s, force_arrays, mass_kg):
    """Checked inputs shared by :func:`propagate` and :func:`propagate_stm`.

    Checks, in this order, the force arrays, ``r0_mci_m``, ``v0_mci_mps``,
    ``duration_s`` (:func:`_start`), ``mass_kg`` (> 0) and the ephemeris coverage of
    ``[t0, t0 + duration]``, raising :class:`InputError` naming the field.

    Returns
    -------
    (t0, dur, mass, y0, work) : float, float, float, ndarray (6,), ndarray
        Start time (TDB s), duration (s), mass (kg), initial ``[r, v]`` (MCI, m and m/s)
        and the SH scratch buffer for the kernels.
    """
    t0, dur, r0, v0 = _start(t0_tdb_s, r0_mci_m, v0_mci_mps, duration_s, "duration_s",
                             force_arrays)
    mass = _positive(mass_kg, "mass_kg")
    _check_span(force_arrays, t0, t0 + dur)
    return t0, dur, mass, np.concatenate([r0, v0]), make_work(force_arrays)


def _rk4_grid(duration_s, dt_s, n_out):
    n_steps = max(1, int(math.ceil(abs(duration_s) / dt_s - 1e-9)))
    if n_out is None:
        every = 1
    else:
        if int(n_out) < 2:
            raise InputError(f"n_out = {n_out!r}: expected >= 2")
        seg = int(n_out) - 1
        every = max(1, int(math.ceil(n_steps / seg)))
        n_steps = every * seg
    h = duration_s / n_steps
    return n_steps, h, every


def propagate(t0_tdb_s: float, r0_mci_m, v0_mci_mps, duration_s: float, force_arrays: ForceArrays,
              method: str = "rk4", dt_s: float = 10.0, rtol: float = 1e-11, atol: float = 1e-4,
              n_out: int | None = None, mass_kg: float = 1000.0, h_max_s: float = 0.0,
              max_steps: int = 10_000_000) -> Trajectory:
    """Propagate one state with the packed force model.

    Parameters
    ----------
    t0_tdb_s : float
        Initial time, TDB s past J2000.
    r0_mci_m, v0_mci_mps : array_like (3,)
        Initial position (m) and velocity (m/s), MCI.
    duration_s : float
        Propagation time, s (negative: backwards).
    force_arrays : ForceArrays
        Packed model.
    method : {'rk4', 'dop853'}
    dt_s : float
        RK4 step (upper bound: the step is shortened so that a whole number of steps,
        and of output intervals, fits ``duration_s``).
    rtol, atol : float
        DOP853 tolerances (atol in m and m/s).
    n_out : int, optional
        Number of equally spaced samples including both ends. Default: every RK4 step;
        the two end points for DOP853.
    mass_kg : float
        Spacecraft mass (SRP and drag), kg.
    h_max_s : float
        DOP853 maximum step, s (0: unbounded).
    max_steps : int
        DOP853 step limit.

    Returns
    -------
    Trajectory

    Raises
    ------
    InputError
        Bad inputs, or a span outside the ephemeris table.
    IntegrationError
        DOP853 failure (status ``max_steps`` or ``step_too_small``).
    """
    t0, dur, mass, y0, work = _initial_value(t0_tdb_s, r0_mci_m, v0_mci_mps, duration_s,
                                             force_arrays, mass_kg)
    if method == "rk4":
        n_steps, h, every = _rk4_grid(dur, _positive(dt_s, "dt_s"), n_out)
        out = np.empty((n_steps // every + 1, 7))
        ci.rk4_propagate(t0, y0, h, n_steps, mass, force_arrays, work, out, every)
        return Trajectory(out[:, 0].copy(), out[:, 1:4].copy(), out[:, 4:7].copy(), "rk4", n_steps)
    if method == "dop853":
        n = 2 if n_out is None else int(n_out)
        if n < 2:
            raise InputError(f"n_out = {n_out!r}: expected >= 2")
        t_out = t0 + np.linspace(0.0, dur, n)
        t_out[-1] = t0 + dur
        out = np.empty((n, 7))
        t, _, n_steps, status = ci.dop853_propagate(
            t0, y0, t0 + dur, _positive(rtol, "rtol"), _positive(atol, "atol"), 0.0,
            int(max_steps), mass, force_arrays, work, t_out, out, float(h_max_s))
        if status < 0:
            raise IntegrationError(f"dop853 failed at t = {t:.6f} TDB s after {n_steps} steps: "
                                   f"{_STATUS[status]}")
        return Trajectory(out[:, 0].copy(), out[:, 1:4].copy(), out[:, 4:7].copy(), "dop853",
                          int(n_steps))
    raise InputError(f"method = {method!r}: expected 'rk4' or 'dop853'")


def propagate_stm(t0_tdb_s: float, r0_mci_m, v0_mci_mps, duration_s: float,
                  force_arrays: ForceArrays, method: str = "rk4", dt_s: float = 10.0,
                  rtol: float = 1e-11, atol: float = 1e-4, mass_kg: float = 1000.0,
                  max_steps: int = 10_000_000):
    """Propagate a state and its 6x6 state transition matrix (variational equations).

    Parameters as :func:`propagate`. The STM uses the gradient of the lunar gravity
    (SH and mascons), third bodies and tide (see
    :func:`lunarmc.core.forces.accel_mci_grad` for the neglected partials).

    Returns
    -------
    (state, Phi) : ndarray (6,), ndarray (6, 6)
        Final ``[r (m), v (m/s)]`` in MCI and ``Phi = d state(t) / d state(t0)``.
    """
    t0, dur, mass, y0, work = _initial_value(t0_tdb_s, r0_mci_m, v0_mci_mps, duration_s,
                                             force_arrays, mass_kg)
    if method == "rk4":
        n_steps, h, _ = _rk4_grid(dur, _positive(dt_s, "dt_s"), None)
        return ci.rk4_propagate_stm(t0, y0, h, n_steps, mass, force_arrays, work)
    if method == "dop853":
        t, y, phi, n_steps, status = ci.dop853_propagate_stm(
            t0, y0, t0 + dur, _positive(rtol, "rtol"), _positive(atol, "atol"), 0.0,
            int(max_steps), mass, force_arrays, work, 0.0)
        if status < 0:
            raise IntegrationError(f"dop853 (STM) failed at t = {t:.6f} TDB s after {n_steps} "
                                   f"steps: {_STATUS[status]}")
        return y, phi
    raise InputError(f"method = {method!r}: expected 'rk4' or 'dop853'")


def propagate_batch(t0_tdb_s: float, states0_mci, duration_s: float, force_arrays: ForceArrays,
                    dt_s: float = 10.0, masses_kg=1000.0) -> np.ndarray:
    """RK4-propagate many states in parallel (numba threads) to the same final time.

    Parameters
    ----------
    t0_tdb_s : float
        Common initial time, TDB s.
    states0_mci : array_like (N, 6)
        Initial ``[r (m), v (m/s)]`` rows, MCI.
    duration_s, dt_s : float
        Duration and step bound, s (as :func:`propagate`).
    force_arrays : ForceArrays
    masses_kg : float or array_like (N,)

    Returns
    -------
    ndarray (N, 6)
        Final states; each row equals the serial :func:`propagate` (rk4) result bit
        for bit.
    """
    _check_fa(force_arrays)
    Y0 = np.ascontiguousarray(np.asarray(states0_mci, dtype=np.float64))
    if Y0.ndim != 2 or Y0.shape[1] != 6 or not np.all(np.isfinite(Y0)):
        raise InputError(f"states0_mci: expected a finite (N, 6) array, got shape {Y0.shape}")
    masses = np.ascontiguousarray(np.broadcast_to(np.asarray(masses_kg, dtype=np.float64),
                                                  (Y0.shape[0],)))
    if not np.all(np.isfinite(masses) & (masses > 0)):
        raise InputError("masses_kg: expected finite values > 0")
    t0 = float(t0_tdb_s)
    dur = _duration(duration_s, "duration_s")
    _check_span(force_arrays, t0, t0 + dur)
    n_steps, h, _ = _rk4_grid(dur, _positive(dt_s, "dt_s"), None)
    out = np.empty_like(Y0)
    ci.rk4_propagate_batch(t0, Y0, h, n_steps, masses, force_arrays, out)
    return out


def propagate_to_event(t0_tdb_s: float, r0_mci_m, v0_mci_mps, max_duration_s: float,
                       force_arrays: ForceArrays, event: str, value: float,
                       direction: int = 0, frame_matrix=None, r_sphere_m: float | None = None,
                       rtol: float = 1e-11, atol: float = 1e-4, mass_kg: float = 1000.0,
                       h_max_s: float = 0.0, max_steps: int = 10_000_000) -> EventResult:
    """Propagate with DOP853 until the first occurrence of an event.

    Parameters
    ----------
    t0_tdb_s, r0_mci_m, v0_mci_mps, force_arrays :
        As :func:`propagate`.
    max_duration_s : float
        Give up after this time, s (result ``found=False``).
    event : {'altitude', 'radius', 'arglat', 'time'}
        ``'altitude'``: height above the sphere ``r_sphere_m`` (default: the model's
        reference sphere) crosses ``value`` (m); ``'radius'``: ``|r|`` crosses ``value``
        (m); ``'arglat'``: the argument of latitude reaches ``value`` (rad, in the frame
        ``frame_matrix @ r_mci``, default MCI); ``'time'``: ``t = value`` (TDB s).
    direction : int
        For altitude/radius: +1 rising, -1 falling, 0 either.
    frame_matrix : array_like (3, 3), optional
        Rotation MCI -> frame for ``'arglat'`` (e.g. :data:`lunarmc.core.frames.MCI_TO_MCE`).

    Returns
    -------
    EventResult
        The event time is located on the dense output (Brent, 1e-9 s in the step
        fraction; the float spacing of ``t`` limits it to ~1e-7 s at 2013 epochs).
    """
    from lunarmc.core.forces import P_R_SPHERE

    t0, dur, r0, v0 = _start(t0_tdb_s, r0_mci_m, v0_mci_mps, max_duration_s, "max_duration_s",
                             force_arrays)
    if direction not in (-1, 0, 1):
        raise InputError(f"direction = {direction!r}: expected -1, 0 or 1")
    value = float(value)
    if event in ("altitude", "radius"):
        radius = value
        if event == "altitude":
            radius += float(force_arrays.params[P_R_SPHERE] if r_sphere_m is None else r_sphere_m)
        kind = ci.EV_RADIUS
        ev = np.array([radius, float(direction)])
    elif event == "arglat":
        kind = ci.EV_ARGLAT
        if frame_matrix is None:
            ev = np.array([value, 1.0])
        else:
            M = np.asarray(frame_matrix, dtype=np.float64).reshape(-1)
            if M.shape != (9,):
                raise InputError("frame_matrix: expected a 3x3 matrix (or a 9-tuple, row-major)")
            ev = np.concatenate([[value, 1.0], M])
    elif event == "time":
        kind = ci.EV_TIME
        ev = np.array([value])
    else:
        raise InputError(f"event = {event!r}: expected 'altitude', 'radius', 'arglat' or 'time'")
    mass = _positive(mass_kg, "mass_kg")
    _check_span(force_arrays, t0, t0 + dur)
    y0 = np.concatenate([r0, v0])
    t, y, n_steps, status = ci.dop853_propagate_events(
        t0, y0, t0 + dur, _positive(rtol, "rtol"), _positive(atol, "atol"), 0.0, int(max_steps),
        mass, force_arrays, make_work(force_arrays), np.empty(0), np.empty((0, 7)),
        float(h_max_s), kind, ev)
    if status < 0:
        raise IntegrationError(f"dop853 failed at t = {t:.6f} TDB s after {n_steps} steps: "
                               f"{_STATUS[status]}")
    return EventResult(status == ci.ST_EVENT, float(t), y[:3].copy(), y[3:].copy(), int(n_steps))
