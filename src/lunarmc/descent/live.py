"""Fly a descent step by step from Python, telling an observer about every trajectory row as
it is written, so that a viewer can watch the run as it flies (``lunarmc record --connect``).

:func:`fly_stepwise` drives the very kernels the one-call :func:`lunarmc.core.descent.run_descent`
is made of (:func:`~lunarmc.core.descent.descent_begin`, :func:`~lunarmc.core.descent.descent_step`,
:func:`~lunarmc.core.descent.descent_end`), so a run flown with an observer is the same run,
bit for bit, as the one in a Monte Carlo table; only the Python call per guidance cycle
(~10 us) and whatever the observer does are added.

Observers subclass :class:`DescentObserver` (all methods optional):

* ``rows(rows, gs)`` - new trajectory rows (``float64[k, N_REC]``, copies, ``R_*`` columns of
  :mod:`lunarmc.core.descent`) and the current guidance state (selected sites; read only);
* ``phase_end(phase, ev_row, tel_s)`` - a phase has ended (``E_*`` summary row);
* ``navigation(row)`` - a navigation-filter row (filter runs, dict with the columns of the
  navigation table of :func:`lunarmc.navigation.descent.simulate_filtered`).
"""

from __future__ import annotations

import numpy as np

from lunarmc.core import descent as kd


class DescentObserver:
    """Receives a descent while it flies; the default methods do nothing."""

    def rows(self, rows: np.ndarray, gs: np.ndarray) -> None:
        """New trajectory rows (``R_*`` columns) and the current guidance state."""

    def phase_end(self, phase: int, ev_row: np.ndarray, tel_s: float) -> None:
        """Phase ``phase`` ended at ``tel_s`` s after ignition (``E_*`` summary row)."""

    def navigation(self, row: dict) -> None:
        """One row of the navigation-filter table (filter runs only)."""


def fly_stepwise(t0, x0, fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec, rec_every, ev, info,
                 observer: DescentObserver, gravity_table=None) -> None:
    """:func:`lunarmc.core.descent.run_descent`, cycle by cycle, with ``observer`` told of every
    trajectory row and phase end as they happen (same arguments, same results; ``gravity_table``
    is run_descent's ``gt``)."""
    ls, y, yn, est, off, cmd, applied, scratch = kd.descent_buffers()
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    kd.descent_begin(float(t0), x0, gp, gs, cand_c, cand_f, nav_err, ev, ls, y, est)
    n_rec = rec.shape[0]
    sent = 0
    done = False
    while not done:
        phase = int(ls[kd.LS_PHASE])
        if gravity_table is None:
            done = kd.descent_step(fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec, int(rec_every), ev,
                                   ls, y, yn, est, off, cmd, applied, scratch)
        else:
            done = kd.descent_step(fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec, int(rec_every), ev,
                                   ls, y, yn, est, off, cmd, applied, scratch, gravity_table)
        k = min(int(ls[kd.LS_KROW]), n_rec)
        if k > sent:
            observer.rows(rec[sent:k].copy(), gs)
            sent = k
        if ev[phase, kd.E_DONE] == 1.0 and (int(ls[kd.LS_PHASE]) != phase or phase == kd.PH_FREEFALL):
            observer.phase_end(phase, ev[phase].copy(), float(ev[phase, kd.E_T1] - t0))
    kd.descent_end(rec, info, ls, y, applied)
    k = int(info[kd.I_NROWS])
    if k > sent:
        observer.rows(rec[sent:k].copy(), gs)
