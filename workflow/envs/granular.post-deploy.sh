#!/usr/bin/env bash
# Run by snakemake once, inside the new conda environment of granular.yaml: installs the
# granular package of this checkout (GRANULAR_SOURCE, set by workflow/Snakefile).
set -euo pipefail
: "${GRANULAR_SOURCE:?GRANULAR_SOURCE is not set (run snakemake with workflow/Snakefile)}"
python -m pip install --no-deps -e "$GRANULAR_SOURCE"
