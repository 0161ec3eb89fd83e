"""The fused filter-loop cycle (:func:`lunarmc.core.navigation.filter_cycle`) against the
separate kernel calls it replaces in :func:`lunarmc.navigation.descent.simulate_filtered`.

Reference: the loop as it was, one kernel per operation plus the Python accelerometer model
(:func:`lunarmc.navigation.sensors.accelerometer_increments`). Both must give the same
numbers bit for bit (same operations in the same order), checked over the first 120
guidance cycles of a dispersed filter-like run (estimate = truth + an offset, noise on).
"""

from __future__ import annotations

import numpy as np

from lunarmc.core import descent as kd
from lunarmc.core import navigation as kn
from lunarmc.navigation.sensors import SensorErrors, accelerometer_increments


def test_filter_cycle_equals_the_separate_kernels(def_setup):
    from lunarmc.descent.guidance import new_guidance_state
    from lunarmc.navigation.descent import _context

    s = def_setup
    ctx = _context(s)
    gp, tp = s.gp, s.tp
    fa, work = s.truth.force_arrays, s.work
    err = SensorErrors(accel_bias_mps2=np.array([3e-4, -2e-4, 1e-4]), accel_scale=2e-4)
    q = 1e-9
    acc = np.array([err.accel_scale, *err.accel_bias_mps2, q])
    rng = np.random.default_rng(5)
    W = rng.standard_normal((200, 16))
    qp = np.zeros(kn.N_QP)
    qp[kn.Q_ACC] = 1e-8
    qp[kn.Q_BA] = 1e-12
    qp[kn.Q_HT_LEN] = 1.0
    qp[kn.Q_W:kn.Q_W + 3] = gp[kd.G_W:kd.G_W + 3]

    def fresh():
        gs = new_guidance_state(s.start.braking_params, s.start.braking_tgo_s, s.x0, s.t0_tdb_s)
        est = s.x0.copy()
        kd.phase_begin(kd.PH_BRAKING, s.t0_tdb_s, est, gp, gs, s.cand_c, s.cand_f)
        xf = np.zeros(kn.N_X)
        xf[:6] = s.x0[:6] + np.array([30.0, -20.0, 10.0, 0.02, -0.01, 0.03])
        return {"gs": gs, "xf": xf, "y": s.x0.copy(), "rec": np.zeros((200, kd.N_REC)), "t": s.t0_tdb_s,
                "scratch": np.zeros(kd.N_SCRATCH), "cmd": np.empty(4), "applied": np.zeros(6)}

    a, b = fresh(), fresh()
    est_b, off_b, yn_b = np.empty(7), np.zeros(7), np.empty(7)
    est_a, off_a, yn_a = np.empty(7), np.zeros(7), np.empty(7)
    dv_a, dr_a, dv_b, dr_b = (np.empty(3) for _ in range(4))
    xn_a, xn_b = np.zeros(kn.N_X), np.zeros(kn.N_X)
    phi_a, phi_b, Q_a, Q_b = (np.empty((kn.N_X, kn.N_X)) for _ in range(4))
    iout = np.zeros(kn.N_CYC, dtype=np.int64)
    tel = 0.0
    for k in range(120):
        w = W[k]
        noise = 0.3 * W[k, 15]
        # fused
        dt, mdot, dtt, m0 = kn.filter_cycle(kd.PH_BRAKING, a["t"], a["xf"], a["y"], est_a, gp, a["gs"], a["cmd"],
                                            a["scratch"], tp, noise, a["applied"], a["rec"], k, True, tel, off_a,
                                            fa, work, yn_a, acc, w, dv_a, dr_a, ctx.fa_on, ctx.work_on, qp, xn_a,
                                            phi_a, Q_a, True, iout)
        # separate calls (the loop before)
        est_b[:6] = b["xf"][:6]
        est_b[6] = b["y"][6]
        dt_b, kind, gst = kd.guidance_step(kd.PH_BRAKING, b["t"], est_b, gp, b["gs"], b["cmd"], b["scratch"])
        m0_b = b["y"][6]
        mdot_b = kd.engine_apply(b["cmd"], dt_b, gp, tp, b["gs"], noise, b["applied"])
        kd._record(b["rec"], k, b["t"], tel, b["y"], b["applied"], kd.PH_BRAKING, mdot_b)
        off_b[:6] = est_b[:6] - b["y"][:6]
        dtt_b, hit = kd.advance(kd.PH_BRAKING, kind, b["t"], b["y"], dt_b, b["applied"], mdot_b, off_b, fa, work, gp,
                                b["gs"], yn_b)
        accelerometer_increments(b["applied"], mdot_b, m0_b, dtt_b, err, q, w, dv_b, dr_b)
        kn.nav_predict(b["t"], dtt_b, b["xf"], dv_b, dr_b, m0_b, ctx.fa_on, ctx.work_on, qp, xn_b, phi_b, Q_b)
        b["y"][:] = yn_b
        assert (dt, mdot, dtt, m0) == (dt_b, mdot_b, dtt_b, m0_b)
        assert iout[kn.C_KIND] == kind and iout[kn.C_GST] == gst and bool(iout[kn.C_HIT]) == hit
        for u, v in ((a["y"], b["y"]), (dv_a, dv_b), (dr_a, dr_b), (xn_a, xn_b), (phi_a, phi_b), (Q_a, Q_b),
                     (a["gs"], b["gs"]), (a["rec"], b["rec"]), (est_a, est_b), (a["applied"], b["applied"])):
            assert np.array_equal(u, v)
        tel += dtt
        a["t"] = b["t"] = s.t0_tdb_s + tel
        a["xf"][:] = xn_a      # the filter's predict takes x_next
        b["xf"][:] = xn_b
        if hit:
            break
    assert k > 100
