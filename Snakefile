# lunarmc study workflow. Run with `make study` (or `snakemake --cores all`).
# Rules are thin: each calls the lunarmc CLI or a short script; no physics here.
# The study config is `--configfile FILE` (default config/default.yaml), read and validated by
# lunarmc itself in workflow/rules/common.smk: the DAG runs exactly what
# `lunarmc config show --config FILE` prints (no `configfile:` here: Snakemake would merge the
# given file onto it).


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/config.smk"
include: "workflow/rules/verification.smk"
include: "workflow/rules/terrain.smk"
include: "workflow/rules/descent.smk"
include: "workflow/rules/rendezvous.smk"
include: "workflow/rules/montecarlo.smk"
include: "workflow/rules/ranking.smk"
include: "workflow/rules/recordings.smk"
include: "workflow/rules/report.smk"


rule all:
    input:
        all_outputs(),
    default_target: True
