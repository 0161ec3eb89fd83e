# Mission B: the nominal four-impulse plan and the delta-v map over (u1, u3, u4).


rule rendezvous_plan:
    """Differential correction of the four-impulse plan, tracking windows, finite burns."""
    input:
        config=group_config("rendezvous"),
    output:
        plan=report(f"{RESULTS}/rendezvous/plan/plan.json", category="Rendezvous", caption="../report/rendezvous_plan.rst"),
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
    log:
        f"{LOGS}/rendezvous_plan.log",
    benchmark:
        f"{BENCH}/rendezvous_plan.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} rendezvous plan --config {input.config} --out {params.out} > {log} 2>&1"


rule rendezvous_map:
    """Total delta-v over the whole (u1, u3, u4) space, windows ignored."""
    input:
        config=group_config("rendezvous"),
    output:
        table=f"{RESULTS}/rendezvous/map/dv_map.parquet",
        j_u1=report(f"{RESULTS}/rendezvous/map/dv_map_J_vs_u1.png", category="Rendezvous", caption="../report/dv_map.rst"),
        j_u3u4=report(f"{RESULTS}/rendezvous/map/dv_map_J_u3_u4.png", category="Rendezvous", caption="../report/dv_map.rst"),
    params:
        cli=LUNARMC,
        out=lambda wc, output: os.path.dirname(output[0]),
    log:
        f"{LOGS}/rendezvous_map.log",
    benchmark:
        f"{BENCH}/rendezvous_map.tsv"
    threads: 1
    resources:
        mem_mb=2000,
    shell:
        "{params.cli} rendezvous map --config {input.config} --out {params.out} > {log} 2>&1"


if "rendezvous" in MISSIONS_ON:

    register_target(rules.rendezvous_plan.output.plan, rules.rendezvous_map.output.table)
