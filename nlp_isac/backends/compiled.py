"""Compiled CasADi functions: C code generated for an SX function, built by the C compiler in
a background process, kept in a disk cache and loaded by every later process.

Input: a `casadi.Function` of SX (e.g. one slot's Hessian, `nlp_isac.methods.joint.derivatives`).
Output (`compiled`): the same function from its compiled library when the cache holds one,
else the function itself, and a build of the library starts in the background for the next
process (the first process never waits for the compiler).

Invariants:

* The key of a library is the SHA-256 of the function's serialization, CasADi's version, the
  compiler command and the platform: another function, CasADi or compiler is another file.
* A library enters the cache only after the build process has loaded it and found its outputs
  bit-identical to the SX function's on random inputs (the compiler runs without fast-math
  and without contraction to FMA, so that the C code does the operations of CasADi's virtual
  machine in its order). It is written under a temporary name and renamed: a reader never sees
  a partial file. A failed build leaves a ``.failed`` file, and the function stays
  interpreted.
* A library read back is checked again against the SX function at one random input before
  it is used; a library that disagrees, or does not load, is not used.
* So a solve gives the same output, to the bit, compiled or interpreted.
* A function of more than `MAX_INSTRUCTIONS` instructions is never compiled.

Environment: ``NLP_ISAC_COMPILE=0`` turns compilation off (the test suite does);
``NLP_ISAC_CACHE_DIR`` is the cache folder (default ``$XDG_CACHE_HOME/nlp_isac/casadi``, or
``~/.cache/nlp_isac/casadi``); ``CC`` is the compiler (default ``cc``). Without a compiler
every function stays interpreted.
"""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["CFLAGS", "MAX_INSTRUCTIONS", "build", "cache_dir", "compiled", "enabled",
           "library_path"]

log = logging.getLogger(__name__)

#: Flags of the C compiler: optimized, position-independent, IEEE arithmetic as written (no
#: fast-math, no contraction of a * b + c into one rounding).
CFLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
#: Functions of more instructions stay interpreted: the C compiler's time and memory grow
#: faster than the code (the paper scenario's slot Hessian, 23 000 instructions, compiles in
#: about 11 s and 200 MB; a four-user one of 800 000 held 2.7 GB after two minutes).
MAX_INSTRUCTIONS = 100_000
#: Random inputs on which a build compares the library with the SX function.
BUILD_CHECKS = 3
#: Libraries loaded in this process, by key (None: not usable).
_LOADED: dict[str, ca.Function | None] = {}
#: Keys whose background build this process started.
_STARTED: set[str] = set()
_LOCK = threading.Lock()


def enabled() -> bool:
    """Whether `compiled` may use or build libraries: ``NLP_ISAC_COMPILE`` is not ``0`` and
    the compiler is found."""
    if os.environ.get("NLP_ISAC_COMPILE", "1").strip() in ("0", "", "false", "no"):
        return False
    return shutil.which(_compiler()) is not None


def cache_dir() -> Path:
    """The folder of the compiled libraries (module docstring)."""
    given = os.environ.get("NLP_ISAC_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nlp_isac" / "casadi"


def _compiler() -> str:
    return os.environ.get("CC", "cc")


def _key(f: ca.Function) -> str:
    text = "\n".join([f.serialize(), ca.__version__, _compiler(), *CFLAGS,
                      platform.machine(), platform.system()])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def library_path(f: ca.Function) -> Path:
    """Where the compiled library of ``f`` is (or would be) cached."""
    return cache_dir() / f"{f.name()}_{_key(f)}.so"


def _inputs(f: ca.Function, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.5, 1.5, size=(f.size1_in(i), f.size2_in(i)))
            for i in range(f.n_in())]


def _same(a: ca.Function, b: ca.Function, seed: int) -> bool:
    """Whether a and b give bit-identical outputs at the random inputs of ``seed``."""
    args = _inputs(a, seed)
    out_a, out_b = a.call(args), b.call(args)
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
               for x, y in zip(out_a, out_b, strict=True))


def _load(f: ca.Function, so: Path) -> ca.Function | None:
    """The library ``so`` of ``f`` if it loads and agrees with f at one random input."""
    try:
        lib = ca.external(f.name(), str(so))
        if lib.n_in() != f.n_in() or lib.n_out() != f.n_out() or not _same(f, lib, 0):
            raise ValueError("its outputs differ from the SX function's")
    except Exception as exc:  # noqa: BLE001 - any failure: stay interpreted
        log.warning("compiled library %s not used: %s", so, exc)
        return None
    return lib


