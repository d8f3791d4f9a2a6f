# The granular study (SPEC section 7): `snakemake -j2` builds every table and figure.
# The workflow and its target `rule all` live in workflow/Snakefile (snakemake-workflows
# layout; `snakemake -s workflow/Snakefile` and `module` imports use it directly). This file
# includes it for the plain `snakemake` of the repository root; an included file's
# default_target is dropped, so `default` names the same target here.


include: "workflow/Snakefile"


rule default:
    default_target: True
    input:
        rules.all.input,
