# Monte Carlo: scatter each scenario over chunk jobs, gather, summarise.
# Every chunk job writes only its own files; a run's inputs depend only on the base seed,
# the scenario and the run id, so the tables do not depend on the chunk count.

rule mc_chunk:
    """Simulate one chunk of a scenario's runs (progress bar in the log)."""
    input:
        unpack(lambda wc: terrain_files(wc, wc.mission)),
        config=scenario_config,
    output:
        runs=f"{MC}/{{mission}}/{{scenario}}/chunks/runs_{{chunk}}.parquet",
        events=f"{MC}/{{mission}}/{{scenario}}/chunks/events_{{chunk}}.parquet",
        series=directory(f"{MC}/series/mission={{mission}}/scenario={{scenario}}/chunk={{chunk}}"),
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output.runs),
        series_root=lambda wc, output: os.path.dirname(os.path.dirname(os.path.dirname(output.series))),
        terrain=lambda wc, input: terrain_sets(input),
    log:
        f"{LOGS}/mc_chunk/{{mission}}_{{scenario}}_{{chunk}}.log",
    benchmark:
        f"{BENCH}/mc_chunk/{{mission}}_{{scenario}}_{{chunk}}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} mc chunk --config {input.config} {params.terrain} --scenario {wildcards.scenario} --chunk {wildcards.chunk}"
        " --out {params.out} --series-root {params.series_root} > {log} 2>&1"


rule mc_gather:
    """One runs table and one events table per scenario (checks every chunk is this scenario's,
    made with the same config and seed, and holds its run ids once each)."""
    input:
        unpack(lambda wc: terrain_files(wc, wc.mission)),
        config=scenario_config,
        runs=lambda wc: chunk_files(wc, "runs"),
        events=lambda wc: chunk_files(wc, "events"),
        series=series_dirs,
    output:
        runs=f"{MC}/{{mission}}/{{scenario}}/runs.parquet",
        events=f"{MC}/{{mission}}/{{scenario}}/events.parquet",
    params:
        cli=LUNARMC,
        chunk_dir=lambda wc: f"{MC}/{wc.mission}/{wc.scenario}/chunks",
        out=lambda wc, output: os.path.dirname(output[0]),
        terrain=lambda wc, input: terrain_sets(input),
    log:
        f"{LOGS}/mc_gather/{{mission}}_{{scenario}}.log",
    benchmark:
        f"{BENCH}/mc_gather/{{mission}}_{{scenario}}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} mc gather --config {input.config} {params.terrain} --scenario {wildcards.scenario}"
        " --chunk-dir {params.chunk_dir} --out {params.out} > {log} 2>&1"


rule mc_statistics:
    """Percentiles, means, Clopper-Pearson success intervals, dispersion ellipses, run counts."""
    input:
        unpack(lambda wc: terrain_files(wc, wc.mission)),
        config=scenario_config,
        runs=f"{MC}/{{mission}}/{{scenario}}/runs.parquet",
    output:
        parquet=f"{MC}/{{mission}}/{{scenario}}/statistics.parquet",
        csv=report(f"{MC}/{{mission}}/{{scenario}}/statistics.csv", category="Monte Carlo",
                   subcategory="{scenario}", caption="../report/statistics.rst"),
        runcount=f"{MC}/{{mission}}/{{scenario}}/run_count.csv",
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
        terrain=lambda wc, input: terrain_sets(input),
    log:
        f"{LOGS}/mc_statistics/{{mission}}_{{scenario}}.log",
    benchmark:
        f"{BENCH}/mc_statistics/{{mission}}_{{scenario}}.tsv"
    threads: 1
    resources:
        mem_mb=1000,
    shell:
        "{params.cli} mc stats --config {input.config} {params.terrain} --scenario {wildcards.scenario} --runs {input.runs}"
        " --out {params.out} > {log} 2>&1"


register_target(*[f"{scenario_dir(name)}/statistics.csv" for name in SCENARIOS])
