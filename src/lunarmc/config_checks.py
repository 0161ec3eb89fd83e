"""Semantic config checks beyond the JSON schema (each raises ConfigError with a dotted path)."""

from __future__ import annotations

from lunarmc.errors import ConfigError

_CHECKS = []


def register(func):
    """Register a check ``func(cfg) -> None``; mission modules add their own."""
    _CHECKS.append(func)
    return func


def check_all(cfg: dict) -> None:
    for check in _CHECKS:
        check(cfg)


@register
def _check_propagate(cfg: dict) -> None:
    prop = cfg.get("propagate", {})
    if prop.get("method") == "rk4" and prop.get("dt_s", 1.0) > prop.get("duration_s", 1.0):
        raise ConfigError("propagate.dt_s", "step is longer than propagate.duration_s")
    init = prop.get("initial", {})
    if init.get("type") == "state" and ("r_mci_m" not in init or "v_mci_mps" not in init):
        raise ConfigError("propagate.initial", "type 'state' needs r_mci_m and v_mci_mps")


@register
def _check_montecarlo(cfg: dict) -> None:
    from lunarmc.mc.dispersions import check_error_source_config

    check_error_source_config(cfg)
    names = [s["name"] for s in cfg.get("montecarlo", {}).get("scenarios", [])]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError("montecarlo.scenarios", f"scenario names must be unique, repeated: {', '.join(dup)}")


@register
def _check_rendezvous(cfg: dict) -> None:
    if "rendezvous" in cfg:
        from lunarmc.rendezvous.simulate import check_config

        check_config(cfg)


@register
def _check_gravity_anomaly(cfg: dict) -> None:
    from lunarmc.gravity.anomaly import check_config

    check_config(cfg)
