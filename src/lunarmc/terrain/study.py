"""``lunarmc terrain``: the study's two DEMs, their hazard maps and selected sites, as files.

Writing the terrain once lets every later job (nominal descent, Monte Carlo chunks,
recordings, report) read the same DEMs by path (``terrain.coarse_dem`` /
``terrain.fine_dem``), instead of each regenerating it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping


def run_terrain(cfg: Mapping, out_dir: Path) -> dict:
    """Write ``dem_2400m.tif``, ``dem_100m.tif``, ``hazard_2400m.tif``, ``hazard_100m.tif`` and, last,
    ``sites.json`` (standard JSON: a clearance with no hazard in sight is ``null``).

    ``dem_100m.tif`` / ``hazard_100m.tif`` are the fine DEM of coarse candidate 0. The fine
    DEMs of the other coarse candidates (``terrain.fine_per_coarse_site``) are not written:
    every job that reads these files generates them in memory from ``dem_2400m.tif``
    (:func:`lunarmc.descent.simulate.fine_dem_for_candidate`, deterministic), so they are
    not built here either.
    """
    from lunarmc.descent.simulate import terrain_for_descent
    from lunarmc.io import begin_outputs, write_json
    from lunarmc.terrain import write_hazard_geotiff
    from lunarmc.terrain.dem import write_dem_geotiff

    site = cfg["descent"]["site"]
    t = terrain_for_descent(cfg, float(site["lat_deg"]), float(site["lon_deg"]),
                            fine_per_coarse_site=1)
    t.description["fine_per_coarse_site"] = {
        "written": "coarse candidate 0 only (dem_100m.tif)",
        "configured": (cfg.get("terrain") or {}).get("fine_per_coarse_site"),
        "others": "generated in memory from dem_2400m.tif by each job that reads it "
                  "(lunarmc.descent.simulate.fine_dem_for_candidate, seed [terrain seed, k])"}
    files = ["dem_2400m.tif", "dem_100m.tif", "hazard_2400m.tif", "hazard_100m.tif"]
    out = begin_outputs(out_dir, files, marker="sites.json")
    write_dem_geotiff(out / "dem_2400m.tif", t.coarse)
    write_dem_geotiff(out / "dem_100m.tif", t.fine)
    write_hazard_geotiff(out / "hazard_2400m.tif", t.coarse, t.coarse_selection)
    write_hazard_geotiff(out / "hazard_100m.tif", t.fine, t.fine_selection)

    def cands(sel, n=10):
        rows = []
        for c in sel.candidates[:n]:
            d = {k: v for k, v in vars(c).items() if isinstance(v, (int, float, str, bool))} if hasattr(c, "__dict__") else {}
            if not d and hasattr(c, "_asdict"):
                d = dict(c._asdict())
            rows.append({k: (float(v) if isinstance(v, float) else v) for k, v in d.items()})
        return rows

    doc = {"description": t.description, "coarse_candidates": cands(t.coarse_selection),
           "fine_candidates": cands(t.fine_selection)}
    write_json(out / "sites.json", doc)  # last: the marker of a complete output
    return doc
