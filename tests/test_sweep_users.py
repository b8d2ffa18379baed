"""Sweeps with K users per run (``nlp-isac sweep --users K``): the users are drawn by the
sweep's generator, valid (redrawn deterministically when the Scenario refuses them), K is part
of the sweep's meaning (a file of another K does not grow), each user's rate is stored and
checked, and error disks with several users by a method that does not serve them are refused
before anything runs."""

from __future__ import annotations

import json
from pathlib import Path

import fake_sweeps
import h5py
import numpy as np
import pytest
import xarray as xr

from nlp_isac.cli import app
from nlp_isac.core.errors import ResultsFileError, ScenarioError
from nlp_isac.core.scenario import (
    MIN_USER_SEPARATION_M,
    Scenario,
    place_nodes,
    run_positions,
)
from nlp_isac.study import sweep, sweep_file
from nlp_isac.study.data import InstanceResult, SweepConfig

BASE = Scenario(slots=6)
OPTIONS = {"ao": {"max_outer": 2}}


def split_instance(task: sweep.InstanceTask) -> InstanceResult:
    """A stand-in for `solve_instance` (no solver): user k gets (k + 1) / 10 of M + r, the
    rate is their sum."""
    n, K = len(task.schemes), task.scenario.n_users
    users = np.array([[(k + 1) / 10 * (task.scenario.antennas + task.r + i)
                       for k in range(K)] for i in range(n)])
    return fake_sweeps.converged(task, users.sum(axis=1), users)


def test_users_are_drawn_deterministically_by_the_sweep_generator() -> None:
    cfg = SweepConfig(antennas=(2,), runs=5, seed=4, base=BASE, users=3)
    pos = cfg.positions()
    assert pos.shape == (5, 5, 2) and cfg.roles == ("user",) * 3 + ("target", "eavesdropper")
    np.testing.assert_array_equal(pos, SweepConfig(antennas=(3,), runs=5, seed=4, base=BASE,
                                                   users=3).positions())
    assert not np.array_equal(pos, SweepConfig(antennas=(2,), runs=5, seed=5, base=BASE,
                                               users=3).positions())
    for r in range(5):   # the generator's own draw (none needs a redraw here) ...
        np.testing.assert_array_equal(pos[r], run_positions(4, r, users=3))
        sc = cfg.scenario(0, r)
        assert sc.n_users == 3 and np.array_equal(sc.users, pos[r, :3])
    # ... whose user 1, target and eavesdropper are the one-user sweep's
    one = SweepConfig(antennas=(2,), runs=5, seed=4, base=BASE).positions()
    np.testing.assert_array_equal(pos[:, [0, 3, 4]], one)


def test_invalid_users_are_redrawn_deterministically() -> None:
    """In a 3 m x 3 m region three users often fall within 1 m of each other or of the
    eavesdropper: such a run is drawn again (the Scenario's own check), the same way every
    time."""
    tiny = ((0.0, 3.0), (0.0, 3.0))
    cfg = SweepConfig(antennas=(2,), runs=12, seed=2, base=BASE, users=3, region_m=tiny)
    pos = cfg.positions()
    redrawn = 0
    for r in range(cfg.runs):
        raw = run_positions(2, r, tiny, users=3)
        try:
            place_nodes(BASE, raw, users=3)
        except ScenarioError as exc:
            assert exc.field == "user_m"
            redrawn += 1
            assert not np.array_equal(pos[r], raw)
        sc = cfg.scenario(0, r, pos)    # every stored run passes the Scenario's checks
        users, eve = sc.users, sc.eavesdroppers
        gaps = [np.linalg.norm(users[i] - users[k]) for i in range(3) for k in range(i)]
        gaps += [np.linalg.norm(u - eve[0]) for u in users]
        assert min(gaps) >= MIN_USER_SEPARATION_M
    assert redrawn >= 2   # the region does provoke redraws
    np.testing.assert_array_equal(pos, cfg.positions())


