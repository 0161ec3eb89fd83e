"""Mission A: six-phase closed-loop powered descent (Chang'e-3 style).

``phases``    phase names, targets, tolerances, status codes
``engine``    vehicle, throttle bounds, rate limit, truth engine errors
``guidance``  guidance configuration, packing, a per-cycle entry point for filter loops
``geometry``  site frame (linearised Moon rotation) and the start geometry (periapsis)
``optimal``   open-loop fuel-optimal reference (direct multiple shooting, SLSQP)
``simulate``  setup from a config, one-call numba runs, ``run_nominal`` outputs
``checks``    semantic config checks run at validation (no model imports)
The numba kernels are in :mod:`lunarmc.core.descent`.
"""

from importlib import import_module

#: Public names and the submodule each lives in (loaded on first use, so that importing a
#: light submodule such as :mod:`lunarmc.descent.checks` does not load the models).
_EXPORTS = {
    "EngineErrors": "engine", "Vehicle": "engine",
    "SiteFrame": "geometry", "StartGeometry": "geometry", "site_frame": "geometry",
    "solve_start_geometry": "geometry",
    "GuidanceConfig": "guidance", "guidance_step": "guidance", "new_guidance_state": "guidance",
    "pack_guidance": "guidance",
    "PHASE_NAMES": "phases", "STATUS_NAMES": "phases", "PhaseTargets": "phases", "Tolerances": "phases",
    "DescentResult": "simulate", "DescentSetup": "simulate", "build_setup": "simulate", "run_nominal": "simulate",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(f"lunarmc.descent.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'lunarmc.descent' has no attribute {name!r}")
# (``lunarmc.descent.simulate`` is the module; its function is ``simulate.simulate``.)
