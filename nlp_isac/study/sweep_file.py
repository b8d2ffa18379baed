"""The sweep file (format ``"nlp_isac-sweep"``, version 4): a `SweepData` on disk.

`write_sweep` stores a sweep's settings (`SweepConfig`: seed, methods, runs, options, base
scenario, region, varied fields; the node counts K, T, J as the ``role`` of each ``node``
row) and its outcomes per (method, scheme, point, run) with each verified design,
atomically (`nlp_isac.io.h5.atomic_h5`). Every point axis is a named dimension: each varied
field (or ``point`` with the fields as its coordinates, zipped), then ``antennas``;
``method`` leads when there are several. With K >= 2 users the ``user`` dimension (K) and
each user's rate ``user_secrecy_rate_bps_hz`` (per entry, then ``user``) are stored too;
a one-user file has neither. `read_sweep` reads it back,
checks layout, shapes, values and row digests, and re-verifies every stored design
(`nlp_isac.model.verify.verify`). `check_same_sweep` refuses to grow a file by settings
that would change the meaning of its rows, naming the differences.

Only the sweep driver (`nlp_isac.study.sweep.run_sweep`) writes the file, under
`nlp_isac.io.lock.sweep_lock`, rewriting it whole (why a rewrite and not an append:
docs/design/files.md). Versions 3 (one method, no varied fields, no designs), 2 (no
``role``) and 1 (``schemes`` instead of the ``scheme`` axis, ``region_m`` (2, 2)) are still
read. The full layout: docs/formats.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from nlp_isac.core.errors import ResultsFileError, ScenarioError, echo
from nlp_isac.core.scenario import Scenario
from nlp_isac.core.schemes import SCHEMES
from nlp_isac.io import h5, provenance
from nlp_isac.model.verify import verify
from nlp_isac.study.data import (
    DESIGN_NAMES,
    NO_SOLVE_STATUSES,
    SWEEP_STATUSES,
    SweepConfig,
    SweepData,
)

__all__ = ["SWEEP_FORMAT", "SWEEP_FORMAT_VERSION", "check_same_sweep", "read_sweep",
           "write_sweep"]


#: Root ``format`` attribute of a sweep file.
SWEEP_FORMAT = "nlp_isac-sweep"
#: Root ``format_version`` attribute of the sweep files written by this module (2:
#: ``schemes`` became the ``scheme`` axis, ``region_m`` a flat (4,); 3: one ``node`` row per
#: ground node with its ``role``; 4: varied fields and methods as axes, the designs kept).
SWEEP_FORMAT_VERSION = 4
#: Sweep format versions `read_sweep` reads.
SWEEP_READABLE_VERSIONS = (1, 2, 3, 4)
#: Largest relative difference between a stored rate and the one the verifier recomputes
#: from the stored design on reading.
REVERIFY_RTOL = 1e-9
#: Units of a varied field by its name's suffix (first match), else ``"1"``.
FIELD_UNITS = (("gamma_", "W/m^2"), ("_m_s", "m/s"), ("_kg_m3", "kg/m^3"), ("_m2", "m^2"),
               ("_dbm", "dBm"), ("_db", "dB"), ("_w", "W"), ("_m", "m"), ("_s", "s"),
               ("_j", "J"))
#: Dimensions of the design arrays by name and rank (after the entry's own dimensions).
DESIGN_DIMS = {("trajectory_m", 2): ("slot", "xy"), ("b", 2): ("slot", "antenna"),
               ("b", 3): ("slot", "user", "antenna"),
               ("A_s", 3): ("slot", "antenna", "antenna_col")}
_DESIGN_UNITS = {"trajectory_m": ("m", "horizontal UAV position per slot"),
                 "b": ("W^0.5", "information beam per slot (NaN: padding or no design)"),
                 "A_s": ("W", "sensing covariance per slot (NaN: padding or no design)")}


def field_units(name: str) -> str:
    """The units of a Scenario field, from its name (`FIELD_UNITS`)."""
    for key, unit in FIELD_UNITS:
        if (name.startswith(key) if key.endswith("_") else name.endswith(key)):
            return unit
    return "1"


def _dims(cfg: SweepConfig) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The file dimensions of a per-entry and of a per-instance variable."""
    lead = ("method",) if len(cfg.methods) > 1 else ()
    pts = tuple(name for name, _ in cfg.axes)
    return lead + ("scheme",) + pts + ("run",), lead + pts + ("run",)


