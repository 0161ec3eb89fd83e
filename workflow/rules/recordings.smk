# Rerun recordings for review: open with `rerun results/<study>/recordings/<name>.rrd`.

REC = f"{RESULTS}/recordings"


rule record_descent_nominal:
    """The nominal descent over both DEMs (hazard-coloured meshes, sites, trajectory, thrust, series, events)."""
    input:
        config=group_config("record_descent"),
        summary=f"{RESULTS}/descent/nominal/summary.json",
    output:
        rrd=f"{REC}/descent_nominal.rrd",
    params:
        cli=LUNARMC,
        nominal=lambda wc, input: os.path.dirname(input.summary),
    log:
        f"{LOGS}/record_descent_nominal.log",
    benchmark:
        f"{BENCH}/record_descent_nominal.tsv"
    threads: 1
    resources:
        mem_mb=3000,
    shell:
        "{params.cli} record --config {input.config} --mission descent --nominal-dir {params.nominal}"
        " --out {output.rrd} > {log} 2>&1"


if "descent" in MISSIONS_ON:

    register_target(rules.record_descent_nominal.output.rrd)


rule record_rendezvous_nominal:
    """The nominal rendezvous: both orbits, maneuvers with their delta-v, LVLH relative motion."""
    input:
        config=group_config("record_rendezvous"),
    output:
        rrd=f"{REC}/rendezvous_nominal.rrd",
    params:
        cli=LUNARMC,
    log:
        f"{LOGS}/record_rendezvous_nominal.log",
    benchmark:
        f"{BENCH}/record_rendezvous_nominal.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} record --config {input.config} --mission rendezvous --out {output.rrd} > {log} 2>&1"


rule record_descent_study:
    """A descent Monte Carlo scenario: landing cloud and ellipses over the terrain, sample trajectories,
    every run's summary, the worst case of each key metric in full."""
    input:
        config=group_config("record_descent"),
        runs=f"{MC}/descent/{{scenario}}/runs.parquet",
        coarse=f"{RESULTS}/terrain/dem_2400m.tif",
    output:
        rrd=f"{REC}/descent_{{scenario}}.rrd",
    params:
        cli=LUNARMC,
        mc=lambda wc, input: os.path.dirname(os.path.dirname(os.path.dirname(input.runs))),
        terrain=lambda wc, input: os.path.dirname(input.coarse),
    log:
        f"{LOGS}/record_descent_study_{{scenario}}.log",
    benchmark:
        f"{BENCH}/record_descent_study_{{scenario}}.tsv"
    threads: 1
    resources:
        mem_mb=3000,
    shell:
        "{params.cli} record-study --config {input.config} --set terrain.coarse_dem={input.coarse}"
        " --set terrain.fine_dem={params.terrain}/dem_100m.tif --scenario {wildcards.scenario}"
        " --mc-dir {params.mc} --terrain-dir {params.terrain} --out {output.rrd} > {log} 2>&1"


if "rendezvous" in MISSIONS_ON:

    register_target(rules.record_rendezvous_nominal.output.rrd)

register_target(*[f"{REC}/descent_{name}.rrd" for name, s in SCENARIOS.items()
                  if s["mission"] == "descent" and s.get("sampler", "random") in ("random", "lhs", "sobol")])
