# Error-source ranking from the gathered Monte Carlo tables, and the force-model ranking by
# omission (one job per mission of OMISSION_MISSIONS) that `rank` adds to ranking.csv.


rule omission:
    """Force-model ranking by omission of one mission: each perturbation (and the integrator step /
    guidance cycle) left out, open loop (commands replayed) and closed loop (guidance, navigation and
    re-planning running)."""
    input:
        unpack(lambda wc: terrain_files(wc, wc.mission)),
        config=lambda wc: group_config(f"omission_{wc.mission}"),
    output:
        f"{RESULTS}/omission/omission_{{mission}}.parquet",
    wildcard_constraints:
        mission="descent|rendezvous",
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
        terrain=lambda wc, input: terrain_sets(input),
    log:
        f"{LOGS}/omission_{{mission}}.log",
    benchmark:
        f"{BENCH}/omission_{{mission}}.tsv"
    threads: 1
    resources:
        mem_mb=3000,
    shell:
        "{params.cli} omission --config {input.config} {params.terrain} --mission {wildcards.mission}"
        " --out {params.out} > {log} 2>&1"


rule rank:
    """One-at-a-time effects, Sobol' indices, given-data indices; the omission rows; tornado and
    index-bar figures."""
    input:
        config=RESOLVED_CONFIG,
        runs=[f"{scenario_dir(name)}/runs.parquet" for name in SCENARIOS],
        # the force-model ranking by omission, concatenated into ranking.csv
        omission=[f"{RESULTS}/omission/omission_{m}.parquet" for m in OMISSION_MISSIONS],
    output:
        parquet=f"{RESULTS}/ranking/ranking.parquet",
        csv=report(f"{RESULTS}/ranking/ranking.csv", category="Ranking", caption="../report/ranking.rst"),
        figures=directory(f"{RESULTS}/ranking/figures"),
    params:
        cli=LUNARMC,
        mc=lambda wc: MC,  # (a callable: the folder holding the runs tables, with or without scenarios)
        out=lambda wc, output: os.path.dirname(output[0]),
    log:
        f"{LOGS}/rank.log",
    benchmark:
        f"{BENCH}/rank.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} rank --config {input.config} --mc-dir {params.mc} --omission {input.omission}"
        " --out {params.out} > {log} 2>&1"


if SCENARIOS or OMISSION_MISSIONS:

    register_target(rules.rank.output.csv)