def _to_file(cfg: SweepConfig, a: np.ndarray, per_scheme: bool = True) -> np.ndarray:
    """(Q, S, P, R, ...) or (Q, P, R, ...) -> the file's shape (no method axis for one)."""
    n = 2 if per_scheme else 1
    out = a.reshape(a.shape[:n] + cfg.grid_shape + a.shape[n + 1:])
    return out[0] if len(cfg.methods) == 1 else out


def _from_file(cfg: SweepConfig, a: np.ndarray, per_scheme: bool = True) -> np.ndarray:
    """The inverse of `_to_file`."""
    if len(cfg.methods) == 1:
        a = a[None]
    n = 2 if per_scheme else 1
    return a.reshape(a.shape[:n] + (cfg.n_points,) + a.shape[n + len(cfg.grid_shape):])


def write_sweep(path: str | os.PathLike[str], data: SweepData) -> Path:
    """Write a sweep file atomically (see the module docstring for the layout).

    Raises
    ------
    ResultsFileError
        If the file cannot be written.
    """
    target = Path(path)
    cfg = data.config
    data.modified_utc = h5.utc_now()
    written = provenance.provenance()
    with h5.atomic_h5(target) as f:
        f.attrs["format"] = SWEEP_FORMAT
        f.attrs["format_version"] = np.int64(SWEEP_FORMAT_VERSION)
        f.attrs["nlp_isac_version"] = data.nlp_isac_version
        f.attrs["created_utc"] = data.created_utc
        f.attrs["modified_utc"] = data.modified_utc
        # the last write's provenance; the first write's is carried over (a resumed sweep)
        provenance.to_attrs(f.attrs, created=data.created_provenance)
        g = f.create_group("sweep")
        g.attrs["seed"] = np.int64(cfg.seed)
        # one method; several are the ``method`` axis (and joined here)
        g.attrs["method"] = ",".join(cfg.methods)
        g.attrs["runs"] = np.int64(cfg.runs)
        g.attrs["nlp_isac_version"] = data.nlp_isac_version
        g.attrs["options_json"] = cfg.options_json
        g.attrs["base_scenario_toml"] = cfg.base.to_toml()
        # flat (4,): netCDF reads only 1-D attributes
        g.attrs["region_m"] = np.asarray(cfg.region_m, dtype=np.float64).ravel()
        g.attrs["varied_fields"] = ",".join(f for f, _ in cfg.vary)
        g.attrs["zipped"] = np.int8(cfg.zipped)  # 0/1: netCDF has no boolean
        g.attrs["continuation"] = cfg.continuation or ""
        sc = _write_axes(g, cfg)
        _write_values(g, data, sc)
        _write_designs(g, data, sc)
    data.last_provenance = written
    return target


def _write_axes(g: h5py.Group, cfg: SweepConfig) -> dict[str, h5py.Dataset]:
    """The dimension scales: method (several), scheme, the point axes, run, node, xy."""
    names = np.asarray(h5.node_names(cfg.roles), dtype=object)
    sc: dict[str, h5py.Dataset] = {}
    if len(cfg.methods) > 1:
        sc["method"] = h5.axis(g, "method", np.asarray(cfg.methods, dtype=object), "1",
                               "method")
    sc["scheme"] = h5.axis(g, "scheme", np.asarray(cfg.schemes, dtype=object), "1", "scheme")
    kinds = {f: t for f, t in zip(cfg.fields, cfg.point(0).values(), strict=True)}
    for name, values in cfg.axes:
        dtype = np.int64 if name in ("point", "antennas") or isinstance(kinds.get(name), int) \
            else np.float64
        label = {"point": "zipped point of the varied fields",
                 "antennas": "number M of antennas"}.get(name, f"varied Scenario field {name}")
        sc[name] = h5.axis(g, name, np.asarray(values, dtype=dtype),
                           "1" if name in ("point", "antennas") else field_units(name), label)
    sc["run"] = h5.axis(g, "run", np.arange(cfg.runs, dtype=np.int64), "1",
                        "Monte Carlo run (node placement)")
    sc["node"] = h5.axis(g, "node", names, "1", "ground node")
    if cfg.users > 1:
        sc["user"] = h5.axis(g, "user", np.arange(cfg.users, dtype=np.int64), "1",
                             "legitimate user (its row among the user nodes)")
    sc["xy"] = h5.axis(g, "xy", np.array(["x", "y"], dtype=object), "1",
                       "horizontal coordinate")
    if cfg.zipped:  # each field a coordinate along ``point`` (netCDF's ``coordinates``)
        for name, values in cfg.vary:
            h5.variable(g, name, np.asarray(values, dtype=np.int64 if isinstance(
                values[0], int) else np.float64), ("point",), field_units(name),
                f"varied Scenario field {name} at each zipped point", sc)
    return sc


