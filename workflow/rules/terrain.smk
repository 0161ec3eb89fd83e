# Terrain: the two DEMs of the hazard-avoidance phases, written once and read by every later job.

TERRAIN = f"{RESULTS}/terrain"


rule terrain:
    """Synthetic crater-field DEMs (2.4 km and 100 m views, optionally over LOLA LDEM_4), hazard maps, sites."""
    input:
        config=group_config("descent"),
    output:
        coarse=f"{TERRAIN}/dem_2400m.tif",
        fine=f"{TERRAIN}/dem_100m.tif",
        hazard_coarse=f"{TERRAIN}/hazard_2400m.tif",
        hazard_fine=f"{TERRAIN}/hazard_100m.tif",
        sites=f"{TERRAIN}/sites.json",
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
    log:
        f"{LOGS}/terrain.log",
    benchmark:
        f"{BENCH}/terrain.tsv"
    threads: 1
    resources:
        mem_mb=3000,
    shell:
        "{params.cli} terrain --config {input.config} --out {params.out} > {log} 2>&1"
