"""The factored sensing covariance above ``LARGE_M`` antennas (`nlp_isac.core.covariance`).

The joint NLP's design carries A_s = V V^H as its factor V (N, M, R) above LARGE_M = 64
antennas and the results file stores it as ``A_s_factor``; at and below, every design and
dataset is dense as before. The verifier checks a factor from V alone and must agree with
its verdict on the dense V V^H; a file's factor is re-verified on reading and refused when
its shape or dtype is wrong, as the dense A_s is.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from nlp_isac.cli import app
from nlp_isac.core.constants import LARGE_M
from nlp_isac.core.covariance import CovarianceFactor, dense_slots, sensing_power_w
from nlp_isac.core.errors import ResultsFileError
from nlp_isac.core.result import Result
from nlp_isac.core.scenario import Scenario, paper_scenario
from nlp_isac.io import results_file
from nlp_isac.methods import api
from nlp_isac.model import kernels, nodes, secrecy, uncertainty
from nlp_isac.model.verify import verify

M_BIG = 2 * LARGE_M            # 128: crosses the threshold, still fast
KEY = ("proposed", "joint_nlp")


def _scenario(M: int, **kw) -> Scenario:
    return dataclasses.replace(paper_scenario(), antennas=M, slots=6, **kw)


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Result, Path]:
    """A joint NLP design at M = 128 (factored) and the file it was written to."""
    sc = _scenario(M_BIG)
    r = api.solve(sc, "proposed", "joint_nlp")
    path = tmp_path_factory.mktemp("factored") / "r.h5"
    results_file.write_results(path, sc, [r])
    return sc, r, path


def _copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


# --------------------------------------------------------------------------- the type
def test_factor_forms_are_those_of_its_product() -> None:
    """Every form read from V equals the same form of the dense V V^H (round-off): the
    quadratic forms, the power, the slots formed one at a time, the disks' diagonal sums."""
    rng = np.random.default_rng(3)
    V = rng.standard_normal((4, 70, 2)) + 1j * rng.standard_normal((4, 70, 2))
    f = CovarianceFactor(V)
    A = np.asarray(f)
    assert f.shape == A.shape == (4, 70, 70) and f.rank == 2
    np.testing.assert_array_equal(f[2], A[2])
    np.testing.assert_array_equal(dense_slots(f, slice(1, 3)), A[1:3])
    v = rng.standard_normal((4, 70)) + 1j * rng.standard_normal((4, 70))
    np.testing.assert_allclose(kernels.quad(v, f), kernels.quad(v, A), rtol=1e-12)
    np.testing.assert_allclose(sensing_power_w(f), np.real(np.trace(A, axis1=1, axis2=2)),
                               rtol=1e-13)
    np.testing.assert_allclose(uncertainty.diagonal_sums(f), uncertainty.diagonal_sums(A),
                               rtol=0, atol=1e-12 * np.abs(A).max())
    with pytest.raises(ValueError, match=r"\(N, M, R\)"):
        CovarianceFactor(V[0])


# --------------------------------------------------------------------------- the verifier
def _margins_agree(a, b) -> None:
    assert a.ok == b.ok and len(a.reasons) == len(b.reasons)
    assert [r.split(" ")[0] for r in a.reasons] == [r.split(" ")[0] for r in b.reasons]
    assert set(a.worst) == set(b.worst)
    for name in a.worst:          # scaled margins (order 1): 1e-12 relative, or absolute
        np.testing.assert_allclose(a.worst[name], b.worst[name], rtol=1e-12, atol=1e-12,
                                   err_msg=name)
    # secrecy rates are differences of rates of order 1..10 bps/Hz: 1e-12 of those
    np.testing.assert_allclose(a.objective, b.objective, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.secrecy_rate_bps_hz, b.secrecy_rate_bps_hz, rtol=1e-12,
                               atol=1e-12)