def _write_values(g: h5py.Group, data: SweepData, sc: dict[str, h5py.Dataset]) -> None:
    """Node table, positions, and the per-entry and per-instance values with digests."""
    cfg = data.config
    per, inst = _dims(cfg)
    h5.variable(g, "role", np.asarray(cfg.roles, dtype=object), ("node",), "1",
                "role of the ground node: user, target or eavesdropper", sc, dtype=h5.STR)
    h5.variable(g, "positions_m", np.asarray(data.positions_m, dtype=np.float64),
                ("run", "node", "xy"), "m", "horizontal position of a ground node "
                "(eavesdroppers: estimated)", sc)
    out = [
        h5.variable(g, "avg_secrecy_rate_bps_hz", _to_file(cfg, data.rates.astype(np.float64)),
                    per, "bit/s/Hz", "verified average secrecy rate (NaN: not run or not "
                    "verified)", sc),
        h5.variable(g, "status", _to_file(cfg, data.statuses.astype(object)), per, "1",
                    "status: not_run, infeasible_input, not_applicable, error or the "
                    "solver's", sc, dtype=h5.STR),
        h5.variable(g, "solve_time_s", _to_file(cfg, data.solve_times.astype(np.float64)),
                    per, "s", "solve time of the scheme (NaN: not run)", sc),
        h5.variable(g, "iterations", _to_file(cfg, data.iteration_counts.astype(np.int64)),
                    per, "1", "outer iterations (-1: not run)", sc),
        h5.variable(g, "message", _to_file(cfg, data.messages.astype(object)), per, "1",
                    "why a run failed or was infeasible, or how it stopped short of "
                    "converging", sc, dtype=h5.STR),
        h5.variable(g, "instance_time_s",
                    _to_file(cfg, data.instance_times.astype(np.float64), False), inst, "s",
                    "wall time of the whole instance on its worker (NaN: not run)", sc),
        h5.variable(g, "row_sha256", _to_file(cfg, _rows(cfg, data.row_digests()), False),
                    inst, "1", "sha256 of the instance's inputs and values (checked on "
                    "reading)", sc, dtype=h5.STR)]
    if cfg.users > 1:
        out.append(h5.variable(
            g, "user_secrecy_rate_bps_hz", _to_file(cfg, data.user_rates.astype(np.float64)),
            per + ("user",), "bit/s/Hz", "verified average secrecy rate of each user (NaN: "
            "not run or not verified)", sc))
    if cfg.zipped:
        for ds in out:
            ds.attrs["coordinates"] = " ".join(f for f, _ in cfg.vary)


def _rows(cfg: SweepConfig, rows: np.ndarray) -> np.ndarray:
    """(Q * P, R) -> (Q, P, R)."""
    return rows.reshape(len(cfg.methods), cfg.n_points, -1)


