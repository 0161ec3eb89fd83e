"""Write the Snakemake config (validated, defaults filled) as the study's resolved config."""

import sys

import yaml

with open(snakemake.log[0], "w") as log:  # noqa: F821 (injected by Snakemake)
    sys.stderr = log
    with open(snakemake.output[0], "w", encoding="utf-8") as fh:  # noqa: F821
        yaml.safe_dump(dict(snakemake.config), fh, sort_keys=False)  # noqa: F821
    print(f"wrote {snakemake.output[0]}", file=log)  # noqa: F821
