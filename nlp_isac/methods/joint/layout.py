"""The named layout of the joint NLP: the blocks of x, p and g (`nlp_isac.backends.ipopt`).

x (all O(1)): ``z`` (N-2, 2) the scaled trajectory offsets ``(rho - rho_ref) / V_max`` of the
interior slots (empty with a fixed trajectory); ``u_re``, ``u_im`` (N, M) the scaled beams
(or their coordinates; (N, U, M) for U >= 2 users); ``l_diag`` (N, R), ``l_re``, ``l_im``
(N, K) the factor L of the sensing covariance (R x R lower triangular, real diagonal, K =
R (R-1) / 2 entries below it in the row-major order of `numpy.tril_indices`); ``w`` (N,) the
epigraph of the worst eavesdropper rate per slot ((N, U) per stream; bps/Hz; empty with one
eavesdropper row); ``t`` (1,) the epigraph of the least user's average (objective "min",
U >= 2 only). CasADi reads each block column-major, i.e. slot by slot.

g: the constraint families in order (`constraint_rows`). p: the parameters in order
(`parameter_blocks`). Shapes only: no solver is built here.
"""

from __future__ import annotations

import dataclasses

from nlp_isac import symbolic
from nlp_isac.backends.ipopt import Blocks, NlpLayout
from nlp_isac.model import nodes

__all__ = ["Layout", "constraint_rows", "parameter_blocks"]


@dataclasses.dataclass(frozen=True)
class Layout(NlpLayout):
    """The joint NLP's `NlpLayout` with its sizes: M coordinates of the beam per slot (the
    antennas for the full form), N slots, R rows of L."""

    M: int = 0
    N: int = 0
    R: int = 0
    fixed_trajectory: bool = False
    users: int = 1

    @classmethod
    def of(cls, M: int, N: int, fixed_trajectory: bool, *, epigraph: bool = False,
           R: int | None = None, g: Blocks | None = None, p: Blocks | None = None,
           users: int = 1, fair: bool = False) -> Layout:
        """``R``: rows and columns of L (default M; the tangent basis: its first K columns);
        ``users`` U beams per slot; ``fair``: the epigraph ``t`` of the "min" objective."""
        R = M if R is None else int(R)
        K = R * (R - 1) // 2
        U = int(users)
        beam = (N, M) if U == 1 else (N, U, M)
        w = (N if epigraph else 0,) if U == 1 else (N if epigraph else 0, U)
        x = Blocks([("z", (0 if fixed_trajectory else N - 2, 2)), ("u_re", beam),
                    ("u_im", beam), ("l_diag", (N, R)), ("l_re", (N, K)), ("l_im", (N, K)),
                    ("w", w)] + ([("t", (1,))] if fair else []))
        return cls(x, p if p is not None else Blocks([]), g if g is not None else Blocks([]),
                   int(M), int(N), R, bool(fixed_trajectory), U)

    @property
    def epigraph(self) -> bool:
        return self.x.shape("w")[0] > 0

    @property
    def fair(self) -> bool:
        """Whether x holds the epigraph ``t`` of the "min" objective."""
        return "t" in self.x

    @property
    def beam_shape(self) -> tuple[int, ...]:
        """The numpy shape of the beams' (or coordinates') block: (N, M) or (N, U, M)."""
        return self.x.shape("u_re")


def constraint_rows(N: int, *, caps: bool, fixed_trajectory: bool = False,
                    shape: nodes.NodeShape = nodes.PAPER_SHAPE, energy: bool = False,
                    bands: int = 0, fair: bool = False) -> Blocks:
    """Rows of the NLP's g per constraint family, in order (no solver is built).

    With T targets and E = `nodes.NodeShape.n_rows` eavesdropper rows (one per exact
    eavesdropper, one per disk sample): ``target`` (13c) T N rows, ``eavesdropper`` (13d) E N
    rows (with sensing security), ``power`` (13e) N rows, ``speed`` (2) N-1 rows (unless the
    trajectory is fixed), ``energy`` 1 row (with a budget, unless the trajectory is fixed),
    ``worst`` E N rows ``w[n] - R_e[n, row] >= 0`` (the epigraph, when E > 1; U E N rows
    ``w[n, k] - R_e,k[n, row]`` for U users, stream-major within a slot), ``bands``
    ``bands`` N rows (`symbolic.band_functions`: every slot on its side of each infeasible
    target-in-disk band, with sensing security and a free trajectory), ``fair`` U rows
    ``(1/N) sum_n (R_k[n] - R_e,k[n]) - t >= 0`` (objective "min", ``fair``); within a
    family slot by slot.
    """
    T, E, U = shape.targets, shape.n_rows, shape.users
    sizes = [("target", (N, T))]
    if caps:
        sizes.append(("eavesdropper", (N, E)))
    sizes.append(("power", (N,)))
    if not fixed_trajectory:
        sizes.append(("speed", (N - 1,)))
        if energy:
            sizes.append(("energy", (1,)))
    if E > 1:
        sizes.append(("worst", (N, E) if U == 1 else (N, U * E)))
    if bands and caps and not fixed_trajectory:
        sizes.append(("bands", (N, bands)))
    if fair:
        sizes.append(("fair", (U,)))
    return Blocks(sizes)


def parameter_blocks(N: int, shape: nodes.NodeShape, parameterization: str, width: int, *,
                     hybrid: bool = False, bands: int = 0) -> Blocks:
    """The blocks of the parameter vector p, in order (`JointSolver.parameters`).

    ``scenario`` (`symbolic.scenario_parameters`), ``rho_ref`` (N, 2), ``sqrt_p_max``;
    for the subspace forms ``antennas`` (M) and ``T_re``, ``T_im`` (the coordinate map,
    ``width`` x ``width`` per slot); ``samples`` (the disk samples, per slot); for the tangent
    form ``kappa_ref`` (N, K); for the hybrid subspace ``Tf_re``, ``Tf_im``, ``kappa_ref``;
    with bands ``above``, ``below`` (N, bands). Each block in CasADi's column-major order.
    """
    K = shape.n_steering
    entries: list[tuple[str, tuple[int, ...]]] = [
        ("scenario", (symbolic.n_parameters(shape),)), ("rho_ref", (N, 2)), ("sqrt_p_max", (1,))]
    if parameterization in ("subspace", "tangent"):
        entries += [("antennas", (1,)), ("T_re", (N, width, width)),
                    ("T_im", (N, width, width))]
    entries.append(("samples", (N, shape.n_samples)))
    if parameterization == "tangent":
        entries.append(("kappa_ref", (N, K)))
    if hybrid:
        entries += [("Tf_re", (N, width, width)), ("Tf_im", (N, width, width)),
                    ("kappa_ref", (N, width))]
    if bands:
        entries += [("above", (N, bands)), ("below", (N, bands))]
    return Blocks(entries)