def _write_designs(g: h5py.Group, data: SweepData, sc: dict[str, h5py.Dataset]) -> None:
    """Each verified design, padded with NaN to the largest N and M of the sweep, one chunk
    per entry (compressed; entries without a design take no space); ``has_design``."""
    cfg = data.config
    per, _ = _dims(cfg)
    has = np.zeros(cfg.full_shape, dtype=np.int8)
    for key in data.designs:
        has[key] = 1
    h5.variable(g, "has_design", _to_file(cfg, has), per, "1",
                "1: the entry keeps its verified design (trajectory_m, b, A_s)", sc)
    if not data.designs:
        return
    lead = len(per)
    for name in DESIGN_NAMES:
        arrays = {k: np.asarray(d[name]) for k, d in data.designs.items()}
        ranks = {a.ndim for a in arrays.values()}
        if len(ranks) != 1:
            raise ValueError(f"design {name} has arrays of ranks {sorted(ranks)}")
        rank = ranks.pop()
        tail = tuple(int(n) for n in np.max([a.shape for a in arrays.values()], axis=0))
        dims = DESIGN_DIMS.get((name, rank), tuple(f"{name}_dim{i}" for i in range(rank)))
        for dim, n in zip(dims, tail, strict=True):
            if dim not in sc:
                sc[dim] = h5.axis(g, dim, np.arange(n, dtype=np.int64), "1", dim)
            elif sc[dim].shape[0] != n:
                raise ValueError(f"design {name}: axis {dim} has {sc[dim].shape[0]}, not {n}")
        cplx = any(np.iscomplexobj(a) for a in arrays.values())
        dtype = np.complex128 if cplx else np.float64
        shape = _to_file(cfg, np.empty(cfg.full_shape + (0,) * rank)).shape[:lead] + tail
        ds = g.create_dataset(name, shape=shape, dtype=dtype, chunks=(1,) * lead + tail,
                              compression="gzip", compression_opts=1,
                              fillvalue=dtype(np.nan))
        for (q, s, p, r), a in arrays.items():
            at = _entry_index(cfg, q, s, p, r)
            ds[at + tuple(slice(0, n) for n in a.shape)] = a.astype(dtype)
        for i, dim in enumerate(per + dims):
            ds.dims[i].attach_scale(sc[dim])
            ds.dims[i].label = dim
        ds.attrs["units"], ds.attrs["long_name"] = _DESIGN_UNITS[name]


def _entry_index(cfg: SweepConfig, q: int, s: int, p: int, r: int) -> tuple[int, ...]:
    """Index of entry (q, s, p, r) in a per-entry dataset of the file."""
    lead = (q,) if len(cfg.methods) > 1 else ()
    return lead + (s,) + tuple(int(i) for i in np.unravel_index(p, cfg.grid_shape)) + (r,)


def read_sweep(path: str | os.PathLike[str], *, verify_designs: bool = True) -> SweepData:
    """Read a sweep file, checking its format, layout, values and row digests, and running
    the verifier again on every stored design (``verify_designs``).

    Raises
    ------
    ResultsFileError
        If the file is missing, not HDF5, corrupt, of another format (e.g. a results file),
        has an unexpected layout, an edited row, or a design that fails the verifier or whose
        recomputed rate differs from the stored one; the message names the file and the
        problem.
    """
    p = Path(path)
    with h5.open_h5(p, SWEEP_FORMAT, supported_versions=SWEEP_READABLE_VERSIONS) as f:
        try:
            data = _read_sweep_from(p, f)
        except ResultsFileError:
            raise
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
            raise ResultsFileError(f"{p}: corrupt or unreadable sweep file ({exc})") from exc
    if verify_designs:
        _reverify(p, data)
    return data


def _read_config(p: Path, f: h5py.File, g: h5py.Group) -> SweepConfig:
    """The settings of the file (any readable version)."""
    for name in ("seed", "method", "runs", "options_json", "base_scenario_toml", "region_m"):
        if name not in g.attrs:
            raise ResultsFileError(f"{p}: unexpected layout, /sweep lacks attribute {name!r}")

    def ds(name: str, ndim: int) -> np.ndarray:
        return h5.read_dataset(p, g, name, ndim=ndim)

    version = h5.format_version(f)
    antennas = ds("antennas", 1)
    schemes = tuple(h5.attr_str(s) for s in ds("scheme" if "scheme" in g else "schemes", 1))
    roles = ([h5.attr_str(r) for r in ds("role", 1)] if version >= 3
             else list(h5.PAPER_ROLES))
    T, J = h5.check_roles(f"{p}: /sweep/role", roles)
    K = roles.count("user")
    methods = ((h5.attr_str(m) for m in ds("method", 1)) if "method" in g
               else [h5.attr_str(g.attrs["method"])])
    fields = [x for x in h5.attr_str(g.attrs.get("varied_fields", "")).split(",") if x]
    vary = tuple((name, tuple(v.item() for v in ds(name, 1))) for name in fields)
    try:
        base = Scenario.from_toml_text(h5.attr_str(g.attrs["base_scenario_toml"]),
                                       source=f"{p}:/sweep/base_scenario_toml")
        options = json.loads(h5.attr_str(g.attrs["options_json"]))
        return SweepConfig(antennas=tuple(int(m) for m in antennas), runs=int(g.attrs["runs"]),
                           seed=int(g.attrs["seed"]), schemes=schemes, methods=tuple(methods),
                           base=base, options=options,
                           region_m=np.asarray(g.attrs["region_m"], dtype=float)
                           .reshape(2, 2).tolist(), targets=T, eavesdroppers=J, users=K,
                           vary=vary,
                           zipped=bool(int(g.attrs.get("zipped", 0))),
                           continuation=h5.attr_str(g.attrs.get("continuation", "")) or None)
    except (ScenarioError, json.JSONDecodeError) as exc:
        raise ResultsFileError(f"{p}: invalid sweep settings ({exc})") from exc


