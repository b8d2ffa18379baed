"""Solver backends: one module per solver family, each with its base options and its own
status map (``ipopt``: CasADi's IPOPT; ``conic``: the cvxpy problems and their retries).

A backend imports only `nlp_isac.core` and `nlp_isac.model`; the steps and methods above
build their problems and call it.
"""
