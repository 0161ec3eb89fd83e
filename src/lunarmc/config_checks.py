"""Registry of the semantic config checks beyond the JSON schema (each raises ConfigError with a
dotted path).

The registry imports nothing of lunarmc but the errors. Each mission registers its own checks
from a leaf module of its package (:data:`CHECK_MODULES`, which imports only this registry,
:mod:`lunarmc.errors` and :mod:`lunarmc.constants`); :func:`check_all` imports those modules on
first use. So ``lunarmc.config`` -> ``lunarmc.config_checks`` never reaches the mission models,
and there is no import cycle.
"""

from __future__ import annotations

from importlib import import_module

from lunarmc.errors import ConfigError

#: Leaf modules that register checks when imported (in order; the first failing check is reported).
CHECK_MODULES = ("lunarmc.mc.checks", "lunarmc.descent.checks", "lunarmc.rendezvous.checks")

_CHECKS = []
_loaded = False


def register(func):
    """Register a check ``func(cfg) -> None`` (raises ConfigError); returns ``func``."""
    if func not in _CHECKS:
        _CHECKS.append(func)
    return func


def load_check_modules() -> None:
    """Import :data:`CHECK_MODULES` (once) so their checks are registered."""
    global _loaded
    if not _loaded:
        for name in CHECK_MODULES:
            import_module(name)
        _loaded = True


def check_all(cfg: dict) -> None:
    """Run every registered check on a schema-validated config (defaults filled)."""
    load_check_modules()
    for check in list(_CHECKS):
        check(cfg)


@register
def _check_propagate(cfg: dict) -> None:
    prop = cfg.get("propagate", {})
    if prop.get("method") == "rk4" and prop.get("dt_s", 1.0) > prop.get("duration_s", 1.0):
        raise ConfigError("propagate.dt_s", "step is longer than propagate.duration_s")
    init = prop.get("initial", {})
    if init.get("type") == "state" and ("r_mci_m" not in init or "v_mci_mps" not in init):
        raise ConfigError("propagate.initial", "type 'state' needs r_mci_m and v_mci_mps")