def _read_sweep_from(p: Path, f: h5py.File) -> SweepData:
    if "sweep" not in f or not isinstance(f["sweep"], h5py.Group):
        raise ResultsFileError(f"{p}: unexpected layout, group /sweep is missing")
    g = f["sweep"]
    cfg = _read_config(p, f, g)
    _check_config(p, cfg)
    S, P, R = cfg.shape
    per = _to_file(cfg, np.empty(cfg.full_shape, dtype=np.int8)).shape
    inst = _to_file(cfg, np.empty((len(cfg.methods), P, R), dtype=np.int8), False).shape

    def ds(name: str, shape: tuple[int, ...], per_scheme: bool = True) -> np.ndarray:
        # the declared shape is checked before anything is read (bounded allocation)
        return _from_file(cfg, h5.read_dataset(p, g, name, shape=shape), per_scheme)

    def text(name: str) -> np.ndarray:
        return np.vectorize(h5.attr_str, otypes=[object])(ds(name, per))

    K, T, J = cfg.users, cfg.targets, cfg.eavesdroppers
    data = SweepData(
        config=cfg,
        positions_m=h5.read_dataset(p, g, "positions_m", shape=(R, K + T + J, 2)).astype(float),
        rates=ds("avg_secrecy_rate_bps_hz", per).astype(float), statuses=text("status"),
        solve_times=ds("solve_time_s", per).astype(float),
        iteration_counts=ds("iterations", per).astype(np.int64), messages=text("message"),
        instance_times=ds("instance_time_s", inst, False).astype(float),
        created_utc=h5.attr_str(f.attrs.get("created_utc", "")),
        modified_utc=h5.attr_str(f.attrs.get("modified_utc", "")),
        nlp_isac_version=h5.attr_str(g.attrs.get("nlp_isac_version",
                                                 f.attrs.get("nlp_isac_version", ""))),
        created_provenance=provenance.created_from_attrs(f.attrs),
        last_provenance=provenance.from_attrs(f.attrs),
        user_rates=None if K == 1 else ds("user_secrecy_rate_bps_hz", per + (K,)
                                          ).astype(float),
    )
    _check_positions(p, data)
    if "has_design" in g:
        _read_designs(p, g, data, ds("has_design", per).astype(bool))
    _check_sweep_values(p, data)
    if "row_sha256" in g:  # written since the digests were added (older files: values only)
        stored = ds("row_sha256", inst, False).reshape(len(cfg.methods) * P, R)
        _check_digests(p, data, stored, legacy=h5.format_version(f) < 4)
    return data


def _read_designs(p: Path, g: h5py.Group, data: SweepData, has: np.ndarray) -> None:
    """The stored designs of the entries flagged in ``has`` (padding cut off)."""
    if not has.any():
        return
    cfg = data.config
    lead = len(_dims(cfg)[0])
    top_n = max(cfg.point_scenario(i).slots for i in range(cfg.n_points))
    limit = max(top_n, max(cfg.antennas), 2) * 64  # no dimension of a design is larger
    sets = {}
    for name in DESIGN_NAMES:
        dset = h5.dataset(p, g, name)
        want = _to_file(cfg, np.empty(cfg.full_shape, dtype=np.int8)).shape
        if dset.shape[:lead] != want or any(n > limit for n in dset.shape[lead:]):
            raise ResultsFileError(f"{p}: /sweep/{name} has shape {dset.shape}, expected "
                                   f"{want} followed by the design's dimensions")
        sets[name] = dset
    for key in zip(*np.nonzero(has), strict=True):
        q, s, pt, r = (int(i) for i in key)
        at = _entry_index(cfg, q, s, pt, r)
        data.designs[(q, s, pt, r)] = {n: _trim(sets[n][at]) for n in DESIGN_NAMES}


