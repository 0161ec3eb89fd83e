# Mission A: the nominal closed-loop descent with its DEMs, hazard maps and optimal reference.


rule descent_nominal:
    """Six-phase descent over the synthetic (or configured) DEMs; site selection; fuel-optimal reference."""
    input:
        unpack(terrain_files),
        config=group_config("descent"),
    output:
        summary=report(f"{RESULTS}/descent/nominal/summary.json", category="Descent", caption="../report/descent_nominal.rst"),
        trajectory=f"{RESULTS}/descent/nominal/trajectory.parquet",
        hazard_coarse=f"{RESULTS}/descent/nominal/hazard_2400m.tif",
        hazard_fine=f"{RESULTS}/descent/nominal/hazard_100m.tif",
        fig_trajectory=report(f"{RESULTS}/descent/nominal/trajectory.png", category="Descent",
                              caption="../report/descent_nominal.rst"),
        fig_sites=report(f"{RESULTS}/descent/nominal/sites.png", category="Descent", caption="../report/descent_sites.rst"),
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
        terrain=lambda wc, input: terrain_sets(input),
    log:
        f"{LOGS}/descent_nominal.log",
    benchmark:
        f"{BENCH}/descent_nominal.tsv"
    threads: 1
    resources:
        mem_mb=3000,
    shell:
        "{params.cli} descent nominal --config {input.config} {params.terrain} --out {params.out} > {log} 2>&1"


if "descent" in MISSIONS_ON:

    register_target(rules.descent_nominal.output.summary)
