"""Figures of a nominal descent (matplotlib, Agg backend): trajectory and sites on the DEMs."""

from __future__ import annotations

import numpy as np

from lunarmc.io import save_figure


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory(cols: dict, setup, path) -> None:
    """Height vs ground distance to the site, speed and thrust vs time, per phase colour."""
    plt = _plt()
    t = cols["t_s"]
    ph = cols["phase"]
    ground = np.hypot(cols["east_m"], cols["north_m"]) / 1e3
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    from lunarmc.descent.phases import PHASE_NAMES

    for i, name in enumerate(PHASE_NAMES):
        m = ph == i
        if not np.any(m):
            continue
        ax[0, 0].plot(ground[m], cols["height_m"][m] / 1e3, label=name)
        ax[0, 1].plot(t[m], cols["height_m"][m], label=name)
        ax[1, 0].plot(t[m], cols["speed_mps"][m], label=name)
        ax[1, 1].plot(t[m], cols["thrust_n"][m], label=name)
    ax[0, 0].set(xlabel="ground distance to the site (km)", ylabel="height (km)",
                 title="trajectory")
    ax[0, 0].invert_xaxis()
    ax[0, 1].set(xlabel="time since ignition (s)", ylabel="height (m)", yscale="symlog")
    ax[1, 0].set(xlabel="time since ignition (s)", ylabel="surface speed (m/s)", yscale="symlog")
    ax[1, 1].set(xlabel="time since ignition (s)", ylabel="thrust (N)")
    ax[1, 1].axhline(setup.vehicle.thrust_min_n, color="k", lw=0.5, ls="--")
    ax[1, 1].axhline(setup.vehicle.thrust_max_n, color="k", lw=0.5, ls="--")
    ax[0, 0].legend(fontsize=8)
    for a in ax.ravel():
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_sites(setup, result, cols, path) -> None:
    """Coarse and fine DEMs with the hazard-free candidates, chosen sites and track."""
    from lunarmc.core import descent as kd

    plt = _plt()
    terr = setup.terrain
    # the fine DEM of the coarse site the run selected (its own, else candidate 0's)
    k = int(result.gs[kd.GS_COARSE_I])
    fine, fine_sel = (terr.run_fine(k) if hasattr(terr, "run_fine") else (terr.fine, terr.fine_selection))
    if getattr(fine_sel, "maps", None) is None and hasattr(terr, "fine_selection_maps"):
        fine_sel = terr.fine_selection_maps(k) or fine_sel
    fig, ax = plt.subplots(1, 2, figsize=(13, 6))
    for a, dem, sel, key in ((ax[0], terr.coarse, terr.coarse_selection, kd.GS_COARSE),
                             (ax[1], fine, fine_sel, kd.GS_FINE)):
        b = dem.bounds
        im = a.imshow(dem.heights, extent=(b[0], b[2], b[1], b[3]), cmap="gray", origin="upper")
        fig.colorbar(im, ax=a, label="height vs 1737.4 km sphere (m)", shrink=0.8)
        safe = sel.maps.safe
        a.imshow(np.where(safe, np.nan, 1.0), extent=(b[0], b[2], b[1], b[3]), cmap="autumn",
                 alpha=0.25, origin="upper")
        xs = [c.x_m for c in sel.candidates]
        ys = [c.y_m for c in sel.candidates]
        a.scatter(xs, ys, s=20, facecolors="none", edgecolors="c", label="candidates")
        sx, sy = setup.site.pa_to_map(result.gs[key:key + 3])
        a.scatter([sx], [sy], marker="*", s=200, c="lime", label="chosen site")
        m = (cols["east_m"] >= b[0]) & (cols["east_m"] <= b[2]) & \
            (cols["north_m"] >= b[1]) & (cols["north_m"] <= b[3])
        a.plot(cols["east_m"][m], cols["north_m"][m], "y-", lw=1, label="ground track")
        td = result.ev[kd.PH_FREEFALL]
        if td[kd.E_DONE] == 1.0:
            tx, ty = setup.site.pa_to_map(td[kd.E_R:kd.E_R + 3])
            a.scatter([tx], [ty], marker="x", s=80, c="r", label="touchdown")
        a.set(xlabel="map x east (m)", ylabel="map y north (m)", xlim=(b[0], b[2]), ylim=(b[1], b[3]))
        a.legend(fontsize=8, loc="lower right")
    ax[0].set_title("2.4 km view: hazards (red), candidates, coarse site")
    ax[1].set_title(f"100 m view of coarse site {k}: fine site and touchdown" if k > 0
                    else "100 m view: fine site and touchdown")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