def _trim(a: np.ndarray) -> np.ndarray:
    """``a`` without its NaN padding (trailing all-NaN slices along each axis; a stored
    design is finite)."""
    nan = np.isnan(a)
    idx = []
    for axis in range(a.ndim):
        keep = ~np.all(nan, axis=tuple(i for i in range(a.ndim) if i != axis))
        idx.append(slice(0, int(np.max(np.nonzero(keep)[0], initial=-1)) + 1))
    return np.ascontiguousarray(a[tuple(idx)])


def _reverify(p: Path, data: SweepData) -> None:
    """Every stored design passes the verifier on its point's scenario, and its recomputed
    rate is the stored one (to `REVERIFY_RTOL`)."""
    cfg = data.config
    for (q, s, pt, r), d in sorted(data.designs.items()):
        where = (f"{cfg.methods[q]}/{cfg.schemes[s]} at "
                 + ", ".join(f"{k}={v}" for k, v in cfg.point(pt).items()) + f", run {r}")
        sc = cfg.scenario(pt, r, data.positions_m)
        v = verify(sc, d["trajectory_m"], d["b"], d["A_s"],
                   caps=SCHEMES[cfg.schemes[s]].sensing_security)
        stored = float(data.rates[q, s, pt, r])
        if not v.ok:
            raise ResultsFileError(f"{p}: the stored design of {where} fails the verifier on "
                                   "reading: " + "; ".join(v.reasons[:3]))
        if not abs(v.objective - stored) <= REVERIFY_RTOL * max(1.0, abs(stored)):
            raise ResultsFileError(f"{p}: the stored design of {where} recomputes to "
                                   f"{v.objective!r} bps/Hz, stored {stored!r}")
        if cfg.users > 1:
            users = v.user_secrecy_rate_bps_hz.mean(axis=0)
            kept = data.user_rates[q, s, pt, r]
            if not np.all(np.abs(users - kept) <= REVERIFY_RTOL * np.maximum(1.0,
                                                                           np.abs(kept))):
                raise ResultsFileError(f"{p}: the stored design of {where} recomputes to "
                                       f"user rates {users.tolist()} bps/Hz, stored "
                                       f"{kept.tolist()}")


def _check_digests(p: Path, data: SweepData, stored: np.ndarray, legacy: bool) -> None:
    """Every row's `SweepData.row_digest` equals the stored one (else the row was edited);
    files of versions up to 3 carry `SweepData.legacy_row_digest`."""
    digest = data.legacy_row_digest if legacy else data.row_digest
    cfg = data.config
    K, R = stored.shape
    for k in range(K):
        for r in range(R):
            if h5.attr_str(stored[k, r]) != digest(k, r):
                q, pt = divmod(k, cfg.n_points)
                point = ", ".join(("M" if f == "antennas" else f) + f" = {v}"
                                  for f, v in cfg.point(pt).items())
                method = f"method {cfg.methods[q]}, " if len(cfg.methods) > 1 else ""
                raise ResultsFileError(
                    f"{p}: the row {method}{point}, run {r} does not match its digest "
                    "(/sweep/row_sha256): a value or an input of it was edited; rerun "
                    "that instance or the sweep")


def _check_config(p: Path, cfg: SweepConfig) -> None:
    """Schemes of `SCHEMES` once each, antennas >= 1 once each, methods once each."""
    for scheme in cfg.schemes:
        if scheme not in SCHEMES:
            raise ResultsFileError(f"{p}: /sweep/scheme holds unknown scheme {echo(scheme, 30)}")
    if len(set(cfg.schemes)) != len(cfg.schemes):
        raise ResultsFileError(f"{p}: /sweep/scheme repeats a scheme")
    if len(set(cfg.antennas)) != len(cfg.antennas) or min(cfg.antennas, default=1) < 1:
        raise ResultsFileError(f"{p}: /sweep/antennas repeats an M or holds one below 1")
    if not cfg.methods or len(set(cfg.methods)) != len(cfg.methods):
        raise ResultsFileError(f"{p}: /sweep/method repeats a method or is empty")
    keys = cfg.point_keys()
    if len(set(keys)) != len(keys):
        raise ResultsFileError(f"{p}: the varied fields repeat a point")