def test_sweep_with_two_users_stores_each_users_rate(tmp_path: Path, capsys) -> None:
    """A real (tiny) sweep through the command line: each user's rate is stored, re-verified
    on reading from the stored design, and sums to the (sum) objective; xarray opens it."""
    toml = tmp_path / "tiny.toml"
    toml.write_text(Scenario(slots=4).to_toml(), encoding="utf-8")
    out = tmp_path / "u.h5"
    code = app.main(["sweep", "--antennas", "2", "--runs", "1", "--seed", "3", "--users", "2",
                     "--schemes", "proposed,mrt", "--scenario", str(toml), "--options",
                     json.dumps(OPTIONS), "--out", str(out), "-q"])
    text = capsys.readouterr().out
    assert code == 0 and "2 users (sum objective)" in text
    data = sweep_file.read_sweep(out)
    assert data.config.users == 2 and data.user_rates.shape == (1, 2, 1, 1, 2)
    assert np.isfinite(data.rates).all()
    np.testing.assert_allclose(data.user_rates.sum(axis=-1), data.rates, rtol=1e-12)
    np.testing.assert_array_equal(data.positions_m, data.config.positions())
    with xr.open_dataset(out, group="sweep", engine="h5netcdf") as ds:
        per = ds["user_secrecy_rate_bps_hz"]
        assert per.dims == ("scheme", "antennas", "run", "user") and ds.sizes["user"] == 2
        assert list(ds["role"].values) == ["user", "user", "target", "eavesdropper"]
        np.testing.assert_array_equal(per.values[..., 1], data.user_rates[0, ..., 1])


