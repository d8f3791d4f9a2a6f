"""Print the cost-model estimate of a study config (no Snakemake needed).

    python workflow/scripts/estimate_cost.py                         # config/config.yaml
    python workflow/scripts/estimate_cost.py config/converged.yaml   # merged over it
    python workflow/scripts/estimate_cost.py config/quick.yaml --cores 2

The configs are merged as `snakemake --configfile` merges them (config/config.yaml first);
the runs and the cost model are those the workflow uses (granular.study.plan): jobs per
kind, core-minutes (least: runs with a target error stop at their first check; most: at
their maximum strain) and the wall-clock estimate on --cores cores.
"""

import sys

from granular.study.plan import main

if __name__ == "__main__":
    sys.exit(main())
