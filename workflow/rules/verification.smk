# Dynamics core: verification table and the configured propagation.


rule verify_propagation:
    """Check the dynamics core against independent references (Kepler, J2 theory, solve_ivp, FD STM)."""
    input:
        config=group_config("verification"),
    output:
        parquet=report(
            f"{RESULTS}/verification/propagation_checks.parquet",
            category="Verification",
            caption="../report/propagation_checks.rst",
        ),
        csv=f"{RESULTS}/verification/propagation_checks.csv",
    log:
        f"{LOGS}/verify_propagation.log",
    benchmark:
        f"{BENCH}/verify_propagation.tsv"
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
    threads: 1
    resources:
        mem_mb=1000,
    shell:
        "{params.cli} verify --config {input.config} --out {params.out} > {log} 2>&1"


rule propagate:
    """Propagate the configured initial state with the truth model."""
    input:
        config=group_config("verification"),
    output:
        state=f"{RESULTS}/propagation/final_state.json",
        trajectory=f"{RESULTS}/propagation/trajectory.parquet",
    log:
        f"{LOGS}/propagate.log",
    benchmark:
        f"{BENCH}/propagate.tsv"
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
    threads: 1
    resources:
        mem_mb=1000,
    shell:
        "{params.cli} propagate --config {input.config} --out {params.out} > {log} 2>&1"


register_target(rules.verify_propagation.output.csv, rules.propagate.output.state)