def test_growing_with_another_number_of_users_is_refused(monkeypatch: pytest.MonkeyPatch,
                                                         tmp_path: Path, capsys) -> None:
    monkeypatch.setattr(sweep, "solve_instance", split_instance)
    cfg = SweepConfig(antennas=(2,), runs=2, seed=1, base=BASE, users=2, options=OPTIONS,
                      schemes=("proposed",))
    out = tmp_path / "g.h5"
    sweep.run_sweep(cfg, out)
    before = out.read_bytes()
    for users in (1, 3):
        with pytest.raises(ResultsFileError, match=f"users: file has 2, asked {users}"):
            sweep.run_sweep(SweepConfig(**{**cfg.__dict__, "users": users}), out)
    assert out.read_bytes() == before
    # the same K grows (one more run, the stored ones kept bit for bit)
    grown = sweep.run_sweep(SweepConfig(**{**cfg.__dict__, "runs": 3}), out)
    np.testing.assert_array_equal(grown.user_rates[..., :2, :],
                                  sweep_file.read_sweep(tmp_path / "g.h5").user_rates[..., :2, :])
    assert grown.user_rates.shape == (1, 1, 1, 3, 2)
    np.testing.assert_array_equal(grown.user_rates[0, 0, 0, 2], [0.1 * 4, 0.2 * 4])
    # through the command line: exit 2, one line naming the difference
    code = app.main(["sweep", "--antennas", "2", "--runs", "2", "--seed", "1", "--users", "4",
                     "--out", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "users: file has 2, asked 4" in err


def test_an_edited_user_rate_is_refused(monkeypatch: pytest.MonkeyPatch,
                                        tmp_path: Path) -> None:
    monkeypatch.setattr(sweep, "solve_instance", split_instance)
    out = tmp_path / "e.h5"
    sweep.run_sweep(SweepConfig(antennas=(2,), runs=1, seed=1, base=BASE, users=2,
                                schemes=("proposed",)), out)
    sweep_file.read_sweep(out)
    with h5py.File(out, "a") as f:
        f["sweep/user_secrecy_rate_bps_hz"][0, 0, 0, 1] += 1e-6
    with pytest.raises(ResultsFileError, match="digest"):
        sweep_file.read_sweep(out)


@pytest.mark.parametrize("value", ["0", "1.5", "65"])
def test_bad_users_flag_is_exit_2_naming_it(value: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "x.h5"
    code = app.main(["sweep", "--antennas", "2", "--runs", "1", "--users", value, "--out",
                     str(out), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "--users" in err[-1] and not out.exists()


def test_error_disks_with_several_users_name_the_joint_nlp(tmp_path: Path, capsys) -> None:
    """Error disks with K >= 2 (feature ``disks_with_users``): a sweep of proposed by
    ``global``, which does not honour them, exits 2 in one line naming the field and the
    methods that serve them, before anything runs."""
    toml = tmp_path / "disk.toml"
    toml.write_text(Scenario(slots=6, eavesdropper_error_m=5.0).to_toml(), encoding="utf-8")
    out = tmp_path / "d.h5"
    for extra in ([], ["--vary", "p_max_w=0.5,1"]):
        code = app.main(["sweep", "--antennas", "2", "--runs", "1", "--users", "2",
                         "--method", "global", "--schemes", "proposed",
                         "--scenario", str(toml), "--out", str(out), *extra])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        assert "eavesdropper_error_m" in err and "disks with users" in err, err
        assert "joint_nlp" in err, err
    assert not out.exists()


def test_export_writes_each_users_rate(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import csv

    monkeypatch.setattr(sweep, "solve_instance", split_instance)
    out = tmp_path / "x.h5"
    sweep.run_sweep(SweepConfig(antennas=(2,), runs=2, seed=1, base=BASE, users=2,
                                schemes=("proposed",)), out)
    assert app.main(["export", "--results", str(out), "--out", str(tmp_path / "csv"),
                     "-q"]) == 0
    with open(tmp_path / "csv" / "sweep_runs.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["user2_secrecy_rate_bps_hz"]) for r in rows] == [0.2 * 2, 0.2 * 3]
    assert [float(r["avg_secrecy_rate_bps_hz"]) for r in rows] == [
        float(r["user1_secrecy_rate_bps_hz"]) + float(r["user2_secrecy_rate_bps_hz"])
        for r in rows]


def test_the_min_objective_pairs_ao_does_not_serve_are_skipped_up_front(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys) -> None:
    """K = 2 under ``objective = "min"``: ao's SDR-based schemes are not applicable before any
    run (stored ``not_applicable`` with the rule's reason, never run into an
    ``infeasible_input``), the others run; with ao alone the sweep exits 2 naming the
    field."""
    from nlp_isac.cli.commands.sweep import skipped

    tasks: list[tuple[int, tuple[str, ...]]] = []

    def stand_in(task: sweep.InstanceTask) -> InstanceResult:
        tasks.append((task.q, tuple(task.schemes)))
        return split_instance(task)

    monkeypatch.setattr(sweep, "solve_instance", stand_in)
    base = BASE.replace(objective="min")
    cfg = SweepConfig(antennas=(2,), runs=2, seed=1, base=base, users=2,
                      methods=("ao", "joint_nlp"),
                      schemes=("proposed", "no_sensing_security", "straight_flight", "mrt"))
    lines = skipped(cfg)
    assert len(lines) == 4, lines
    for scheme in ("proposed", "no_sensing_security", "straight_flight"):
        line = next(ln for ln in lines if ln.startswith(f"ao skips {scheme}:"))
        assert "(asked for by objective)" in line and "joint_nlp" in line
    data = sweep.run_sweep(cfg, tmp_path / "m.h5")
    st = data.statuses[..., 0, :]                 # (Q, S, R) at the one point
    assert not np.isin(data.statuses, ["infeasible_input"]).any()
    assert (st[0, :3] == "not_applicable").all() and (st[1, 3] == "not_applicable").all()
    assert (st[0, 3] == "converged").all() and (st[1, :3] == "converged").all()
    assert {s for q, s in tasks if q == 0} == {("mrt",)}    # ao ran only mrt
    # ao alone: the pairs of the asked schemes it cannot solve are an input error
    toml = tmp_path / "min.toml"
    toml.write_text(base.to_toml(), encoding="utf-8")
    out = tmp_path / "a.h5"
    code = app.main(["sweep", "--antennas", "2", "--runs", "1", "--users", "2", "--method",
                     "ao", "--scenario", str(toml), "--out", str(out), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "objective" in err[0], err
    assert "joint_nlp" in err[0] and not out.exists()
