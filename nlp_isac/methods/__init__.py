"""The solution methods, their registry and the entry point.

`registry` (`register_method`, `MethodEntry`, `methods`, the option and feature checks,
`run_method`, the plug-ins' entry points; it imports no method), `ao` (the paper's
alternating optimization, method ``ao``), `nlp` (the CasADi/IPOPT methods), `joint` (the
joint NLP of (P1)), `globalopt` (method ``global``), `toolkit` (the static table that
registers them all without importing their solvers), and `api` (`solve`, `solve_schemes`,
`check_inputs`; it imports the table). A method calls the registry, never the api.
"""
