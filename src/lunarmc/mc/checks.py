"""Semantic checks of the ``montecarlo`` config section, run at validation (before any job).

Registered with :func:`lunarmc.config_checks.register` (a leaf module: the error-source
parser :mod:`lunarmc.mc.dispersions` it calls imports nothing of lunarmc but the errors).
Scenario overrides are validated by :func:`lunarmc.config.validate_config` itself (each
scenario's config is the study config with its overrides, validated again).
"""

from __future__ import annotations

from lunarmc.config_checks import register
from lunarmc.errors import ConfigError


@register
def check_montecarlo(cfg: dict) -> None:
    """Error sources of every mission section, unique scenario names."""
    from lunarmc.mc.dispersions import check_error_source_config

    check_error_source_config(cfg)
    names = [s["name"] for s in cfg.get("montecarlo", {}).get("scenarios", [])]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError("montecarlo.scenarios", f"scenario names must be unique, repeated: {', '.join(dup)}")


@register
def check_gravity_anomaly(cfg: dict) -> None:
    """The per-run truth-gravity anomaly settings (:func:`lunarmc.gravity.anomaly.check_config`)."""
    from lunarmc.gravity.anomaly import check_config

    check_config(cfg)
