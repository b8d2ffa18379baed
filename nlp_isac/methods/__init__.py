"""Layer 6: the solution methods and their registry.

`registry` (`SchemeSpec`, `SCHEMES`, the method registry and `solve`), `ao` (the paper's
alternating optimization), `nlp` (the CasADi/IPOPT methods), `joint` (the joint NLP of
(P1)), `globalopt` (method ``global``).
"""
