"""Layer 2: the physics in numpy, above `nlp_isac.core` only.

`nodes` (geometry, role-indexed rows), `kernels` (steering, the Dirichlet kernel, quadratic
forms), `secrecy` (the slot algebra: SINRs, rates, beampatterns, margins), `energy` (the flight
energy), `uncertainty` (error disks: rigorous worst cases), `subspace` (the steering
subspace) and `verify` (the independent verifier). No solver is imported here.
"""
