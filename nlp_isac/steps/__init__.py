"""Layer 4: the steps of the alternating optimization and the closed-form beams.

`protocol` (the step protocols and their tables), `sdr` (the SDR+SCA beamforming step in
cvxpy), `trajectory_sca` (the trust-region SCA trajectory step), `trajectory_ipopt` (the
exact trajectory step by IPOPT) and `closed_forms` (the best target gain under a cap, the
secrecy beam, the MRT design: no solver).
"""