def compiled(f: ca.Function, *, wait: bool = False) -> ca.Function:
    """``f``, or its compiled library from the cache (module docstring).

    Parameters
    ----------
    f : casadi.Function
        An SX function.
    wait : bool
        Build the library now, in this process, when the cache has none (tests, warm-up);
        by default the build runs in the background and ``f`` itself is returned.
    """
    if not enabled() or not f.is_a("SXFunction") or f.n_instructions() > MAX_INSTRUCTIONS:
        return f
    so = library_path(f)
    key = so.stem
    with _LOCK:
        if key in _LOADED:
            return _LOADED[key] or f
    if not so.exists() and not so.with_suffix(".failed").exists():
        _start(f, so, wait)
    lib = _load(f, so) if so.exists() else None
    if so.exists() or wait:
        with _LOCK:
            _LOADED[key] = lib
    return lib or f


def _start(f: ca.Function, so: Path, wait: bool) -> None:
    """Write the C code and the SX function beside ``so`` and build the library (module
    docstring): now with ``wait``, else in a detached process (once per process and key)."""
    key = so.stem
    with _LOCK:
        if key in _STARTED and not wait:
            return
        _STARTED.add(key)
    try:
        source, saved = so.with_suffix(".c"), so.with_suffix(".casadi")
        work = so.parent / f".{so.stem}.{os.getpid()}.tmp"     # written here, then renamed
        work.mkdir(parents=True, exist_ok=True)
        cg = ca.CodeGenerator(source.name, {"with_header": False})
        cg.add(f)
        cg.generate(str(work) + os.sep)
        f.save(str(work / saved.name))
        os.replace(work / source.name, source)
        os.replace(work / saved.name, saved)
        work.rmdir()
    except Exception as exc:  # noqa: BLE001 - an unwritable cache: stay interpreted
        log.info("no compiled library for %s (cache not writable?): %s", f.name(), exc)
        return
    if wait:
        build(so)
        return
    try:
        proc = subprocess.Popen([sys.executable, "-m", "nlp_isac.backends.compiled", str(so)],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        log.info("no background build of %s: %s", so.name, exc)
        return
    threading.Thread(target=proc.wait, daemon=True).start()   # reap it when it ends


def build(so: Path) -> bool:
    """Build the library ``so`` from the ``.c`` and ``.casadi`` files beside it: compile to a
    temporary name, load, compare with the SX function on `BUILD_CHECKS` random inputs, and
    rename into place. One build per library at a time (a file lock); a failure leaves a
    ``.failed`` file with the reason (and keeps the sources); once the library is in place,
    the sources are removed. Returns whether the library is in place."""
    from filelock import FileLock, Timeout

    so = Path(so)
    try:
        lock = FileLock(str(so.with_suffix(".lock")), timeout=600)
        lock.acquire()
    except (Timeout, OSError):
        return so.exists()
    tmp = so.with_name(f".{so.name}.{os.getpid()}.tmp")
    inputs = (so.with_suffix(".c"), so.with_suffix(".casadi"))
    try:
        if so.exists():
            return True
        f = ca.Function.load(str(so.with_suffix(".casadi")))
        run = subprocess.run([_compiler(), *CFLAGS, str(so.with_suffix(".c")), "-o", str(tmp)],
                             capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise RuntimeError(f"{_compiler()} failed: {run.stderr.strip()[-2000:]}")
        lib = ca.external(f.name(), str(tmp))
        for seed in range(BUILD_CHECKS):
            if not _same(f, lib, seed):
                raise RuntimeError(f"outputs differ from the SX function's (seed {seed})")
        os.replace(tmp, so)
        return True
    except Exception as exc:  # noqa: BLE001 - recorded, and the function stays interpreted
        so.with_suffix(".failed").write_text(f"{type(exc).__name__}: {exc}\n", encoding="utf-8")
        return False
    finally:
        tmp.unlink(missing_ok=True)
        if so.exists():     # the library is in place: its sources are no longer needed
            for path in inputs:
                path.unlink(missing_ok=True)
        lock.release()


if __name__ == "__main__":   # the background build: python -m nlp_isac.backends.compiled SO
    sys.exit(0 if build(Path(sys.argv[1])) else 1)