def _check_positions(p: Path, data: SweepData) -> None:
    """Positions finite and in the sweep's region."""
    pos = data.positions_m
    (x0, x1), (y0, y1) = data.config.region_m
    if not np.all(np.isfinite(pos)):
        raise ResultsFileError(f"{p}: /sweep/positions_m holds non-finite positions")
    if (np.any(pos[..., 0] < x0) or np.any(pos[..., 0] > x1) or np.any(pos[..., 1] < y0)
            or np.any(pos[..., 1] > y1)):
        raise ResultsFileError(f"{p}: /sweep/positions_m holds positions outside the region "
                               f"{data.config.region_m} m")


def _check_times(p: Path, data: SweepData, solved: np.ndarray) -> None:
    """Times NaN (not run) or finite and >= 0, finite where a design verified; iterations
    >= -1."""
    for name, t in (("solve_time_s", data.solve_times),
                    ("instance_time_s", data.instance_times)):
        if np.any(np.isinf(t)) or np.any(t[np.isfinite(t)] < 0.0):
            raise ResultsFileError(f"{p}: /sweep/{name} holds negative or infinite times")
    if np.any(solved & ~np.isfinite(data.solve_times)):
        raise ResultsFileError(f"{p}: /sweep/solve_time_s is NaN for a verified run")
    if np.any(data.iteration_counts < -1):
        raise ResultsFileError(f"{p}: /sweep/iterations holds values below -1")


def _check_sweep_values(p: Path, data: SweepData) -> None:
    """Statuses from the vocabulary; a rate (finite, >= 0) exactly where a solve verified
    (any solver status but ``failed``), NaN else; a design only there; times
    (`_check_times`)."""
    bad = sorted({str(s) for s in data.statuses.ravel()} - SWEEP_STATUSES)
    if bad:
        raise ResultsFileError(f"{p}: /sweep/status holds unknown values "
                               f"{[echo(b, 30) for b in bad[:3]]}")
    rate = data.rates
    finite = np.isfinite(rate)
    no_solve = np.isin(data.statuses, list(NO_SOLVE_STATUSES))
    users = data.user_rates
    if np.any(np.isfinite(users) != finite[..., None]) or np.any(users[np.isfinite(users)]
                                                                 < 0.0):
        raise ResultsFileError(f"{p}: /sweep/user_secrecy_rate_bps_hz is not a rate >= 0 for "
                               "each user exactly where the entry has one")
    if np.any(finite & no_solve):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz has values for runs that "
                               "were not solved or did not verify")
    if np.any(np.isinf(rate)) or np.any(rate[finite] < 0.0):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz holds negative or "
                               "infinite rates")
    if np.any(~finite & ~no_solve):
        raise ResultsFileError(f"{p}: /sweep/avg_secrecy_rate_bps_hz is NaN for a run whose "
                               "status says it verified")
    if any(no_solve[key] for key in data.designs):
        raise ResultsFileError(f"{p}: /sweep/has_design flags a design for an entry that "
                               "did not verify")
    _check_times(p, data, ~no_solve)


def check_same_sweep(p: Path, have: SweepData, want: SweepConfig, positions: np.ndarray
                     ) -> None:
    """Raise when the sweep ``have`` stored in ``p`` cannot grow into ``want``: settings that
    would change the meaning of its rows (`SweepConfig.meaning_diffs`), or node positions
    that differ on the runs both hold (``positions``: those of ``want``)."""
    diffs = have.config.meaning_diffs(want)
    n = min(len(positions), len(have.positions_m))
    if not diffs and not np.array_equal(have.positions_m[:n], positions[:n]):
        diffs.append("node positions differ (drawn by another numpy version?)")
    if diffs:
        raise ResultsFileError(
            f"{p} holds a different sweep ({'; '.join(diffs)}): growing it would change "
            "the meaning of its stored rows; use another --out or delete the file to start "
            "over")
