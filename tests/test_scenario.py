"""Scenario: paper defaults, TOML I/O, and input validation before any solver runs."""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from pathlib import Path

import cvxpy as cp
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import nlp_isac.methods.ao
import nlp_isac.steps.protocol
import nlp_isac.steps.sdr
from nlp_isac.core import schemes as core_schemes
from nlp_isac.core.errors import ECHO_LIMIT, ScenarioError, echo
from nlp_isac.core.scenario import (
    BOUNDS,
    MAX_FILE_BYTES,
    PEAK_SNR_MAX,
    Scenario,
    paper_scenario,
)
from nlp_isac.methods import api
from nlp_isac.planning import initial

REPO = Path(__file__).resolve().parents[1]
DATA_TOML = REPO / "data" / "paper_default.toml"


def package_toml_text() -> str:
    return (importlib.resources.files("nlp_isac") / "data" / "paper_default.toml").read_text(
        encoding="utf-8")


# --------------------------------------------------------------------------- paper defaults
def test_defaults_are_the_papers_settings() -> None:
    """Section "Numerical Results"; beta0 read as -60 dB (NOTES.md)."""
    sc = paper_scenario()
    assert sc == Scenario()
    assert sc.start_m == (300.0, 400.0) and sc.end_m == (300.0, 600.0)
    assert sc.target_m == (250.0, 480.0) and sc.user_m == (250.0, 520.0)
    assert sc.eavesdropper_m == (350.0, 500.0)
    assert sc.altitude_m == 200.0 and sc.duration_s == 12.0 and sc.slots == 24
    assert sc.slot_s == 0.5                     # t_s = 0.5 s
    assert sc.v_max_m_s == 25.0 and sc.v_step_m == 12.5 and sc.max_path_m == 287.5
    assert sc.antennas == 4 and sc.p_max_w == 1.0
    assert sc.gamma_t == 1e-6 and sc.gamma_e == 1e-6
    assert sc.beta0_db == -60.0 and sc.beta0 == pytest.approx(1e-6, rel=1e-12)
    assert sc.noise_dbm == -90.0 and sc.noise_w == pytest.approx(1e-12, rel=1e-12)


@pytest.mark.parametrize("where", ["data", "package"])
def test_default_toml_files_equal_the_defaults(where: str) -> None:
    text = DATA_TOML.read_text(encoding="utf-8") if where == "data" else package_toml_text()
    table = tomllib.loads(text)
    assert set(table) == set(paper_scenario().to_dict())  # every paper field spelled out
    assert Scenario.from_toml_text(text) == paper_scenario()
    for key, value in paper_scenario().to_dict().items():
        assert table[key] == value, key


def test_data_and_package_default_files_agree() -> None:
    assert tomllib.loads(DATA_TOML.read_text(encoding="utf-8")) == tomllib.loads(
        package_toml_text())
    assert Scenario.from_toml(DATA_TOML) == paper_scenario()


# --------------------------------------------------------------------------- TOML round trip
coord = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=1e-9, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def scenarios(draw: st.DrawFn) -> Scenario:
    start = (draw(coord), draw(coord))
    slots = draw(st.integers(2, 200))
    duration = draw(st.floats(1.0, 1e3))
    v_max = draw(st.floats(1.0, 1e3))
    reach = (slots - 1) * v_max * duration / slots
    frac = draw(st.floats(0.0, 0.99))
    end = (start[0] + frac * reach * 0.6, start[1] - frac * reach * 0.7)
    altitude, antennas, p_max = draw(st.floats(1e-3, 1e5)), draw(st.integers(1, 64)), draw(positive)
    noise = draw(st.floats(-200, 50))
    # beta0_db up to the peak-SNR bound (PEAK_SNR_MAX) these fields admit
    top = 10 * math.log10(PEAK_SNR_MAX * 10 ** ((noise - 30) / 10) * altitude ** 2
                          / (p_max * antennas)) - 1e-9
    assume(top >= -200)
    return Scenario(start_m=start, end_m=end, user_m=(draw(coord), draw(coord)),
                    target_m=(draw(coord), draw(coord)),
                    eavesdropper_m=(draw(coord), draw(coord)),
                    altitude_m=altitude, duration_s=duration, slots=slots, v_max_m_s=v_max,
                    antennas=antennas, p_max_w=p_max,
                    beta0_db=draw(st.floats(-200, min(50.0, top))), noise_dbm=noise,
                    gamma_t=draw(positive), gamma_e=draw(positive))