@pytest.mark.parametrize("kind", ["certain", "disk", "two_users"])
@pytest.mark.parametrize("scale", [1.0, 30.0])   # 30: over the power budget (infeasible)
def test_verifier_on_a_factor_agrees_with_the_dense_product(kind: str, scale: float) -> None:
    """verify(V) and verify(V V^H) give the same verdict, reasons and margins (1e-12), with
    an error disk (the rigorous worst case from V) and with two users; a factor's PSD
    margin is 0 (PSD by construction), the dense one's the certified bound near 0."""
    kw = {"certain": {}, "disk": {"eavesdropper_error_m": (10.0,)},
          "two_users": {"user_m": ((250.0, 520.0), (600.0, 300.0))}}[kind]
    sc = dataclasses.replace(_scenario(M_BIG, **kw), slots=3)
    rng = np.random.default_rng(11)
    rho = secrecy.straight_trajectory(sc)
    h = nodes.nodes(sc, rho).h[nodes.nodes(sc, rho).users]               # (K, N, M)
    b = np.moveaxis(h, 0, 1) / np.linalg.norm(h, axis=-1).T[..., None]   # (N, K, M)
    b = b * np.sqrt(0.5 * sc.p_max_w / sc.n_users)
    phi = nodes.nodes(sc, rho).phi                                        # (nodes, N, M)
    V = np.moveaxis(phi[:2], 0, 2) * 0.01 * (rng.standard_normal((1, 1, 2)) + 0.5)
    V = scale * (V + 1e-4 * (rng.standard_normal(V.shape) + 1j * rng.standard_normal(V.shape)))
    f = CovarianceFactor(V)
    vf = verify(sc, rho, b, f)
    vd = verify(sc, rho, b, np.asarray(f))
    _margins_agree(vf, vd)
    assert vf.worst["psd"] == 0.0 and abs(vd.worst["psd"]) < 1e-12
    if scale > 1.0:
        assert not vf.ok and any("power" in r for r in vf.reasons)


def test_verifier_refuses_a_factor_of_the_wrong_shape_or_non_finite() -> None:
    sc = _scenario(M_BIG)
    rho = secrecy.straight_trajectory(sc)
    b = np.zeros((sc.slots, 1, M_BIG), complex)
    v = verify(sc, rho, b, CovarianceFactor(np.zeros((sc.slots, M_BIG - 1, 2), complex)))
    assert not v.ok and "A_s has shape" in v.reasons[0]
    V = np.zeros((sc.slots, M_BIG, 2), complex)
    V[1, 2, 0] = np.nan
    assert verify(sc, rho, b, CovarianceFactor(V)).reasons == ("non-finite entries",)


# --------------------------------------------------------------------------- the joint NLP
def test_the_joint_nlp_carries_the_factor_above_large_m(stored) -> None:
    """Above LARGE_M the design is a factor of few columns (the steering subspace's), and the
    finalized objective is the verifier's on the dense V V^H too."""
    sc, r, _ = stored
    assert isinstance(r.A_s, CovarianceFactor) and r.verified
    assert r.A_s.V.shape[:2] == (sc.slots, M_BIG) and r.A_s.rank <= 6
    dense = verify(sc, r.trajectory_m, r.b, np.asarray(r.A_s))
    assert dense.ok
    np.testing.assert_allclose(dense.objective, r.objective, rtol=1e-12)


@pytest.mark.parametrize("M", [4, LARGE_M])
def test_at_and_below_large_m_designs_and_files_stay_dense(M: int, tmp_path: Path) -> None:
    """At and below the threshold (M = LARGE_M included) the joint NLP's A_s is the dense
    array and the file holds the dense ``A_s`` only, as before."""
    sc = dataclasses.replace(_scenario(M), slots=4)
    r = api.solve(sc, "proposed", "joint_nlp")
    assert type(r.A_s) is np.ndarray and r.A_s.shape == (4, M, M)
    path = results_file.write_results(tmp_path / "r.h5", sc, [r])
    with h5py.File(path) as f:
        g = f["solutions/proposed/joint_nlp"]
        assert g["A_s"].shape == (4, M, M) and "A_s_factor" not in g
        assert "sensing_rank" not in g and "sensing_rank" not in f
    # a factor given to the writer at M <= LARGE_M is stored dense too
    V = np.linalg.cholesky(r.A_s + 1e-9 * np.eye(M))
    fr = dataclasses.replace(r, A_s=CovarianceFactor(V))
    path = results_file.write_results(tmp_path / "f.h5", sc, [fr])
    _, res = results_file.read_results(path)
    np.testing.assert_array_equal(res[KEY].A_s, np.asarray(fr.A_s))


# --------------------------------------------------------------------------- the file
def test_a_factored_design_round_trips_and_is_reverified(stored) -> None:
    """The file stores V (units, named dims, its own sensing_rank axis), no dense A_s; reading
    gives the same V bit for bit, and re-verification from it gives the stored value."""
    sc, r, path = stored
    with h5py.File(path) as f:
        g = f["solutions/proposed/joint_nlp"]
        assert "A_s" not in g
        ds = g["A_s_factor"]
        assert ds.shape == r.A_s.V.shape and ds.dtype == np.complex128
        assert ds.attrs["units"] == "W^0.5"
        assert [d.label for d in ds.dims] == ["slot", "antenna", "sensing_rank"]
        np.testing.assert_array_equal(g["sensing_rank"][()], np.arange(1, r.A_s.rank + 1))
        # the per-slot report was written from V: the powers of the dense V V^H
        np.testing.assert_allclose(g["rate_user_bps_hz"][()][:, 0],
                                   secrecy.rates(sc, r.trajectory_m, r.beam,
                                                 np.asarray(r.A_s))[0], rtol=1e-12)
    sc2, res = results_file.read_results(path)
    got = res[KEY]
    assert isinstance(got.A_s, CovarianceFactor)
    assert got.A_s.V.tobytes() == np.ascontiguousarray(r.A_s.V).tobytes()
    again = results_file.reverify(sc2, res)[KEY]
    assert again.verified and again.objective == r.objective


