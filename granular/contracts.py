"""The contracts between the stages, in one place: keys, columns, units, names, limits.

Every list another program (or another stage of this one) relies on is spelled here once and
imported everywhere else: ``observables.reduce`` writes the keys, ``study.collect`` makes
them columns, ``study.figures``, ``commands/*`` and ``workflow/`` read the names, the engine
and ``sim.run`` fill the series block by its layout, ``tables`` builds the series schema from
it. ``tests/test_contracts.py`` checks that the copies that cannot import (the workflow's
JSON schema, SPEC 8's prose) agree.

Units (docs/contracts.md). Lengths in the mean diameter ``d`` (= 1); masses in ``m``, the
mass of a grain of diameter d (grain masses are ``d_i^2``, so the mean mass is slightly above
1 for polydisperse grains); time in ``tau`` = 1/gamma_dot for sheared runs, d/sqrt(T0) for
unsheared ones. So stresses (2D: force per length) are in ``m tau^-2`` = m gamma_dot^2
(sheared) or m T0 / d^2 (unsheared), as SPEC 8 says. ``"1"`` marks a dimensionless number
(or a count), ``""`` a string or flag, ``"s"`` wall-clock seconds.

This module imports nothing from the package (it sits at the bottom of the layers) and
holds plain ints, strings and tuples, so numba kernels can read the series layout as
compile-time globals.
"""

from __future__ import annotations

# ---------------------------------------------------------------- limits ------------------

NU_MAX = 0.82  # densest packing fraction the random packer reaches reliably (SPEC 1)

# ---------------------------------------------------------------- estimators --------------

# force-network size estimators xi (SPEC 6): cluster span, chemical length, force correlation
ESTIMATORS = ("span", "chem", "corr")
XI_HEADLINE = "corr"  # the one behind the SPEC 8 keys rhs_p, rhs_s, rhs_xx (chosen in advance)
# real-L forms of the model's sums (observables.network_model) and their key suffixes:
# closed-form geometric sums, and linear interpolation between the integer partial sums
RHS_FORMS = {"closed": "", "linear": "_lin"}
RHS_PARTS = ("p", "s", "xx")
# inputs of the model's rhs, besides xi_ratio_<estimator>
MODEL_INPUTS = ("z", "Phi", "Psi", "a_c", "a_c_prime", "a_f", "a_f_prime")

# ---------------------------------------------------------------- figures -----------------

# SPEC 7, in drawing order: `granular plot NAME`, results/figures/NAME.{png,pdf}
FIGURES = (
    "stress_large_e",
    "stress_small_e",
    "polar",
    "anisotropy",
    "network",
    "collapse",
    "collapse_estimators",
    "speed_vs_error",
    # the solver tolerance on recorded steps against an exact solve (issue 16;
    # granular.study.tolerance_replay)
    "tolerance_replay",
    # the converged study (issue 12; granular.study.figures_limit): the collapse and z at
    # dt -> 0, and the dt part of speed against error as bias against that limit
    "collapse_limit",
    "network_limit",
    "dt_bias",
)

# issue 11 (docs/xi.md; rules in workflow/rules/size.smk): P_C(x) of a dense and a moderate
# cell against the uniform angle (default study), and each xi estimator and lhs_p against N
# (only with the config's size_series.enabled)
XI_FIGURES = ("deflection", "xi_vs_n")

# ---------------------------------------------------------------- observables.json --------

