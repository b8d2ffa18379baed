"""Constants that several layers share, each named by its role.

The option dataclasses (`nlp_isac.core.options`) take their defaults from here, and the model
(`nlp_isac.model.subspace`) reads the same values, so the core layer needs no model import.
"""

from __future__ import annotations

__all__ = ["BASIS_RTOL", "NLP_DISK_SAMPLES"]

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
