"""Numbers that are not numbers: the verifier refuses any non-finite input or recomputed
quantity (a comparison with NaN is false, so a NaN margin used to pass), and over the whole
admitted input range (the scenario's bounds and its peak-SNR bound) a solve gives finite
numbers, verified or failed with a reason, and no RuntimeWarning."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from nlp_isac.core.errors import ScenarioError
from nlp_isac.core.scenario import PEAK_SNR_MAX, Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.methods import api
from nlp_isac.model import kernels
from nlp_isac.model import secrecy as model
from nlp_isac.model.verify import verify


def _nan_design(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At peak SNR 1e7, an A_s with eigenvalue -0.9e-6 P_max along the user's steering
    vector (inside the PSD tolerance of 1e-6 P_max): h^H A h + sigma^2 ~ sigma^2 (1 - 9
    (H/d)^2) < 0 and, with the beam's 5e6 (H/d)^2 sigma^2 over it, 1 + SINR < 0."""
    rho = model.straight_trajectory(sc)
    M, P = sc.antennas, sc.p_max_w
    d = np.hypot(np.linalg.norm(rho - np.asarray(sc.user_m), axis=1), sc.altitude_m)
    phi = kernels.steering(d, sc.altitude_m, M)                 # (N, M)
    b = phi * math.sqrt(0.5 * P / M)
    v = phi / math.sqrt(M)
    A = -0.9e-6 * P * np.einsum("ni,nj->nij", v, v.conj())
    return rho, b, A


def test_the_verifier_refuses_a_nan_rate_inside_its_psd_tolerance() -> None:
    sc = Scenario(beta0_db=-10.0)                    # the admitted peak SNR, exactly
    assert sc.peak_snr == pytest.approx(PEAK_SNR_MAX)
    rho, b, A = _nan_design(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no warning either
        v = verify(sc, rho, b, A, caps=False)   # (the MRT scheme's check)
    assert not v.ok
    assert v.reasons == ("secrecy rate is not finite at slots [1, 2, 3, 4, 5, 6] (an SINR "
                         "out of range: noise below what the arrays resolve)",), v.reasons
    assert math.isnan(v.objective)


def test_the_verifier_refuses_non_finite_inputs() -> None:
    sc = Scenario(slots=6)
    rho = model.straight_trajectory(sc)
    b = np.full((6, sc.antennas), 0.1 + 0j)
    A = np.zeros((6, sc.antennas, sc.antennas), complex)
    for arr, bad in ((rho, np.nan), (b, np.inf), (A, np.nan)):
        tampered = arr.copy()
        tampered.flat[3] = bad
        args = [tampered if x is arr else x for x in (rho, b, A)]
        v = verify(sc, *args)
        assert not v.ok and "non-finite entries" in v.reasons


#: The corners of the admitted (beta0_db, noise_dbm, p_max_w, distance) box: each field at
#: an end of its range, the others moved to stay inside the peak-SNR bound where needed.
CORNERS = list(itertools.product((-200.0, 50.0), (-200.0, 50.0), (1e-9, 1e6), (1e-3, 1e5)))


def _admitted(beta0: float, noise: float, p_max: float, altitude: float) -> Scenario | None:
    kw = dict(beta0_db=beta0, noise_dbm=noise, p_max_w=p_max, altitude_m=altitude, slots=4)
    try:
        return Scenario(**kw)
    except ScenarioError as exc:
        assert exc.field == "beta0_db" and "peak SNR" in str(exc)
        # the largest admitted beta0 for these fields: on the peak-SNR bound
        snr_per_beta0 = p_max * 4 / (10 ** ((noise - 30) / 10) * altitude ** 2)
        beta = 10 * math.log10(PEAK_SNR_MAX / snr_per_beta0) - 1e-9
        if beta < -200.0:
            assert "no beta0_db is admitted" in str(exc)
            return None
        return Scenario(**{**kw, "beta0_db": min(beta, beta0)})


def test_some_corners_admit_no_beta0_and_say_so() -> None:
    # e.g. noise -200 dBm, P_max 1e6 W, H = 1 mm: the peak SNR exceeds 70 dB at beta0 -200 dB
    assert _admitted(-200.0, -200.0, 1e6, 1e-3) is None


@pytest.mark.parametrize("corner", [c for c in CORNERS if _admitted(*c) is not None])
def test_admitted_corners_give_finite_numbers_and_no_warning(corner: tuple) -> None:
    sc = _admitted(*corner)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        results = api.solve_schemes(sc, ["mrt"], "ao", options={"ao": {"max_outer": 1}},
                                    infeasible="record")
    for r in results.values():
        if r.verified:
            assert math.isfinite(r.objective) and np.all(np.isfinite(r.secrecy_rate_bps_hz))
            v = verify(sc, r.trajectory_m, r.b, r.A_s,
                       caps=SCHEMES[r.scheme].sensing_security)
            assert v.ok and math.isfinite(v.objective)
        else:
            assert r.message, "a failed design says why"
