# The resolved config every rule reads.


rule resolved_config:
    """The validated config with defaults filled in; every CLI call reads it."""
    output:
        RESOLVED_CONFIG,
    params:
        fingerprint=config_fingerprint(extra=config),
    log:
        f"{LOGS}/resolved_config.log",
    benchmark:
        f"{BENCH}/resolved_config.tsv"
    threads: 1
    resources:
        mem_mb=200,
    script:
        "../scripts/write_config.py"


rule group_config:
    """The resolved config as the jobs of one group read it: rewritten only when the sections
    they read change (see group_fingerprint in common.smk)."""
    output:
        f"{CONFIG_DIR}/{{cfg_group}}.yaml",
    params:
        fingerprint=lambda wc: group_fingerprint(wc.cfg_group),
    log:
        f"{LOGS}/group_config/{{cfg_group}}.log",
    localrule: True
    threads: 1
    resources:
        mem_mb=200,
    script:
        "../scripts/write_config.py"
