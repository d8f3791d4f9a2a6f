# The granular study (SPEC section 7): `snakemake -j2` builds every table and figure.
# The rules live in workflow/ (snakemake-workflows layout); the default target is kept here,
# in the top-level Snakefile, because a `default_target` of an included file is dropped.


include: "workflow/Snakefile"


rule all:
    default_target: True
    input:
        study_targets(),
        XI_TARGETS,
