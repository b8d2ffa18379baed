"""The CasADi ``ops`` namespace of the model's algebra (`nlp_isac.model.kernels`,
`nlp_isac.model.secrecy.slot_algebra`, `nlp_isac.core.propulsion.power_of_speed2`).

It mirrors `nlp_isac.model.kernels.NUMPY`: ``sin``, ``cos``, ``sqrt``, ``where(cond, a, b)``
(``casadi.if_else``), ``log2_1p(x) = log1p(x) / ln 2`` (CasADi has no log2) and ``stack``
(``vertcat`` of a list), so the same functions build SX graphs.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca

_LN2 = math.log(2.0)

#: The CasADi ``ops`` namespace.
CASADI = SimpleNamespace(sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, where=ca.if_else,
                         log2_1p=lambda x: ca.log1p(x) / _LN2,
                         stack=lambda items: ca.vertcat(*items))