# SPEC 8, in order. A key not in *_EXACT is an average and has a standard error `<key>_err`.
SHEAR_KEYS = (
    "e", "nu", "dt", "n_grains", "strain", "steps", "T", "n", "chi", "p_s", "s_s", "sxx_s",
    "p_bc", "s_bc", "sxx_bc", "p_kin", "s_kin", "p0", "eta0", "p_pred", "s_pred_seed",
    "s_pred_2d", "C_v", "z", "Phi", "Psi", "a_c", "a_c_prime", "a_f", "a_f_prime",
    "xi_ratio_span", "xi_ratio_chem", "xi_ratio_corr", "lhs_p", "rhs_p", "lhs_s", "rhs_s",
    "lhs_xx", "rhs_xx", "iterations_mean", "iterations_max", "unconverged_steps",
    "max_overlap", "wall_s",
)  # fmt: skip
# cell parameters, exact functions of them (n = N / L^2) and run statistics (max, count)
SHEAR_EXACT = frozenset(
    {"e", "nu", "dt", "n_grains", "strain", "steps", "n", "iterations_max",
     "unconverged_steps", "max_overlap", "wall_s"}
)  # fmt: skip
EQUILIBRIUM_KEYS = ("nu", "T", "n", "omega", "chi", "chi_virial", "xi_el_corr", "p_s", "p_kin")
EQUILIBRIUM_EXACT = frozenset({"nu", "n"})
# every key that never has an `_err` partner, whatever the mode
EXACT_KEYS = SHEAR_EXACT | EQUILIBRIUM_EXACT

# the string-valued keys of observables.json
STRING_KEYS = ("mode", "chi_source", "xi_headline", "warnings")


def contract_columns(keys, exact) -> list[str]:
    """``[key, key_err, ...]`` in contract order, ``_err`` only for keys not in ``exact``."""
    cols = []
    for k in keys:
        cols.append(k)
        if k not in exact:
            cols.append(f"{k}_err")
    return cols


# observables.csv / equilibrium.csv (study.collect): the contract columns first, then any
# further scalar keys the reduction wrote (sorted), then `path`
OBSERVABLE_COLUMNS = contract_columns(SHEAR_KEYS, SHEAR_EXACT)
EQUILIBRIUM_COLUMNS = contract_columns(EQUILIBRIUM_KEYS, EQUILIBRIUM_EXACT)

# ---------------------------------------------------------------- series block ------------

# Stress kinds and tensor components of the series (SPEC 4): static, collisional, kinetic.
STRESS_KINDS = ("s", "bc", "kin")
STRESS_COMPONENTS = ("xx", "yy", "xy")
STRESS_COLUMNS = tuple(f"sigma_{k}_{c}" for k in STRESS_KINDS for c in STRESS_COMPONENTS)

# Float block ``ser_f`` (nsteps, N_SF) that the engine fills each step.
SF_T, SF_TEMP = 0, 1  # time at the start of the step, temperature T
SF_S, SF_BC, SF_KIN = 2, 5, 8  # first of the three components (xx, yy, xy) of each stress
SF_RES, SF_OVL, SF_DISS = 11, 12, 13  # residual, max overlap / mean d, dissipated energy
SF_COMP = 14  # complementarity residual |min(P/mu, w)|_inf / v_ref (sim.solver.complementarity)
N_SF = 15
# column of the first component of each stress kind, in STRESS_KINDS order
SF_STRESS = (SF_S, SF_BC, SF_KIN)
# Integer block ``ser_i`` (nsteps, N_SI).
SI_CAND, SI_CONT, SI_PERS, SI_COLL, SI_ITER, SI_CONV, SI_UPD, SI_REB = range(8)
SI_ROUNDS, SI_CAPPED = 8, 9  # near-pair rounds of the solve, 1 if they hit their cap
N_SI = 10

# ---------------------------------------------------------------- units -------------------

_STRESS = "m tau^-2"
_ONE = "1"