@settings(max_examples=60, deadline=None)
@given(scenarios())
def test_toml_round_trip_is_exact(sc: Scenario) -> None:
    text = sc.to_toml()
    back = Scenario.from_toml_text(text)
    assert back == sc                               # repr-exact floats
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert set(tomllib.loads(text)) == set(sc.to_dict())


def test_toml_file_round_trip(tmp_path: Path) -> None:
    sc = Scenario(user_m=(0.1 + 0.2, 1.0 / 3.0), gamma_t=1e-7 / 3.0, slots=31, antennas=6)
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    assert Scenario.from_toml(path) == sc


def test_partial_toml_takes_paper_values() -> None:
    sc = Scenario.from_toml_text("antennas = 6\nuser_m = [260.0, 530]\n")
    assert sc == paper_scenario().replace(antennas=6, user_m=(260.0, 530.0))
    assert isinstance(sc.user_m[1], float) and isinstance(sc.antennas, int)


# --------------------------------------------------------------------------- bad input
def raises_on(field: str, *contains: str):
    """Context manager: a ScenarioError naming ``field`` (and the texts) in its message."""
    class _Ctx:
        def __enter__(self):
            self._cm = pytest.raises(ScenarioError)
            self.info = self._cm.__enter__()
            return self.info

        def __exit__(self, *exc):
            out = self._cm.__exit__(*exc)
            err = self.info.value
            assert err.field == field, (err.field, str(err))
            assert str(err).startswith(field + ":"), str(err)
            for text in contains:
                assert text in str(err), (text, str(err))
            return out
    return _Ctx()


@pytest.mark.parametrize(("key", "suggestion"), [
    ("slot", "slots"), ("antenna", "antennas"), ("gama_t", "gamma_t"), ("user", "user_m"),
    ("p_max", "p_max_w"), ("eavesdroper_m", "eavesdropper_m"), ("altitude", "altitude_m"),
])
def test_unknown_key_suggests_the_close_key(key: str, suggestion: str) -> None:
    with raises_on(key, f"did you mean '{suggestion}'", "unknown key"):
        Scenario.from_toml_text(f"{key} = 3\n")


