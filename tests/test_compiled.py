"""Compiled CasADi functions (`nlp_isac.backends.compiled`): a library is used only when it
gives the SX function's outputs to the bit, a broken or foreign library is never used, a
failed build is not retried, and the joint NLP's solve is the same compiled or not."""

from __future__ import annotations

import shutil
import time

import casadi as ca
import numpy as np
import pytest

from nlp_isac.backends import compiled as C


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """Compilation on, into an empty cache folder, with nothing loaded in this process."""
    monkeypatch.setenv("NLP_ISAC_COMPILE", "1")
    monkeypatch.setenv("NLP_ISAC_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(C, "_LOADED", {})
    monkeypatch.setattr(C, "_STARTED", set())
    return tmp_path


def _function(name: str = "f", power: float = 3.0) -> ca.Function:
    """An SX function whose C code does several roundings (sin, division, sqrt, fmax)."""
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2)
    out = ca.sin(x) * x / (1.0 + x**power) + ca.sqrt(ca.fmax(ca.sum1(ca.vec(y)), 1e-3))
    return ca.Function(name, [x, y], [out, ca.jacobian(out, x) @ ca.vec(y)[:3]])


def _evaluate(f: ca.Function, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    args = [rng.normal(size=(f.size1_in(i), f.size2_in(i))) for i in range(f.n_in())]
    return [np.asarray(v) for v in f.call(args)]


def test_off_returns_the_function_itself(cache, monkeypatch):
    monkeypatch.setenv("NLP_ISAC_COMPILE", "0")
    f = _function()
    assert C.compiled(f, wait=True) is f
    assert not any(cache.iterdir())


def test_a_built_library_gives_the_sx_outputs_to_the_bit(cache):
    f = _function()
    lib = C.compiled(f, wait=True)
    assert lib.class_name() == "External"
    so = C.library_path(f)
    assert so.exists()
    assert not so.with_suffix(".c").exists() and not so.with_suffix(".casadi").exists()
    for seed in range(5):   # other inputs than the build's checks (uniform in [0.5, 1.5])
        for a, b in zip(_evaluate(f, seed), _evaluate(lib, seed), strict=True):
            assert np.array_equal(a, b, equal_nan=True)


def test_another_process_loads_the_cached_library(cache):
    f = _function()
    C.compiled(f, wait=True)
    C._LOADED.clear()                       # as a fresh process: only the file is left
    assert C.compiled(_function()).class_name() == "External"


def test_a_large_function_stays_interpreted(cache, monkeypatch):
    f = _function()
    monkeypatch.setattr(C, "MAX_INSTRUCTIONS", f.n_instructions() - 1)
    assert C.compiled(f, wait=True) is f
    assert not any(cache.iterdir())


def test_the_key_changes_with_the_function(cache):
    assert C.library_path(_function(power=3.0)) != C.library_path(_function(power=2.0))


def test_a_broken_library_is_not_used(cache):
    f = _function()
    so = C.library_path(f)
    so.parent.mkdir(parents=True, exist_ok=True)
    so.write_bytes(b"not a shared library")
    got = C.compiled(f)
    assert got is f


def test_a_foreign_library_under_the_key_is_not_used(cache):
    """A library that loads but computes something else (here: another function's code under
    this function's name and key) fails the check at load."""
    f, other = _function(power=3.0), _function(power=2.0)
    C.compiled(other, wait=True)
    so = C.library_path(f)
    shutil.copy(C.library_path(other), so)
    C._LOADED.clear()
    assert C.compiled(f) is f


def test_a_failed_build_is_recorded_and_not_retried(cache, monkeypatch):
    monkeypatch.setenv("CC", shutil.which("false") or "false")
    f = _function()
    assert C.compiled(f, wait=True) is f
    failed = C.library_path(f).with_suffix(".failed")
    assert "failed" in failed.read_text()
    C._LOADED.clear()
    C._STARTED.clear()
    before = sorted(p.name for p in cache.iterdir())
    assert C.compiled(f) is f
    assert sorted(p.name for p in cache.iterdir()) == before   # no new build started


def test_the_background_build_leaves_the_caller_interpreted_and_the_next_compiled(cache):
    f = _function("g")
    assert C.compiled(f) is f                   # returns at once, the build runs aside
    so = C.library_path(f)
    deadline = time.monotonic() + 120.0
    while not so.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert so.exists(), "the background build did not finish in 120 s"
    C._LOADED.clear()
    assert C.compiled(_function("g")).class_name() == "External"


@pytest.mark.slow
def test_the_joint_nlp_is_the_same_compiled_or_interpreted(cache, monkeypatch):
    """The paper scenario by ``joint_nlp`` (41 IPOPT iterations): the same design to the bit
    with the per-slot derivatives compiled (built first, then a fresh graph) and without."""
    import nlp_isac
    from nlp_isac.core.scenario import paper_scenario
    from nlp_isac.methods.joint import build

    def solve():
        build._graph.cache_clear()
        build._build.cache_clear()
        return nlp_isac.solve(paper_scenario(), method="joint_nlp", scheme="proposed")

    monkeypatch.setenv("NLP_ISAC_COMPILE", "0")
    plain = solve()
    monkeypatch.setenv("NLP_ISAC_COMPILE", "1")
    from nlp_isac.methods.joint import derivatives

    real = derivatives.compiled
    monkeypatch.setattr(derivatives, "compiled", lambda f: real(f, wait=True))
    fast = solve()
    assert C._LOADED and all(v is not None for v in C._LOADED.values())
    assert plain.verified and fast.verified
    assert fast.iterations == plain.iterations
    for name in ("trajectory_m", "b", "A_s"):
        assert np.array_equal(getattr(fast, name), getattr(plain, name))


def test_an_unusable_cache_folder_leaves_the_function_interpreted(cache, monkeypatch):
    blocker = cache / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("NLP_ISAC_CACHE_DIR", str(blocker / "casadi"))
    f = _function()
    assert C.compiled(f, wait=True) is f
    assert blocker.read_text() == "not a folder"