UNITS: dict[str, str] = {
    # cell parameters and run statistics
    "e": _ONE,
    "nu": _ONE,
    "dt": "tau",
    "n_grains": _ONE,
    "strain": _ONE,
    "steps": _ONE,
    "time": "tau",
    "n": "d^-2",
    "wall_s": "s",
    "iterations_mean": _ONE,
    "iterations_max": _ONE,
    "unconverged_steps": _ONE,
    "max_overlap": "d",
    "steps_averaged": _ONE,
    "sampled_steps_averaged": _ONE,
    "strain_averaged": _ONE,
    # kinetic theory (SPEC 4, 5)
    "T": "d^2 tau^-2",
    "chi": _ONE,
    "chi_virial": _ONE,
    "chi_henderson": _ONE,
    "omega": "tau^-1",
    "p0": _STRESS,
    "eta0": "m tau^-1",
    "p_pred": _STRESS,
    "s_pred_seed": _STRESS,
    "s_pred_2d": _STRESS,
    "C_v": _ONE,
    "C_v_el": _ONE,
    # stresses: p = (Sigma_xx + Sigma_yy)/2, s = -Sigma_xy, sxx = Sigma_xx - p
    **{f"{q}_{k}": _STRESS for q in ("p", "s", "sxx") for k in STRESS_KINDS},
    # contact network and fabric (SPEC 4, 6)
    **{k: _ONE for k in MODEL_INPUTS},
    **{f"{k}_fit": _ONE for k in MODEL_INPUTS[3:]},
    "cos_x_mean": _ONE,
    "Phi_cw": _ONE,
    "Psi_cw": _ONE,
    "constraint_cw": _ONE,
    "deflection_dropped_fraction": _ONE,
    "largest_cluster_fraction": _ONE,
    "sbc_over_pbc": _ONE,
    "sbc_over_pbc_fabric": _ONE,
    "Pf_mode": _ONE,  # f = F / <F>
    # correlation lengths and the model (SPEC 6)
    # ell of the grain-force correlation in units of the contact distance sigma_ij, with its
    # flags: an upper bound (1/0), shells fitted, k* at the last shell (docs/xi.md)
    **{
        f"{x}{sfx}": ("sigma_ij" if sfx == "" else _ONE)
        for x in ("xi_corr", "xi_el_corr")
        for sfx in ("", "_upper", "_n_shells", "_at_last_shell")
    },
    "xi_ratio_corr_upper": _ONE,
    **{f"xi_ratio_{x}": _ONE for x in ESTIMATORS},
    **{f"{side}_{p}": _ONE for side in ("lhs", "rhs") for p in RHS_PARTS},
    **{
        f"rhs_{p}_{x}{sfx}": _ONE
        for p in RHS_PARTS
        for x in ESTIMATORS
        for sfx in RHS_FORMS.values()
    },
    **{f"rhs_{p}_cw": _ONE for p in RHS_PARTS},
    **{k: "" for k in STRING_KEYS},
}
# the standard error of a key has the key's unit
UNITS.update({f"{k}_err": u for k, u in list(UNITS.items()) if k not in STRING_KEYS})

# Parquet table columns (SPEC 3; schemas in granular.tables)
TABLE_UNITS: dict[str, dict[str, str]] = {
    "contacts": {
        "step": _ONE,
        "i": _ONE,
        "j": _ONE,
        "nx": _ONE,
        "ny": _ONE,
        "dist": "d",
        "impulse": "m d tau^-1",
        "force": "m d tau^-2",
        "un_pre": "d tau^-1",
        "un_post": "d tau^-1",
        "f_bc": "m d tau^-2",
        "persistent": "",
        "image": _ONE,
        "age": _ONE,
    },
    "grains": {
        "step": _ONE,
        "i": _ONE,
        "x": "d",
        "y": "d",
        "vx": "d tau^-1",
        "vy": "d tau^-1",
        "d": "d",
        "m": "m",
    },
    "series": {
        "step": _ONE,
        "t": "tau",
        "strain": _ONE,
        "T": "d^2 tau^-2",
        **{c: _STRESS for c in STRESS_COLUMNS},
        "n_candidates": _ONE,
        "n_contacts": _ONE,
        "n_persistent": _ONE,
        "n_collisions": _ONE,
        "iterations": _ONE,
        "residual": _ONE,
        "complementarity": _ONE,
        "near_rounds": _ONE,
        "near_capped": "",
        "converged": "",
        "max_overlap": "d",
        "dissipated": "m d^2 tau^-2",
    },
}
