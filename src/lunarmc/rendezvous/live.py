"""Watch a rendezvous Monte Carlo run while it flies: the observer interface of
:func:`lunarmc.rendezvous.montecarlo.simulate_run` (``observer=``).

:func:`~lunarmc.rendezvous.montecarlo.simulate_run` tells an observer about the run as it is
simulated, in this order::

    begin(ctx)                                    # once, before anything is propagated
    segment(t_s, r_mci_m, v_mci_mps, nav)         # after every truth segment with samples
    replan(k, t_s, info)                          # after each converged re-plan (k = 1, 2, 3)
    maneuver(k, t_s, dv_exec_mci_mps, dv_cmd_mci_mps, x_pre_mci)   # after each burn (k = 0 .. 3)
    ...
    finish(result)                                # exactly once, on every return path

The run flown with an observer is the same run, bit for bit, as without one (the observer
only receives read-only arrays and copies). An exception raised by an observer method is
re-raised as :class:`ObserverError` (never turned into a ``numerical_failure`` of the run);
``finish`` is still called once, with a ``failed`` result whose reason starts with
``exception:``, before the exception propagates.

Times ``t_s`` are mission time: TDB seconds since the insertion epoch ``ctx.t0``. Maneuver
indices ``k`` are 0-based (0 = M1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["RendezvousObserver", "ObserverError", "RecordingObserver"]


class ObserverError(Exception):
    """An observer method raised; the original exception is ``__cause__``."""


class RendezvousObserver:
    """Receives a rendezvous run while it flies; every method is optional and does nothing."""

    def begin(self, ctx) -> None:
        """The run starts.

        Parameters
        ----------
        ctx : lunarmc.rendezvous.montecarlo.RendezvousContext
            Shared context (nominal plan, orbiter on the decimated grid ``ctx.orbiter_r`` at
            mission times ``arange(n) * ctx.tracking.sample_interval_s * ctx.series_every``).
        """

    def segment(self, t_s: np.ndarray, r_mci_m: np.ndarray, v_mci_mps: np.ndarray, nav: list) -> None:
        """New decimated truth samples of the ascender (read only).

        Parameters
        ----------
        t_s : ndarray (n,)
            Mission time of the samples, s (increasing; concatenated over the segments they
            are the series' ``t_s``).
        r_mci_m, v_mci_mps : ndarray (n, 3)
            True position (m) and velocity (m/s), MCI, exactly as stored for the series.
        nav : list of tuple
            Navigation records of the segment (filter runs; empty with perfect navigation):
            ``(t_s, err (6,), sigma (6,), P (6, 6))`` = mission time, estimate - truth
            ``[r (m), v (m/s)]`` in MCI, the filter's 1-sigma and position/velocity
            covariance (MCI), at sample epochs.
        """

    def maneuver(self, k: int, t_s: float, dv_exec_mci_mps: np.ndarray, dv_cmd_mci_mps: np.ndarray,
                 x_pre_mci: np.ndarray) -> None:
        """Maneuver ``k`` (0-based) was executed at mission time ``t_s`` (the impulse, or the
        delta-v centroid of the finite burn).

        Parameters
        ----------
        dv_exec_mci_mps, dv_cmd_mci_mps : ndarray (3,)
            Executed (with execution errors) and commanded delta-v, MCI, m/s.
        x_pre_mci : ndarray (6,)
            Truth state at ``t_s`` before the burn (finite burns: the thrust-free coast), MCI
            m, m/s.
        """

    def replan(self, k: int, t_s: float, info: dict) -> None:
        """Maneuvers ``k..3`` were re-planned from the navigated state at ``t_s`` (the data cutoff).

        ``info``: ``iterations`` (int), ``u_rad`` (4,), ``dv_rtn_mps`` (4, 3) RTN delta-v of
        the whole plan (earlier maneuvers as commanded), ``t_impulse_s`` (4,) predicted impulse
        mission times, ``residual`` (target residual, m).
        """

    def finish(self, result: dict) -> None:
        """The run ended; ``result`` is what :func:`simulate_run` returns (``status``,
        ``reason``, ``metrics``, ``series`` (DataFrame or None), ``events``)."""


class RecordingObserver(RendezvousObserver):
    """Keeps every call (``calls``: list of ``(method, args)``) with copied arguments; for
    tests and debugging. ``samples()`` concatenates the segment samples."""

    def __init__(self):
        self.calls: list[tuple[str, tuple]] = []

    def begin(self, ctx) -> None:
        self.calls.append(("begin", (ctx,)))

    def segment(self, t_s, r_mci_m, v_mci_mps, nav) -> None:
        self.calls.append(("segment", (np.array(t_s), np.array(r_mci_m), np.array(v_mci_mps), list(nav))))

    def maneuver(self, k, t_s, dv_exec_mci_mps, dv_cmd_mci_mps, x_pre_mci) -> None:
        self.calls.append(("maneuver", (k, t_s, np.array(dv_exec_mci_mps), np.array(dv_cmd_mci_mps),
                                        np.array(x_pre_mci))))

    def replan(self, k, t_s, info) -> None:
        self.calls.append(("replan", (k, t_s, dict(info))))

    def finish(self, result) -> None:
        self.calls.append(("finish", (result,)))

    def of(self, method: str) -> list[tuple]:
        """The argument tuples of the calls of ``method``."""
        return [a for m, a in self.calls if m == method]

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t_s, r_mci_m, v_mci_mps)`` of all segments, concatenated."""
        seg = self.of("segment")
        if not seg:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        return tuple(np.concatenate([s[i] for s in seg]) for i in range(3))


class _Guarded:
    """Calls the observer; its exceptions become :class:`ObserverError` (so the run's own
    ``except (ValueError, RuntimeError, ...)`` cannot mistake them for a numerical failure)."""

    __slots__ = ("_obs",)

    def __init__(self, observer):
        self._obs = observer

    def _call(self, name, *args):
        fn = getattr(self._obs, name, None)
        if fn is None:
            return
        try:
            fn(*args)
        except Exception as exc:
            raise ObserverError(f"rendezvous observer {type(self._obs).__name__}.{name} raised "
                                f"{type(exc).__name__}: {exc}") from exc

    def begin(self, ctx):
        self._call("begin", ctx)

    def segment(self, t_s, r, v, nav):
        self._call("segment", t_s, r, v, nav)

    def maneuver(self, k, t_s, dv_exec, dv_cmd, x_pre):
        self._call("maneuver", k, t_s, dv_exec, dv_cmd, x_pre)

    def replan(self, k, t_s, info):
        self._call("replan", k, t_s, info)

    def finish(self, result):
        self._call("finish", result)


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v
