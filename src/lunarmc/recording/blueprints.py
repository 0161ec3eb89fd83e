"""Default viewer layouts (Rerun blueprints) of the three recordings.

Each function returns a :class:`rerun.blueprint.Blueprint`; the ``record_*`` functions send it
as the default blueprint (``make_default=True``), so ``rerun FILE.rrd`` opens with it and
"reset blueprint" in the viewer returns to it.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import rerun.blueprint as rrb

from lunarmc.recording import columns as C
from lunarmc.recording.stream import RUN_TIMELINE


def _descent_series_views(root: str) -> list:
    views = []
    groups = {}
    for sub, label, unit in C.DESCENT_SERIES.values():
        head = sub.split("/")[0]
        groups.setdefault(head, (label if "/" not in sub else head, unit))
    for head, (label, unit) in groups.items():
        views.append(rrb.TimeSeriesView(origin=f"{root}/series/{head}", name=f"{label} [{unit}]"))
    return views


def descent_views(root: str = "descent", nav_keys: Iterable[str] = (), name: str | None = None) -> rrb.Container:
    """The descent layout as a container (used alone and inside the Monte Carlo layout)."""
    root = root.strip("/")
    scene = rrb.Tabs(
        rrb.Spatial3DView(origin=f"{root}/local", name="Descent (site ENU)"),
        rrb.Spatial3DView(origin=f"{root}/moon", name="Moon (fixed frame)"),
    )
    series = rrb.Grid(*_descent_series_views(root), grid_columns=2, name="Flight")
    right = [series]
    nav_keys = list(nav_keys)
    if nav_keys:
        right.append(rrb.Tabs(*[rrb.TimeSeriesView(origin=f"{root}/nav/{k}", name=f"nav {k}") for k in nav_keys],
                              name="Navigation"))
    right.append(rrb.TextLogView(origin=f"{root}/events", name="Events"))
    shares = [3, 2, 1] if nav_keys else [3, 1]
    return rrb.Horizontal(scene, rrb.Vertical(*right, row_shares=shares), column_shares=[3, 2], name=name)


def descent_blueprint(root: str = "descent", nav_keys: Iterable[str] = ()) -> rrb.Blueprint:
    """3D scene (site ENU; Moon tab), flight series grid, navigation tabs, event log."""
    return rrb.Blueprint(descent_views(root, nav_keys), collapse_panels=False)


def rendezvous_blueprint(root: str = "rendezvous", element_groups: Iterable[str] = (),
                         navigation: bool = False) -> rrb.Blueprint:
    """Orbits around the Moon (MCI) and relative motion (LVLH), element series (and, with
    ``navigation``, the OD error against its 3-sigma bounds and the NEES), event log."""
    root = root.strip("/")
    groups = list(element_groups)
    elem_views = [rrb.TimeSeriesView(origin=f"{root}/elements/{g}", name=g) for g in groups] or \
        [rrb.TimeSeriesView(origin=f"{root}/elements", name="elements")]
    if navigation:
        nav = f"{root}/navigation"
        elem_views += [rrb.TimeSeriesView(origin=f"{nav}/position_m", name="OD position error (RTN)"),
                       rrb.TimeSeriesView(origin=f"{nav}/velocity_mps", name="OD velocity error (RTN)"),
                       rrb.TimeSeriesView(origin=f"{nav}/nees", name="OD NEES")]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(rrb.Spatial3DView(origin=f"{root}/mci", name="Orbits (MCI)"),
                     rrb.Spatial3DView(origin=f"{root}/lvlh", name="Relative motion (orbiter LVLH)"),
                     row_shares=[3, 2]),
        rrb.Vertical(rrb.Tabs(*elem_views, name="Elements"),
                     rrb.Tabs(rrb.TextLogView(origin=f"{root}/events", name="Events"),
                              rrb.TextDocumentView(origin=f"{root}/plan", name="Plan")),
                     row_shares=[3, 2]),
        column_shares=[3, 2]))


def montecarlo_blueprint(root: str = "montecarlo", worst_labels: Iterable[str] | Mapping[str, Iterable[str]] = ()
                         ) -> rrb.Blueprint:
    """Landing cloud over the terrain, runs table and metrics against run, worst-case tabs.

    ``worst_labels``: the worst-case labels (entity-path escaped), or a mapping label ->
    navigation keys of that case.
    """
    root = root.strip("/")
    worst = dict(worst_labels) if isinstance(worst_labels, Mapping) else {w: () for w in worst_labels}
    overview = rrb.Horizontal(
        rrb.Spatial3DView(origin=f"{root}/local", name="Landing points"),
        rrb.Vertical(
            rrb.DataframeView(origin=f"{root}/runs", name="Runs",
                              query=rrb.archetypes.DataframeQuery(timeline=RUN_TIMELINE)),
            rrb.TimeSeriesView(origin=f"{root}/metrics", name="Metrics against run"),
            rrb.TextDocumentView(origin=f"{root}/summary", name="Summary"),
            row_shares=[2, 2, 1]),
        column_shares=[3, 2], name="Study")
    tabs = [overview] + [descent_views(f"{root}/worst/{w}", nav, name=f"worst: {w}") for w, nav in worst.items()]
    return rrb.Blueprint(rrb.Tabs(*tabs))