def test_changed_bytes_in_a_stored_factor_fail_reverification(stored, tmp_path: Path) -> None:
    """A factor scaled on disk (5x the power) reads, but fails the verifier on reading, as a
    dense A_s with changed bytes does."""
    sc, r, path = stored
    bad = _copy(path, tmp_path / "bad.h5")
    with h5py.File(bad, "r+") as f:
        ds = f["solutions/proposed/joint_nlp/A_s_factor"]
        ds[...] = ds[()] * np.sqrt(5.0) + 0.1
    sc2, res = results_file.read_results(bad)
    again = results_file.reverify(sc2, res)[KEY]
    assert not again.verified and "fails the verifier on reading" in again.message
    assert "power constraint violated" in again.message


@pytest.mark.parametrize("damage", ["rank_above_m", "wrong_m", "two_dims", "real", "both"])
def test_a_hostile_factor_is_refused(stored, tmp_path: Path, damage: str) -> None:
    """Wrong shape (R > M, M of another scenario, 2-D), dtype, or both A_s and A_s_factor:
    a ResultsFileError naming the dataset, before anything is read into memory."""
    sc, r, path = stored
    bad = _copy(path, tmp_path / "bad.h5")
    N, M = sc.slots, sc.antennas
    shape = {"rank_above_m": (N, M, M + 1), "wrong_m": (N, M + 1, 2), "two_dims": (N, M),
             "real": r.A_s.V.shape, "both": None}[damage]
    with h5py.File(bad, "r+") as f:
        g = f["solutions/proposed/joint_nlp"]
        if damage == "both":
            g.create_dataset("A_s", data=np.zeros((N, M, M), complex))
        else:
            del g["A_s_factor"]
            g.create_dataset("A_s_factor", shape=shape,
                             dtype=np.float64 if damage == "real" else np.complex128)
    with pytest.raises(ResultsFileError, match="A_s_factor|A_s and"):
        results_file.read_results(bad)


def test_a_dense_file_of_the_old_layout_still_reads(stored, tmp_path: Path) -> None:
    """A file whose design holds the dense A_s at M = 128 (what the code before the factor
    wrote) reads, dense, and re-verifies."""
    sc, r, _ = stored
    dense = dataclasses.replace(r, A_s=np.asarray(r.A_s))
    path = results_file.write_results(tmp_path / "dense.h5", sc, [dense])
    with h5py.File(path) as f:
        assert f["solutions/proposed/joint_nlp/A_s"].shape == (sc.slots, M_BIG, M_BIG)
    sc2, res = results_file.read_results(path)
    assert type(res[KEY].A_s) is np.ndarray
    again = results_file.reverify(sc2, res)[KEY]
    assert again.verified
    np.testing.assert_allclose(again.objective, r.objective, rtol=1e-12)


def test_xarray_reads_the_factor_with_its_own_dimension(stored) -> None:
    import xarray as xr
    sc, r, path = stored
    tree = xr.open_datatree(path, engine="h5netcdf")
    ds = tree["solutions/proposed/joint_nlp"].to_dataset()
    assert ds["A_s_factor"].dims == ("slot", "antenna", "sensing_rank")
    assert "A_s" not in ds
    np.testing.assert_array_equal(ds["A_s_factor"].values, r.A_s.V)
    mem = r.to_xarray()
    assert mem["A_s_factor"].dims == ("slot", "antenna", "sensing_rank") and "A_s" not in mem
    assert mem["A_s_factor"].attrs["units"] == "sqrt(W)"


