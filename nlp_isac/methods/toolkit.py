"""The toolkit's methods as a static table: registered without importing their solver code.

Each method's name, schemes, description, option sections, features and rank are registered
here (`nlp_isac.methods.registry.register_method`); its function, and any features that
depend on its steps, are `Deferred` references to the module that implements it, imported
on the method's first run (or first feature check). So listing the methods, validating
options and names (``nlp-isac options``, an input error) imports neither cvxpy nor casadi.

``ao``                 `nlp_isac.methods.ao`: SDR+SCA beamforming, trust-region SCA trajectory
``ao_ipopt``           `nlp_isac.methods.nlp`: the same loop, IPOPT trajectory step
``joint_nlp``,
``joint_nlp_from_ao``,
``joint_nlp_cold``     `nlp_isac.methods.nlp`: the joint NLP of (P1) from three starts
``global``             `nlp_isac.methods.globalopt`: DP over the certified secrecy map

Imported by `nlp_isac.methods.api` (and by each method module that runs another by name).
"""

from __future__ import annotations

from nlp_isac.core import options as opt
from nlp_isac.core.schemes import SCHEMES, SchemeSpec
from nlp_isac.methods.registry import Deferred, register_method

__all__ = ["AO_OPTIONS", "JOINT_OPTIONS", "POLISH_OPTIONS", "global_applies", "joint_applies"]


def joint_applies(spec: SchemeSpec) -> bool:
    """The schemes the joint NLP applies to: those whose beams are optimized (MRT, a
    closed-form beam, stays with the AO methods)."""
    return spec.beam == "optimized"


def global_applies(spec: SchemeSpec) -> bool:
    """The schemes the global method applies to: the optimized beams and MRT (its value maps
    know no other beam)."""
    return spec.beam in ("optimized", "mrt")


#: Option sections of the AO with the trust-region SCA trajectory step.
AO_OPTIONS: dict[str, type] = {"ao": opt.AOOptions, "beamforming": opt.BeamformingOptions,
                               "trajectory": opt.TrajectoryScaOptions}
#: Option sections of the joint NLP itself.
JOINT_OPTIONS: dict[str, type] = {"joint": opt.JointOptions, "ipopt": opt.IpoptOptions}
#: Option sections of the joint NLP that polishes the global DP path (and of the AO it may
#: run).
POLISH_OPTIONS: dict[str, type] = {**JOINT_OPTIONS, **AO_OPTIONS}

register_method("ao", Deferred("nlp_isac.methods.ao:_ao"), SCHEMES,
                "the paper's AO: SDR+SCA beamforming, trust-region SCA trajectory (cvxpy)",
                options=AO_OPTIONS, features=Deferred("nlp_isac.methods.ao:ao_sca_features"),
                rank=0)
register_method("ao_ipopt", Deferred("nlp_isac.methods.nlp:_ao_ipopt"), SCHEMES,
                "AO with SDR+SCA beamforming and the exact IPOPT trajectory step (P4)",
                options={"ao": opt.AOOptions, "beamforming": opt.BeamformingOptions,
                         "trajectory": opt.TrajectoryIpoptOptions, "ipopt": opt.IpoptOptions},
                features=Deferred("nlp_isac.methods.nlp:ao_ipopt_features"), rank=10)
register_method("joint_nlp", Deferred("nlp_isac.methods.nlp:_joint_nlp"), joint_applies,
                "joint NLP of (P1) by IPOPT, warm-started from the SDR beamforming on the AO's "
                "initial trajectory",
                options={"beamforming": opt.BeamformingOptions, **JOINT_OPTIONS},
                features=Deferred("nlp_isac.methods.nlp:sdr_start_features"), rank=20)
register_method("joint_nlp_from_ao", Deferred("nlp_isac.methods.nlp:_joint_nlp_from_ao"),
                joint_applies,
                "joint NLP of (P1) by IPOPT, warm-started from the ao result (ao_ipopt when "
                "the scenario has error disks or an energy budget)",
                options={**AO_OPTIONS, **JOINT_OPTIONS},
                features=Deferred("nlp_isac.methods.nlp:from_ao_features"), rank=30)
register_method("joint_nlp_cold", Deferred("nlp_isac.methods.nlp:_joint_nlp_cold"),
                joint_applies,
                "joint NLP of (P1) by IPOPT from a cold start (straight flight, MRT, small A_s)",
                options=JOINT_OPTIONS, features=Deferred("nlp_isac.methods.nlp:cold_features"),
                rank=40)
register_method("global", Deferred("nlp_isac.methods.globalopt.users:solve_global"),
                global_applies,
                "global optimum: certified per-position beamforming, DP over the secrecy map, "
                "joint-NLP polish, and a cell-DP upper bound",
                options={"global": opt.GlobalOptions, **POLISH_OPTIONS},
                features=Deferred("nlp_isac.methods.globalopt.method:global_features"),
                rank=100)