def test_unknown_key_names_the_source_and_lists_keys(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("slots = 24\nfoo_bar = 1\n", encoding="utf-8")
    with raises_on("foo_bar", str(path), "valid keys", "gamma_e"):
        Scenario.from_toml(path)


@pytest.mark.parametrize(("text", "field"), [
    ('slots = "24"', "slots"),
    ('altitude_m = "200"', "altitude_m"),
    ('gamma_t = "1e-6"', "gamma_t"),
    ("p_max_w = true", "p_max_w"),
    ("slots = true", "slots"),
    ("antennas = false", "antennas"),
    ("slots = 24.5", "slots"),
    ("antennas = 2.5", "antennas"),
    ("user_m = [250.0]", "user_m"),
    ("user_m = [250.0, 520.0, 0.0]", "user_m"),
    ('user_m = "250, 520"', "user_m"),
    ('target_m = [250.0, "480"]', "target_m"),
    ("eavesdropper_m = [true, 500.0]", "eavesdropper_m"),
    ("start_m = 300.0", "start_m"),
    ("noise_dbm = nan", "noise_dbm"),
    ("beta0_db = -inf", "beta0_db"),
    ("duration_s = inf", "duration_s"),
    ("altitude_m = [200.0]", "altitude_m"),
])
def test_wrong_type_names_the_field(text: str, field: str) -> None:
    with raises_on(field):
        Scenario.from_toml_text(text + "\n")


@pytest.mark.parametrize("text", ["slots = 24.0", "antennas = 4.0"])
def test_integral_float_for_integer_field_is_rejected(text: str) -> None:
    with pytest.raises(ScenarioError):
        Scenario.from_toml_text(text + "\n")


@pytest.mark.parametrize(("changes", "field"), [
    ({"slots": 1}, "slots"), ({"slots": 0}, "slots"), ({"slots": -5}, "slots"),
    ({"antennas": 0}, "antennas"), ({"antennas": -1}, "antennas"),
    ({"p_max_w": 0.0}, "p_max_w"), ({"p_max_w": -1.0}, "p_max_w"),
    ({"altitude_m": 0.0}, "altitude_m"), ({"altitude_m": -200.0}, "altitude_m"),
    ({"duration_s": 0.0}, "duration_s"), ({"duration_s": -12.0}, "duration_s"),
    ({"v_max_m_s": 0.0}, "v_max_m_s"), ({"v_max_m_s": -25.0}, "v_max_m_s"),
    ({"gamma_t": 0.0}, "gamma_t"), ({"gamma_t": -1e-6}, "gamma_t"),
    ({"gamma_e": 0.0}, "gamma_e"), ({"gamma_e": -1e-6}, "gamma_e"),
])
def test_out_of_range_values_name_the_field(changes: dict, field: str) -> None:
    with raises_on(field):
        Scenario(**changes)
    # the same through TOML and through replace()
    key, value = next(iter(changes.items()))
    with raises_on(field):
        Scenario.from_toml_text(f"{key} = {value}\n")
    with raises_on(field):
        paper_scenario().replace(**changes)


def test_end_point_beyond_reach() -> None:
    # paper: (N - 1) V_max = 23 * 12.5 = 287.5 m
    assert Scenario(end_m=(300.0, 687.5)).max_path_m == 287.5         # exactly reachable
    with raises_on("end_m", "287.50 m"):
        Scenario(end_m=(300.0, 687.6))
    with raises_on("end_m"):
        Scenario(slots=8, duration_s=6.0)        # 7 * 0.75 * 25 = 131.25 m < 200 m
    with raises_on("end_m"):
        Scenario.from_toml_text("v_max_m_s = 10.0\n")      # 23 * 5 = 115 m


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with raises_on("--scenario", "cannot read"):
        Scenario.from_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("slots = = 3\n", encoding="utf-8")
    with raises_on(str(bad), "not valid TOML"):
        Scenario.from_toml(bad)


def test_scenario_is_frozen() -> None:
    sc = paper_scenario()
    with pytest.raises(AttributeError):
        sc.slots = 3  # type: ignore[misc]


# --------------------------------------------------------------------------- thresholds
@pytest.fixture
def no_solver(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Make every solver entry point fail loudly; returns the list of attempted calls."""
    calls: list[str] = []

    def forbidden(name: str):
        def fn(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} called before the inputs were checked")
        return fn

    monkeypatch.setattr(nlp_isac.steps.sdr, "optimize_beamforming",
                        forbidden("optimize_beamforming"))
    monkeypatch.setattr(nlp_isac.steps.protocol, "optimize_beamforming",
                        forbidden("optimize_beamforming"))
    monkeypatch.setattr(cp.Problem, "solve", forbidden("cvxpy.Problem.solve"))
    return calls


@pytest.mark.parametrize("scheme", list(core_schemes.SCHEMES))
def test_unreachable_target_floor_is_rejected_before_solving(scheme: str,
                                                             no_solver: list[str]) -> None:
    # gamma_t d_t^2 >= 1e-3 * 200^2 = 40 W > M P_max = 4 W: no beam anywhere
    sc = Scenario(slots=8, gamma_t=1e-3)
    with pytest.raises(ScenarioError) as info:
        api.check_inputs(sc, [scheme])
    assert "gamma_t" in info.value.field
    with pytest.raises(ScenarioError) as info:
        api.solve(sc, scheme)
    assert "gamma_t" in info.value.field
    assert no_solver == []


def test_straight_flight_threshold_checked_on_the_straight_line(no_solver: list[str]) -> None:
    """Gamma_t = 1.2 Gamma_e: where d_t = d_e (y = 490 m on the straight line) Phi_t = Phi_e, so
    the target gain is at most the eavesdropper cap; the straight line passes too close to that
    point, a free trajectory does not have to."""
    sc = Scenario(gamma_t=1.2e-6)
    with pytest.raises(ScenarioError) as info:
        api.check_inputs(sc, ["straight_flight"])
    assert "gamma_t" in info.value.field and "slot" in str(info.value)
    api.check_inputs(sc, ["proposed", "no_sensing_security", "mrt"])   # no error
    # all schemes are checked before the first solve
    with pytest.raises(ScenarioError):
        api.solve_schemes(sc, ["proposed", "straight_flight"])
    assert no_solver == []


def test_sensing_security_makes_thresholds_infeasible(no_solver: list[str]) -> None:
    """gamma_t = 5e-6: at rho_I the best target gain under the eavesdropper cap is ~0.2 W below
    the 0.24 W floor; without (13d) the full M P_max = 4 W is available."""
    sc = Scenario(gamma_t=5e-6)
    for scheme in ("proposed", "straight_flight", "mrt"):
        with pytest.raises(ScenarioError) as info:
            api.check_inputs(sc, [scheme])
        assert "gamma_t" in info.value.field and "gamma_e" in info.value.field
    api.check_inputs(sc, ["no_sensing_security"])
    assert no_solver == []


def test_unknown_scheme_or_method(no_solver: list[str]) -> None:
    sc = Scenario(slots=8)
    with raises_on("--schemes", "propsed"):
        api.check_inputs(sc, ["propsed"])
    with raises_on("--method", "nope"):
        api.check_inputs(sc, ["proposed"], method="nope")
    with raises_on("--method", "'aoo'", "did you mean 'ao'"):  # run's flag, not --methods
        api.check_inputs(sc, ["proposed"], method="aoo")
    with raises_on("--schemes"):
        api.solve(sc, "nope")
    assert no_solver == []


def test_threshold_message_is_readable() -> None:
    with pytest.raises(ScenarioError) as info:
        api.check_inputs(Scenario(gamma_t=1.2e-6), ["straight_flight"])
    text = str(info.value)
    assert "np.float64" not in text
    assert "(300.00, " in text and "gamma_t*d_t^2" in text


# --------------------------------------------------------------------------- hostile input
@pytest.mark.parametrize(("text", "field"), [
    ("slots = 99999999999999999999", "slots"),
    ("slots = 1000001", "slots"),
    ("antennas = 1000001", "antennas"),
    ("p_max_w = 1e300", "p_max_w"),
    ("p_max_w = 1e-10", "p_max_w"),
    ("beta0_db = 1e5", "beta0_db"),
    ("noise_dbm = 1e5", "noise_dbm"),
    ("noise_dbm = -1e5", "noise_dbm"),
    ("gamma_t = 5e-324", "gamma_t"),
    ("gamma_e = 1e300", "gamma_e"),
    ("altitude_m = 1e-4", "altitude_m"),
    ("duration_s = 1e8", "duration_s"),
    ("v_max_m_s = 1e6", "v_max_m_s"),
    ("user_m = [1e7, 500.0]", "user_m"),
    ("eavesdropper_m = [0.0, -1e300]", "eavesdropper_m"),
])
def test_values_outside_the_bounds_name_field_and_range(text: str, field: str) -> None:
    key = text.split(" =")[0]
    lo, hi = BOUNDS["coordinate_m" if key.endswith("_m") and key != "altitude_m" else key]
    with raises_on(field, "outside the supported range", f"[{lo:g}, {hi:g}]"):
        Scenario.from_toml_text(text + "\n")


def test_bounds_are_inclusive_and_the_paper_scenario_is_inside() -> None:
    # each end of these is admitted with another field that keeps the peak SNR in range
    # (PEAK_SNR_MAX): e.g. beta0_db = 50 with noise_dbm = 50
    keep_snr = {"beta0_db": {"noise_dbm": 50.0}, "p_max_w": {"noise_dbm": -80.0},
                "antennas": {"noise_dbm": -80.0}, "altitude_m": {"beta0_db": -200.0},
                "noise_dbm": {"beta0_db": -200.0}}
    for key, (lo, hi) in BOUNDS.items():
        if key == "coordinate_m":
            for v in (lo, hi):
                Scenario(user_m=(v, 0.0), target_m=(0.0, v))
            continue
        if key == "energy_budget_j":  # its low end is below any flight's energy
            Scenario(energy_budget_j=hi)
            continue
        for v in (lo, hi):
            if key in ("slots", "duration_s", "v_max_m_s"):
                continue          # these also move the reachable distance: tested below
            Scenario(**{key: v, **keep_snr.get(key, {})})
    Scenario(slots=BOUNDS["slots"][1])
    Scenario(v_max_m_s=BOUNDS["v_max_m_s"][1])
    Scenario(duration_s=BOUNDS["duration_s"][1])
    with raises_on("end_m"):                     # the low ends: too slow to reach the end
        Scenario(v_max_m_s=BOUNDS["v_max_m_s"][0])


def test_every_bound_is_stated_in_the_docs() -> None:
    page = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    section = page[page.index("## Input bounds"):]
    for key, (lo, hi) in BOUNDS.items():
        assert f"`{key}`" in section, key
        assert f"{lo:g}" in section and f"{hi:g}" in section, key


def test_huge_integer_literals_and_deep_nesting_are_one_line_errors() -> None:
    with raises_on("scenario", "not a valid scenario"):
        Scenario.from_toml_text("slots = " + "9" * 5000 + "\n")
    with raises_on("scenario", "nested too deeply"):
        Scenario.from_toml_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with raises_on("user_m", "[...]") as info:
        Scenario.from_toml_text("user_m = [" + "[" * 300 + "1" + "]" * 300 + ", 2.0]\n")
    assert len(str(info.value)) < 200


def test_echoed_values_are_cut() -> None:
    long = "x" * 10_000
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml_text(f'slots = "{long}"\n')
    assert len(str(info.value)) < 200 and "[...]" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml_text(f"{long} = 1\n")
    assert len(info.value.field) <= 40
    assert echo(12345) == "12345" and len(echo(list(range(10_000)))) == ECHO_LIMIT
    assert echo(10 ** 10_000) == "<int>"              # too long for repr: no exception


def test_point_as_inline_table_suggests_the_list() -> None:
    with raises_on("start_m", "table", "write start_m = [300.0, 400.0]"):
        Scenario.from_toml_text("start_m = {x = 300.0, y = 400.0}\n")
    with raises_on("user_m", "table"):
        Scenario.from_toml_text("user_m = {a = 1, b = 2}\n")


def test_utf8_bom_is_accepted_and_other_encodings_are_one_line_errors(tmp_path: Path) -> None:
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + b"antennas = 6\n")
    assert Scenario.from_toml(bom) == paper_scenario().replace(antennas=6)
    assert Scenario.from_toml_text("\ufeffslots = 8\n").slots == 8
    latin = tmp_path / "latin1.toml"
    latin.write_bytes("# Überflug\nslots = 8\n".encode("latin-1"))
    with raises_on("--scenario", "not UTF-8", "save it as UTF-8"):
        Scenario.from_toml(latin)
    utf16 = tmp_path / "utf16.toml"
    utf16.write_text("slots = 8\n", encoding="utf-16")
    with raises_on("--scenario", "not UTF-8"):
        Scenario.from_toml(utf16)
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (MAX_FILE_BYTES + 10) + b"\n")
    with raises_on("--scenario", "larger than"):
        Scenario.from_toml(big)


@pytest.mark.parametrize(("changes", "field"), [
    ({"slots": 2000}, "slots"), ({"antennas": 2000}, "antennas"),
    ({"slots": 99999}, "slots"), ({"antennas": 1_000_000, "noise_dbm": -80.0}, "antennas"),
])
def test_sizes_are_bounded_by_a_memory_and_time_estimate(changes: dict, field: str,
                                                          no_solver: list[str]) -> None:
    sc = Scenario(**changes)                       # a valid scenario...
    with raises_on(field, "GB of memory", " h, over the limits"):
        initial.check_size(sc)                      # ...too large to solve (checked alone
    with raises_on(field, "GB of memory", " h, over the limits") as info:
        api.check_inputs(sc, ["proposed"])      # first, the DP would need it all)
    assert no_solver == []
    memory, seconds, _ = initial.size_estimate(sc, ("optimized",))   # proposed's path
    assert f"{memory / 1e9:.3g} GB" in str(info.value)
    assert memory > initial.MEMORY_LIMIT_B or seconds > initial.TIME_LIMIT_S


def test_the_size_guard_estimates_the_path_of_the_schemes_asked() -> None:
    """The optimized beams' proxy no longer grows as M^2 per grid point from
    `SUBSPACE_MIN_M` antennas on: 1024 antennas pass for proposed (the estimate: the
    designs' N x M x M arrays, 128 B N M^2 of it), while the MRT scheme's proxy (an M x M
    covariance per grid point) still refuses them, and so does the default (every scheme)."""
    from nlp_isac.steps.closed_forms import SUBSPACE_MIN_M

    sc = Scenario(antennas=1024)
    memory, seconds, field = initial.size_estimate(sc, ("optimized",))
    assert memory <= initial.MEMORY_LIMIT_B and seconds <= initial.TIME_LIMIT_S
    assert memory >= 128.0 * sc.slots * sc.antennas**2   # the designs' arrays are counted
    initial.check_size(sc, ("optimized",))
    for beams in (("mrt",), ("optimized", "mrt"), initial.ALL_BEAMS):
        with raises_on("antennas", "GB of memory"):
            initial.check_size(sc, beams)
    below = Scenario(antennas=SUBSPACE_MIN_M - 1)   # below: the M x M proxy, as measured
    assert initial.size_estimate(below, ("optimized",)) == initial.size_estimate(below)


def test_size_estimate_matches_measured_runs() -> None:
    """Peak RSS of ``nlp-isac run --schemes proposed`` measured on the development machine
    (2026-12-15): (N, M) -> GB. The estimate is within 25 % and lets the paper's sizes pass."""
    measured = {(24, 4): 0.25, (48, 4): 0.48, (96, 4): 1.41, (192, 4): 5.04, (24, 32): 0.79,
                (24, 64): 2.59, (24, 128): 9.80}
    for (N, M), gb in measured.items():
        est = initial.size_estimate(Scenario(slots=N, antennas=M))[0] / 1e9
        assert 0.75 * gb <= est <= 1.35 * gb, (N, M, est, gb)
    for M in (4, 18, 32, 64):
        initial.check_size(Scenario(antennas=M))
    initial.check_size(Scenario(slots=200))


def test_a_peak_snr_beyond_the_admitted_range_is_refused_naming_beta0_db() -> None:
    """beta0 = 50 dB, noise = -200 dBm (each inside its own range) gave NaN rates reported as
    verified: the peak SNR beta0 P M / (sigma^2 H^2) is 10^24 there (paper: 100)."""
    assert paper_scenario().peak_snr == pytest.approx(1e-6 * 1.0 * 4 / (1e-12 * 200.0 ** 2))
    with pytest.raises(ScenarioError) as info:
        paper_scenario().replace(beta0_db=50.0, noise_dbm=-200.0)
    assert info.value.field == "beta0_db"
    assert "240.0 dB, above the admitted 70 dB" in str(info.value)
    assert "beta0_db must be in [-200, -120.00]" in str(info.value)
    # exactly at the bound is admitted (hand value: -60 dB + 50 dB of headroom over 20 dB)
    assert paper_scenario().replace(beta0_db=-10.0).peak_snr == pytest.approx(PEAK_SNR_MAX)
    with pytest.raises(ScenarioError, match="beta0_db"):
        paper_scenario().replace(beta0_db=-9.99)
    with pytest.raises(ScenarioError, match="beta0_db"):  # or through altitude / antennas
        paper_scenario().replace(beta0_db=-20.0, altitude_m=10.0)
