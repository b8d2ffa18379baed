"""Per-slot CasADi functions and their numpy inputs, for the tests only (the solvers use the
trajectory maps of `nlp_isac.symbolic`)."""

from __future__ import annotations

import numpy as np

from nlp_isac.model.nodes import PAPER_SHAPE, NodeShape
from nlp_isac.symbolic.slot import SlotFunctions, build_slot_functions, check_sensing


def slot_functions(M: int, sensing: str = "factor", shape: NodeShape = PAPER_SHAPE
                   ) -> SlotFunctions:
    """The per-slot CasADi functions for M antennas (built once, then cached).

    Parameters
    ----------
    M : int
        Number of antennas.
    sensing : {"factor", "covariance"}
        Parametrization of A_s (see the module docstring).
    shape : NodeShape
        Node structure (default: the paper's one target, one exact eavesdropper).

    Returns
    -------
    SlotFunctions
        The same object for the same ``(M, sensing, shape)``.
    """
    check_sensing(sensing)
    return build_slot_functions(int(M), sensing, shape)


def slot_inputs(rho: np.ndarray, b: np.ndarray, S: np.ndarray) -> list[np.ndarray]:
    """Real arguments ``[rho, b_re, b_im, S_re, S_im]`` of a `SlotFunctions` function.

    Parameters
    ----------
    rho : (2,) float
    b : (M,) complex
    S : (M, M) complex
        V (``sensing="factor"``) or A_s (``sensing="covariance"``).
    """
    b = np.asarray(b, dtype=complex)
    S = np.asarray(S, dtype=complex)
    return [np.asarray(rho, dtype=float), b.real.copy(), b.imag.copy(), S.real.copy(),
            S.imag.copy()]
