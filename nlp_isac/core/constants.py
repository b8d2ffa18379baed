"""Constants that several layers share, each named by its role.

The option dataclasses (`nlp_isac.core.options`) take their defaults from here, and the model
(`nlp_isac.model.subspace`) reads the same values, so the core layer needs no model import.
The ``*_DISK_SAMPLES`` are the distances per error disk that each consumer samples, named by
that consumer: they differ on purpose (each has its reason below).
"""

from __future__ import annotations

__all__ = ["BASIS_RTOL", "CLOSED_FORM_DISK_SAMPLES", "FEAS_MARGIN", "GLOBAL_DISK_SAMPLES",
           "NLP_DISK_SAMPLES", "SDR_DISK_SAMPLES"]

#: Relative tightening of the beampattern and power constraints inside the conic solvers (the
#: SDR step's Clarabel default, the trust-region step, the global method's SDPs), so that a
#: solution accurate to the solver's tolerance passes the verifier at 1e-6.
FEAS_MARGIN = 1e-7

#: Relative eigenvalue floor of the steering Gram matrix G (`nlp_isac.model.subspace`) below
#: which a direction is dropped from the basis. A kept direction at the floor is
#: orthonormalized through a Cholesky pivot of relative size 1e-10, found to about 1e-6
#: (relative), which the verifier checks; dropping directions down to 1e-8 lost up to
#: 1.1e-6 bps/Hz where the UAV settles next to (not on) an equidistance
#: (`tests/test_subspace.py::test_a_near_coincidence_keeps_its_direction`); exact
#: coincidences are rebuilt (`nlp_isac.methods.joint`).
BASIS_RTOL = 1e-10
#: Distances per error disk at which the CasADi NLPs (the IPOPT trajectory step, the joint
#: NLP) sample an uncertain eavesdropper's cap and rate by default
#: (`JointOptions.disk_samples`, `nlp_isac.model.nodes.node_shape`).
NLP_DISK_SAMPLES = 5
#: Distances per error disk (uniform in u = D / d, both ends included) at which every SCA
#: subproblem of the SDR step (`nlp_isac.steps.sdr`) imposes the cap (13d) and the rate
#: epigraph from the start: few, since the exchange adds the worst distances found and every
#: row is a constraint of each SDP.
SDR_DISK_SAMPLES = 3
#: Distances per error disk of the closed forms (`nlp_isac.steps.closed_forms`: the MRT repair
#: directions, the per-slot feasibility test) and of the proxy map and input checks of
#: `nlp_isac.planning.initial`: more, since they are cheap vector sums with no exchange.
CLOSED_FORM_DISK_SAMPLES = 9
#: Distances per error disk of the global method's sampled relaxation
#: (`nlp_isac.methods.globalopt.position`): few, as in the SDR step, since the samples keep a
#: relaxation (an upper bound at any count) and the caller exchanges the worst distances.
GLOBAL_DISK_SAMPLES = 3


#: Above this many antennas the dense M x M linear algebra outside the solvers switches to
#: forms whose cost or rounding differs (BLAS products instead of einsum, a sketched PSD
#: bound in the verifier), and the joint NLP's sensing covariance is carried and stored as
#: its factor V (N, M, R), A_s = V V^H (`nlp_isac.core.covariance.CovarianceFactor`, the
#: results file's ``A_s_factor``); at and below it, the dense forms the paper's stored
#: results were made with, so those stay bit-identical.
LARGE_M = 64