# --------------------------------------------------------------------------- the readers
def test_warm_start_from_a_factored_file(stored, tmp_path: Path) -> None:
    """``run --warm-start`` of the joint NLP from a factored file starts from the stored
    verified design (re-verified on reading) and keeps at least its value."""
    sc, r, path = stored
    toml = tmp_path / "s.toml"
    toml.write_text(sc.to_toml(), encoding="utf-8")
    out = tmp_path / "warm.h5"
    assert app.main(["run", "--scenario", str(toml), "--method", "joint_nlp", "--schemes",
                     "proposed", "--warm-start", str(path), "--out", str(out), "-q"]) == 0
    _, res = results_file.read_results(out)
    warm = res[KEY]
    assert warm.verified and isinstance(warm.A_s, CovarianceFactor)
    assert warm.stats["warm_start"] == "proposed/joint_nlp"
    assert warm.objective >= r.objective - 1e-9      # 1e-9: the verifier's recomputation


def test_export_reads_a_factored_file(stored, tmp_path: Path) -> None:
    """The CSV of the slots (the report from V) and the netCDF (the factor, real and
    imaginary apart, along sensing_rank) of a factored design."""
    import xarray as xr
    sc, r, path = stored
    out = tmp_path / "out"
    assert app.main(["export", "--results", str(path), "--out", str(out), "--netcdf",
                     "-q"]) == 0
    rows = (out / "design_proposed_joint_nlp.csv").read_text().splitlines()
    head = rows[0].split(",")
    col = head.index("sensing_power_w")
    sens = [float(line.split(",")[col]) for line in rows[1:]]
    np.testing.assert_allclose(sens, np.sum(np.abs(r.A_s.V) ** 2, axis=(1, 2)), rtol=1e-9)
    ds = xr.open_dataset(out / "designs.nc", engine="h5netcdf")
    assert ds["A_s_factor_real"].dims[-2:] == ("antenna", "sensing_rank")
    assert "A_s_real" not in ds
    json.dumps(sorted(ds.data_vars))   # plain names


def test_the_start_is_verified_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """joint_nlp verifies its SDR start once (the method's check is handed to the NLP's
    judge), IPOPT's point once and the reported design once (`finalize`): 3 passes of the
    verifier, not 4, and the same arrays are never checked twice before the report."""
    from nlp_isac.model import verify as verify_module

    seen: list[bytes] = []
    check = verify_module._check

    def counted(sc, rho, b, A, caps, rtol):
        seen.append(np.asarray(rho).tobytes() + np.asarray(b).tobytes()
                    + np.asarray(A).tobytes())
        return check(sc, rho, b, A, caps, rtol)

    monkeypatch.setattr(verify_module, "_check", counted)
    sc = dataclasses.replace(_scenario(4), slots=4)
    r = api.solve(sc, "proposed", "joint_nlp", check=False)
    assert r.verified and r.stats["start_verified"]
    assert len(seen) == 3
    assert len(set(seen[:2])) == 2          # the start, then IPOPT's point


@pytest.mark.parametrize("kind", ["disk", "two_users"])
def test_the_factored_polish_with_disks_and_users_is_the_dense_one(
        monkeypatch: pytest.MonkeyPatch, kind: str) -> None:
    """Above LARGE_M the polish scores its candidates from their factors also with an error
    disk (the worst case from V) and with two users, and returns the factor: the same design
    as the dense scoring (forced by a LARGE_M at M) to round-off."""
    from nlp_isac.methods.joint import polish

    kw = {"disk": {"eavesdropper_error_m": (10.0,)},
          "two_users": {"user_m": ((250.0, 520.0), (600.0, 300.0))}}[kind]
    sc = Scenario(slots=4, antennas=M_BIG, gamma_t=1e-9, gamma_e=1e-3, **kw)  # loose
    rng = np.random.default_rng(5)
    rho = secrecy.straight_trajectory(sc)
    nd = nodes.nodes(sc, rho)
    h = np.moveaxis(nd.h[nd.users], 0, 1)                                 # (N, K, M)
    b = 0.6 * h / np.linalg.norm(h, axis=-1, keepdims=True) / np.sqrt(sc.n_users)
    b = b[:, 0] if sc.n_users == 1 else b
    V = 0.01 * (rng.standard_normal((4, M_BIG, 3)) + 1j * rng.standard_normal((4, M_BIG, 3)))
    b1, A1 = polish.barrier_residue_removed(sc, rho, b, V, caps=True)
    monkeypatch.setattr(polish, "LARGE_M", M_BIG)                     # the dense scoring
    b2, A2 = polish.barrier_residue_removed(sc, rho, b, V, caps=True)
    assert isinstance(A1, CovarianceFactor) and type(A2) is np.ndarray
    np.testing.assert_allclose(b1, b2, rtol=0, atol=1e-13 * np.abs(b2).max())
    np.testing.assert_allclose(np.asarray(A1), A2, rtol=0, atol=1e-13 * np.abs(A2).max())
    assert np.any(b2 != b)                                          # some slot was polished
