"""Apply one-line mutations to a temporary copy of the project and run the default test suite
on each; report the mutations that survive (the suite still passes).

Each mutation replaces a text that occurs exactly once in the package (``nlp_isac/``) by
another; a mutation whose text is not found exactly once is reported as ``missing`` (the list
needs updating), which also fails the check. For speed the tests named by a mutation run
first (with ``-x``); only when they pass does the whole default suite run (also ``-x``), so a
mutation is "killed" exactly when the default suite fails on it.

Usage::

    python scripts/mutation_check.py              # every mutation
    python scripts/mutation_check.py --list
    python scripts/mutation_check.py --only psd,hermitian
    python scripts/mutation_check.py --check-patterns   # each text found once, tests exist

``--check-patterns`` runs no test: it checks that every mutation's text occurs exactly once
in the package and that the tests it names exist (after code moves, e.g. the layered
layout of issue 22), in seconds.

Exit status 0 when every mutation is killed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Address-space limit of each test run (GB): the suite needs about 2.
MEMORY_LIMIT_GB = 8.0


@dataclass(frozen=True)
class Mutation:
    """Replace ``old`` (unique in the package) by ``new``; ``tests`` run first."""

    name: str
    old: str
    new: str
    tests: tuple[str, ...] = ()


#: The tests of the files and processes (docs/trust.md).
TRUST = "tests/test_trust_files.py::"

MUTATIONS: tuple[Mutation, ...] = (
    # ---- the mutations of issue 11
    Mutation("psd", "if lam_min < -rtol * scale:", "if False:",
             ("tests/test_regressions.py",)),
    Mutation("hermitian", "if herm > rtol * scale:", "if False:",
             ("tests/test_regressions.py",)),
    Mutation("conic-fallback", "if not (joint and self.opts.fallback):", "if True:",
             ("tests/test_regressions.py",)),
    # ---- a slot the conic solver gives up on (issue 21)
    Mutation("slot-retry", "for what, name, options, tightening in tried:",
             "for what, name, options, tightening in tried[:1]:",
             ("tests/test_regressions.py",)),
    Mutation("slot-regularized",
             'CLARABEL_RETRY_OPTIONS: dict[str, Any] = {"static_regularization_constant": 1e-6}',
             "CLARABEL_RETRY_OPTIONS: dict[str, Any] = {}", ("tests/test_beamforming.py",)),
    Mutation("slot-stand-in", "if 0 < len(known) < N:", "if False:",
             ("tests/test_regressions.py",)),
    Mutation("ao-time-limit",
             "if limit is not None and time.perf_counter() - t0 > float(limit):",
             "if False:", ("tests/test_regressions.py",)),
    Mutation("sweep-warm-start", "    r = results.get(spec.relaxes)\n",
             "    r = None\n", ("tests/test_regressions.py", "tests/test_steps.py")),
    Mutation("trust-region-growth", "return min(2.0 * psi, psi_max)", "return psi",
             ("tests/test_regressions.py",)),
    # ---- input bounds and messages
    Mutation("scenario-bounds", "_check_range(name, getattr(self, name))", "pass",
             ("tests/test_scenario.py",)),
    Mutation("coordinate-bounds",
             '            for value in getattr(self, name):\n'
             '                _check_range("coordinate_m", value, name)',
             "            for value in getattr(self, name):\n                pass",
             ("tests/test_scenario.py",)),
    Mutation("size-estimate", "if memory <= MEMORY_LIMIT_B and seconds <= TIME_LIMIT_S:",
             "if True:", ("tests/test_scenario.py",)),
    Mutation("utf8-bom", 'text = text.removeprefix("\\ufeff")', "text = text",
             ("tests/test_scenario.py",)),
    Mutation("echo-cut", "return text if len(text) <= limit else", "return text if True else",
             ("tests/test_scenario.py",)),
    Mutation("distinct-digits", "if sa != sb or a == b:", "if True:",
             ("tests/test_initial.py",)),
    Mutation("inline-table", "if isinstance(value, Mapping):", "if False:",
             ("tests/test_scenario.py", "tests/test_cli.py")),
    Mutation("solver-file-options", "walk(options, \"\")", "pass",
             ("tests/test_cli.py", "tests/test_regressions.py")),
    # ---- data loss (items 1-3)
    Mutation("out-foreign-file", "if have != fmt:", "if False:", ("tests/test_outputs.py",)),
    Mutation("out-needs-force", "elif not force:", "elif False:", ("tests/test_outputs.py",)),
    Mutation("out-is-input", "and os.path.samefile(real, inp):", "and False:",
             ("tests/test_outputs.py",)),
    Mutation("out-folder-first", "if not real.parent.is_dir():", "if False:",
             ("tests/test_outputs.py",)),
    Mutation("enospc-temp-removed", "                tmp.unlink()\n    _fsync(target.parent)",
             "                pass\n    _fsync(target.parent)",
             ("tests/test_storage.py", "tests/test_outputs.py")),
    Mutation("enospc-true-count", 'raise OutputWriteError(f"{exc}; {self.stored}/{self.total}',
             'raise OutputWriteError(f"{exc}; {int(data.finished().sum())}/{self.total}',
             ("tests/test_outputs.py",)),
    # ---- processes (items 4-6)
    Mutation("worker-watchdog", "        watch_parent(parent_pid)", "        pass",
             ("tests/test_processes.py",)),
    Mutation("sigterm-handler", "old = signal.signal(signal.SIGTERM, handler)",
             "old = signal.getsignal(signal.SIGTERM)", ("tests/test_processes.py",)),
    Mutation("dask-workers-block-sigint",
             "    with _sigint_blocked():       # entered first",
             "    with contextlib.nullcontext():       # entered first",
             ("tests/test_processes.py",)),
    Mutation("compare-deferred-interrupts",
             "local_process_pool(workers) as pool, deferred_interrupts() as interrupts:",
             "local_process_pool(workers) as pool, deferred_interrupts(False) as interrupts:",
             ("tests/test_processes.py",)),
    Mutation("sweep-deferred-interrupts",
             "with deferred_interrupts(active=not isinstance(ex, InProcessExecutor))",
             "with deferred_interrupts(active=False)", ("tests/test_processes.py",)),
    Mutation("scheduler-address", "if m is None or not 0 < int(m.group(3)) < 65536:",
             "if False:", ("tests/test_processes.py",)),
    Mutation("scheduler-refused", "except ConnectionRefusedError:",
             "except ZeroDivisionError:", ("tests/test_processes.py",)),
    Mutation("scheduler-bounded-wait", "thread.join(left + 2.0)", "thread.join()",
             ("tests/test_processes.py",)),
    # ---- files read back (item 7)
    Mutation("read-shapes", "ok = ds.ndim == 1 if want is None else ds.shape == want",
             "ok = True", ("tests/test_outputs.py",)),
    Mutation("reverify-on-read", "res = results_file.reverify(sc, stored)", "res = stored",
             ("tests/test_outputs.py",)),
    Mutation("external-links", "if isinstance(link, h5py.ExternalLink):", "if False:",
             ("tests/test_outputs.py",)),
    Mutation("sweep-status-vocabulary",
             "bad = sorted({str(s) for s in data.statuses.ravel()} - SWEEP_STATUSES)",
             "bad = []", ("tests/test_outputs.py",)),
    Mutation("no-partial-output", "shutil.rmtree(stage, ignore_errors=True)", "pass",
             ("tests/test_outputs.py",)),
    # ---- flags and the lock (items 8, bounds, 9)
    Mutation("dpi-bounds", "if not lo <= args.dpi <= hi:", "if False:",
             ("tests/test_outputs.py",)),
    Mutation("seed-bounds", "if not 0 <= self.seed <= MAX_SEED:", "if self.seed < 0:",
             ("tests/test_cli.py",)),
    Mutation("runs-bounds", "if self.runs > MAX_RUNS:", "if False:", ("tests/test_cli.py",)),
    Mutation("workers-cap", "if requested > cap:", "if False:", ("tests/test_processes.py",)),
    Mutation("symlink-stays-link", "        target = target.resolve()", "        target = target",
             ("tests/test_storage.py", "tests/test_outputs.py")),
    Mutation("lock-resolved-path", "real = target.resolve()", "real = target",
             ("tests/test_outputs.py",)),
    Mutation("lock-file-removed", "lock_path.unlink()", "pass", ("tests/test_outputs.py",)),
    # ---- the global method (issue 7)
    Mutation("dual-bound", "bound = bound + np.minimum(lam, 0.0) * tm", "bound = bound + 0.0 * tm",
             ("tests/test_globalopt.py::test_dual_bound_is_valid_for_any_dual_point",)),
    Mutation("left-extension", "delta = np.minimum(ext.z_xi + np.sum(s, axis=1), cone)",
             "delta = ext.z_xi + np.sum(s, axis=1)",
             ("tests/test_globalopt.py::test_left_extension_keeps_the_shifted_slacks_feasible",)),
    Mutation("dp-disk", "return [int(np.floor(np.sqrt(max(radius**2 - k**2, 0.0)) + _TOL)) for",
             "return [int(np.floor(np.sqrt(max(radius**2 - k**2, 0.0)) + _TOL)) + 1 for",
             ("tests/test_globalopt.py::test_disk_max_matches_brute_force",)),
    Mutation("cosine-remainder", "rem = L * 0.5 * width / (n - 1) / M", "rem = 0.0 * width",
             ("tests/test_globalopt.py::test_aligned_transport_carries_every_design_of_the_cell",)),
    Mutation("aligned-kappa",
             "return c0, np.maximum(np.maximum((1.0 + c_hi) / (1.0 + c0), second), 1.0)",
             "return c0, np.ones_like(c0)",
             ("tests/test_globalopt.py::test_aligned_transport_carries_every_design_of_the_cell",)),
    # ---- issue 7, this session: the real 2 x 2 IPM path, the tail cut, the per-slot cell DP
    Mutation("eigen-2x2-min", "return 0.5 * (a + d) - np.hypot(0.5 * (a - d), b)",
             "return 0.5 * (a + d) - np.abs(0.5 * (a - d))",
             ("tests/test_globalopt.py::test_closed_form_eigen_of_real_2x2_blocks_matches_"
              "lapack",)),
    Mutation("eigen-2x2-vectors", "V[:, 0, 0], V[:, 1, 0] = -s, c",
             "V[:, 0, 0], V[:, 1, 0] = s, c",
             ("tests/test_globalopt.py::test_closed_form_eigen_of_real_2x2_blocks_matches_"
              "lapack",)),
    Mutation("tail-cut", "            keep[:] = False\n", "            pass\n",
             ("tests/test_globalopt.py::test_tail_cut_keeps_every_dual_bound_valid",)),
    Mutation("cell-dp-backtrack", "        cand = src[dst == k]", "        cand = dst[src == k]",
             ("tests/test_globalopt.py::test_cell_dp_matches_brute_force_over_cell_sequences",)),
    Mutation("cell-dp-live-slots", "        masks &= np.asarray(alive, bool)", "        pass",
             ("tests/test_globalopt.py::test_cell_dp_matches_brute_force_over_cell_sequences",)),
    Mutation("step-links-gap",
             "    gap = np.maximum(np.abs(ca[i] - cb[j]) - (ha[i] + hb[j])[:, None], 0.0)",
             "    gap = np.abs(ca[i] - cb[j])",
             ("tests/test_globalopt.py::test_cell_dp_matches_brute_force_over_cell_sequences",)),
    # ---- issue 7: the pixel DP, the bound's last step
    Mutation("pixel-footprint-rim", "    return (1 + np.floor(room)).astype(int)",
             "    return np.floor(room).astype(int)",
             ("tests/test_pixels.py::test_pixel_footprint_is_the_pixel_pairs_at_most_V_apart",)),
    Mutation("pixel-paint-max", "np.maximum.at(flat, idx.ravel(), np.repeat(upper[g], kx * ky))",
             "flat[idx.ravel()] = np.repeat(upper[g], kx * ky)",
             ("tests/test_pixels.py::test_pixel_bound_bounds_every_flyable_trajectory",)),
    Mutation("pixel-box-cover", "    hi_i = np.ceil(hi - 1e-9).astype(np.int64)",
             "    hi_i = np.floor(hi - 1e-9).astype(np.int64)",
             ("tests/test_pixels.py::test_pixel_bound_bounds_every_flyable_trajectory",)),
    Mutation("pixel-rounding-slack", "_TOL = 3e-9", "_TOL = 1e-12",
             ("tests/test_pixels.py::test_a_cell_edge_a_rounding_away_from_a_pixel_edge_is_"
              "still_reached",)),
    Mutation("pixel-pass-kept", "    if px_bound < bound:", "    if False:",
             ("tests/test_pixels.py::test_branch_and_bound_ends_with_a_tighter_pixel_dp",)),
    Mutation("bound-stops-on-work", "    cap = (math.inf if opts.time_limit_s is None",
             "    cap = (time.perf_counter() + 15.0 if opts.time_limit_s is None",
             ("tests/test_globalopt.py::test_the_default_budget_reads_no_clock",)),
    Mutation("footprint-lower-rows", "            np.maximum(out[k:], m[:Y - k], out=out[k:])",
             "            pass",
             ("tests/test_pixels.py::test_footprint_max_matches_brute_force",)),
    # ---- several nodes, error disks and the energy budget (issue 9)
    Mutation("disk-dmin-clamp",
             "return np.sqrt(np.maximum(delta - r, 0.0) ** 2 + D2), np.sqrt((delta + r) ** 2 + D2)",
             "return np.sqrt((delta - r) ** 2 + D2), np.sqrt((delta + r) ** 2 + D2)",
             ("tests/test_nodes.py::test_hand_computed_interval_of_a_disk_containing_the_ground_point",)),
    Mutation("cap-between-samples", "return np.maximum(fa, fb) + h * h / 8.0 * curv",
             "return np.maximum(fa, fb)",
             ("tests/test_nodes.py::test_between_sample_bounds_hold_against_dense_sampling",)),
    Mutation("sinr-between-samples", "top + h2 * (C_b[n] + np.abs(lam) * curv_den)",
             "top + 0.0 * (C_b[n] + np.abs(lam) * curv_den)",
             ("tests/test_nodes.py::test_first_pass_bounds_hold_where_the_beam_peaks_between_"
              "samples",)),
    Mutation("floor-correction", "bound.value = bound.value + sign * np.where(fix, err, 0.0)",
             "bound.value = bound.value + 0.0 * np.where(fix, err, 0.0)",
             ("tests/test_trajectory.py::test_second_order_correction_steps_back_inside_a_"
              "curved_floor",)),
    Mutation("induced-power", "induced = ops.sqrt(1.0 / (ops.sqrt(1.0 + a**2) + a))",
             "induced = ops.sqrt(1.0 / (ops.sqrt(1.0 + a**2) + 2.0 * a))",
             ("tests/test_nodes.py::test_propulsion_power_by_hand",)),
    Mutation("budget-refusal", "    if sc.energy_budget_j < need:", "    if False:",
             ("tests/test_nodes.py::test_a_budget_below_the_least_energy_is_refused",)),
    Mutation("knife-edge-ratio", "return np.any(inside & tight[:, :, None] & disk, axis=(0, 1))",
             "return np.any(inside & disk, axis=(0, 1))",
             ("tests/test_nodes.py::test_knife_edge_where_a_target_distance_is_in_a_disk_interval",)),
    Mutation("feature-refusal", "    if not lacking:\n        return",
             "    if True:\n        return",
             ("tests/test_nodes.py::test_a_method_without_a_feature_refuses_before_any_solve",)),
    Mutation("worst-eavesdropper",
             "return v.rate_u[0], np.max(v.rate_e, axis=0)",
             "return v.rate_u[0], v.rate_e[0]",
             ("tests/test_nodes.py::test_worst_eavesdropper_is_the_max_over_eavesdroppers_"
              "and_targets_all_count",)),
    # ---- issue 9, last session: trigonometric disk rows, batched worst case, one row
    # generator, the knife-edge refusal
    Mutation("trig-gain-sign",
             "return t_re[0] + 2.0 * (ca.dot(t_re[1:], c[1:]) - ca.dot(t_im[1:], s[1:]))",
             "return t_re[0] + 2.0 * (ca.dot(t_re[1:], c[1:]) + ca.dot(t_im[1:], s[1:]))",
             ("tests/test_nodes_nlp.py::test_disk_rows_match_numpy_at_the_sample_distances",)),
    Mutation("diagonal-sum-conjugate",
             "im.append(ca.sum1(ca.sum2(a_im * c_re - a_re * c_im)))",
             "im.append(ca.sum1(ca.sum2(a_re * c_im - a_im * c_re)))",
             ("tests/test_nodes_nlp.py::test_disk_rows_match_numpy_at_the_sample_distances",)),
    Mutation("settled-pieces-bound", "np.maximum.at(upper, owner[~keep], ubd[~keep])",
             "np.maximum.at(upper, owner[:0], ubd[:0])",
             ("tests/test_nodes.py::test_between_sample_bounds_hold_against_dense_sampling",)),
    Mutation("refined-best", "win = first[fq[first] > best[owner[first]]]",
             "win = first[:0]",
             ("tests/test_nodes.py::test_between_sample_bounds_hold_against_dense_sampling",)),
    Mutation("global-rows", "nd = nodes.nodes(sc, points, disk_samples)",
             "nd = nodes.nodes(sc, points)",
             ("tests/test_nodes.py::test_one_row_generator_serves_the_nodes_the_sdr_and_the_"
              "global_method",)),
    Mutation("band-refusal", "            _refuse_bands(sc, beam)",
             "            pass",
             ("tests/test_nodes.py::test_a_disk_whose_band_no_flight_avoids_is_refused",)),
    Mutation("relaxed-bound", "max_rounds=25, margin=-VERIFY_RTOL,", "max_rounds=25, margin=1e-3,",
             ("tests/test_globalopt.py::test_bounds_hold_for_designs_the_verifier_accepts",)),
    Mutation("size-guard-mrt-path", 'if "mrt" in set(beams) or M < SUBSPACE_MIN_M:',
             "if M < SUBSPACE_MIN_M:",
             ("tests/test_scenario.py::test_the_size_guard_estimates_the_path_of_the_schemes_asked",)),
    Mutation("proxy-subspace", "if M >= SUBSPACE_MIN_M and 1 + len(w) < M:", "if False:",
             ("tests/test_initial.py::"
              "test_the_proxy_beam_at_many_antennas_is_the_full_pencil_in_the_channels_span",)),
    Mutation("methods-rank-order",
             "return dict(sorted(_METHODS.items(), key=lambda kv: (kv[1].rank, kv[0])))",
             "return dict(_METHODS)",
             ("tests/test_layers.py::test_methods_keep_their_order_whatever_the_import_order",)),
    Mutation("dask-scheduler-free-port", "scheduler_kwargs=dict(LOCAL_SCHEDULER_KWARGS))",
             "scheduler_kwargs=None)",
             ("tests/test_processes.py::test_ctrl_c_at_a_racy_moment_of_a_local_dask_sweep",)),
    Mutation("pool-start-sigint-blocked",
             "        with _sigint_blocked():\n            super()._spawn_process()",
             "        with contextlib.nullcontext():\n            super()._spawn_process()",
             ("tests/test_processes.py::test_ctrl_c_inside_a_wait_of_compare_with_workers",)),
    Mutation("as-completed-deferred", "            done = self.wait_first(pending, poll_s)\n",
             "            done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)\n",
             ("tests/test_processes.py::test_as_completed_of_a_pool_survives_a_ctrl_c_inside_"
              "a_wait",)),
    # ---- issue 8: the joint NLP in the steering subspace
    Mutation("coincidence-rebuild", "if not rebuilt and parameters is None and _on_coincidence(",
             "if False and _on_coincidence(",
             ("tests/test_subspace.py::test_a_point_on_a_coincidence_is_rebuilt_not_dropped",)),
    Mutation("basis-floor", "BASIS_RTOL = 1e-10", "BASIS_RTOL = 1e-8",
             ("tests/test_subspace.py::test_a_near_coincidence_keeps_its_direction",)),
    Mutation("auto-span", 'return "subspace" if int(n_steering) < int(M) else "full"',
             'return "subspace" if int(M) > 4 else "full"',
             ("tests/test_subspace.py::test_auto_parameterization",)),
    Mutation("barrier-residue",
             '            if (self.parameterization in ("subspace", "tangent") and '
             'np.all(np.isfinite(V))',
             "            if (False",
             ("tests/test_subspace.py::test_subspace_and_full_optima_agree_from_the_same_start",)),
    Mutation("barrier-residue-margins",
             "take = (np.all(marg >= floor, axis=0) & np.all(per >= best, axis=0)",
             "take = (np.all(per >= best, axis=0)",
             ("tests/test_subspace.py::test_barrier_residue_goes_back_to_the_beam",)),
    Mutation("barrier-residue-power",
             "        bx = b * gain.reshape((-1,) + (1,) * (b.ndim - 1))\n", "        bx = b\n",
             ("tests/test_subspace.py::test_barrier_residue_goes_back_to_the_beam",)),
    Mutation("stall-stop", '    if int(opts.stall_iterations) > 0:',
             '    if False:',
             ("tests/test_joint_nlp.py::test_stall_stop_fires_only_in_the_last_barrier_stage",)),
    Mutation("stall-stop-last-stage", '"acceptable_compl_inf_tol": 10.0 * tol',
             '"acceptable_compl_inf_tol": 1e-2',
             ("tests/test_joint_nlp.py::test_stall_stop_fires_only_in_the_last_barrier_stage",)),
    Mutation("sweep-stopped-message", "if res.verified and res.status is Status.CONVERGED",
             "if res.verified", ("tests/test_sweep.py::test_a_verified_run_that_stopped_short_"
                                 "says_how",)),
    # ---- issue 21: results that hold across solver releases
    # ---- issue 22: a scheme added to SCHEMES later is one of every method's that takes them all
    Mutation("every-scheme-lazy", "else _every_scheme if schemes is SCHEMES else None",
             "else _named(frozenset(SCHEMES)) if schemes is SCHEMES else None",
             ("tests/test_plugins.py::test_a_new_scheme_by_its_fields_alone_is_solved",)),
    Mutation("f-capped", "    f = np.minimum(f, f_up)\n", "    pass\n",
             ("tests/test_globalopt.py::test_f_matches_cvxpy_and_upper_is_a_bound",)),
    Mutation("edge-slack", "max_rounds=EDGE_ROUNDS, margin=EDGE_MARGIN, slack=EDGE_SLACK,",
             "max_rounds=EDGE_ROUNDS, margin=EDGE_MARGIN, slack=None,",
             ("tests/test_globalopt.py::test_straight_flight_through_a_target_in_a_disk_band_is_"
              "verified",)),
    Mutation("edge-stationary",
             "stat = d_t[idx][:, ti] if len(ti) else None", "stat = None",
             ("tests/test_globalopt.py::test_straight_flight_through_a_target_in_a_disk_band_is_"
              "verified",)),
    Mutation("edge-known", "stuck = np.flatnonzero(~np.isfinite(lower) & edge_ok)",
             "stuck = np.flatnonzero(~np.isfinite(lower) & edge_ok & opt.feasible)",
             ("tests/test_globalopt.py::test_a_floor_met_only_at_equality_by_a_known_"
              "eavesdropper_gets_a_design",)),
    # ---- what reaches a solver (issue 23)
    Mutation("ipopt-no-optfile", 'options = {**dict(key), "option_file_name": ""}',
             "options = dict(key)",
             ("tests/test_solver_doors.py::test_ipopt_reads_no_options_file_of_the_working_"
              "directory",)),
    Mutation("raw-options-checked", "    check_raw_solver_options(out)\n    return out",
             "    return out",
             ("tests/test_solver_doors.py::test_cvxpy_keywords_pass_only_from_the_allow_list",
              "tests/test_solver_doors.py::test_bad_raw_options_exit_2_before_any_solve")),
    Mutation("allow-range", "if below or v > self.high:", "if False:",
             ("tests/test_solver_doors.py::test_raw_ipopt_options_pass_only_from_the_allow_"
              "list",)),
    Mutation("allow-names", "rule = table.get(name) if isinstance(name, str) else None",
             "rule = table.get(name, Num()) if isinstance(name, str) else None",
             ("tests/test_solver_doors.py::test_raw_ipopt_options_pass_only_from_the_allow_"
              "list",)),
    Mutation("verify-non-finite",
             "reasons += _non_finite(mg, worst, rs, caps, sc.energy_budget_j is not None)",
             "pass",
             ("tests/test_numbers.py::test_the_verifier_refuses_a_nan_rate_inside_its_psd_"
              "tolerance",)),
    Mutation("peak-snr", "if self.peak_snr <= PEAK_SNR_MAX:", "if True:",
             ("tests/test_scenario.py::test_a_peak_snr_beyond_the_admitted_range_is_refused_"
              "naming_beta0_db",)),
    Mutation("reproduce-reverify",
             "stored = results_file.reverify(stored_sc, read)  # no stored flag or number "
             "trusted", "stored = read",
             ("tests/test_storage.py::test_reproduce_reverifies_a_stored_paper_file",)),
    Mutation("append-reverify", "kept if checked.verified == kept.verified else checked",
             "kept", ("tests/test_storage.py::test_append_keeps_a_tampered_design_only_as_"
                      "failed",)),
    Mutation("sweep-digest", "if h5.attr_str(stored[k, r]) != digest(k, r):",
             "if False:", ("tests/test_sweep_values.py",)),
    Mutation("sweep-verified-rate", "if np.any(~finite & ~no_solve):", "if False:",
             ("tests/test_sweep_values.py",)),
    Mutation("sweep-schemes", "if scheme not in SCHEMES:", "if False:",
             ("tests/test_sweep_values.py",)),
    # ---- files and processes: nothing lost, nothing false (docs/trust.md)
    Mutation("list-bound", "if len(values) > MAX_LIST_VALUES:", "if False:",
             (TRUST + "test_a_huge_antenna_list_is_refused_at_once",)),
    Mutation("output-not-ours", "if not force and not is_ours(target):", "if False:",
             (TRUST + "test_a_users_file_in_the_output_folder_is_kept",)),
    Mutation("output-is-input", "if inp.exists() and os.path.samefile(target, inp):",
             "if False:", (TRUST + "test_export_never_overwrites_its_input_even_with_force",)),
    Mutation("temp-removed-on-interrupt",
             "behind\n        if not done:", "behind\n        if False:",
             (TRUST + "test_an_interrupted_write_leaves_no_temporary_file",)),
    Mutation("figure-staged", "fig.savefig(tmp, dpi=dpi, format=fmt)",
             "fig.savefig(path, dpi=dpi, format=fmt)",
             (TRUST + "test_an_interrupted_figure_leaves_no_partial_file",)),
    Mutation("stale-staging", "        files.remove_stale_staging(out)\n", "        pass\n",
             (TRUST + "test_a_killed_writers_staging_folder_is_removed_by_the_next_run",)),
    Mutation("declared-size", "if shape is None and (ds.size or 0) > max_elements:",
             "if False:", (TRUST + "test_a_huge_declared_sweep_array_is_refused_before_reading",)),
    Mutation("history-size", "if want is None and ok and ds.size > MAX_HISTORY:", "if False:",
             (TRUST + "test_a_huge_declared_history_is_refused_before_reading",)),
    Mutation("input-regular", "if not stat.S_ISREG(mode):", "if False:",
             (TRUST + "test_a_fifo_as_input_is_refused_not_waited_on",)),
    Mutation("append-lock",
             'with lock.file_lock(target, wait_s=LOCK_WAIT_S, what="writer of this results file"):',
             "with open(os.devnull):",
             (TRUST + "test_two_concurrent_appends_keep_both_designs",)),
    Mutation("keep-verified", "if merge and keep_verified:", "if False:",
             (TRUST + "test_a_failed_design_does_not_replace_a_verified_one",)),
    Mutation("append-read-whole", "old, _ = results_file.read_results(real)",
             "old = results_file.read_scenario(real)",
             (TRUST + "test_append_onto_a_corrupt_design_fails_before_solving",)),
    Mutation("busy-not-corrupt",
             'if isinstance(exc, BlockingIOError) or "unable to lock file" in str(exc):',
             "if False:",
             (TRUST + "test_a_file_held_by_another_writer_is_called_busy_not_corrupt",)),
    Mutation("solver-stdout", "        os.dup2(2, 1)\n", "        pass\n",
             (TRUST + "test_solver_output_goes_to_stderr_and_json_stays_valid",)),
    Mutation("stats-numeric", "    _check_stats(p, where, stats)\n", "    pass\n",
             (TRUST + "test_non_numeric_stats_are_refused_on_reading",)),
    Mutation("broken-pipe", "except BrokenPipeError:\n        return _quiet_broken_pipe()",
             "except ZeroDivisionError:\n        return _quiet_broken_pipe()",
             (TRUST + "test_a_closed_pipe_ends_quietly",)),
    Mutation("pgf-tex", "if shutil.which(tex) is None:", "if False:",
             (TRUST + "test_pgf_without_tex_is_refused_before_reading",)),
    Mutation("os-error-line", "    except OSError as exc:  # a path the system refuses",
             "    except ZeroDivisionError as exc:  # a path the system refuses",
             (TRUST + "test_a_file_name_too_long_is_one_line",)),
    # ---- issue 27: nothing outside the joint NLP's solve grows with M
    Mutation("proxy-gram", 'if beam == "optimized" and sc.antennas > LARGE_M:', "if False:",
             ("tests/test_large_m_subspace.py::"
              "test_no_steering_vectors_over_the_dp_raster_above_large_m",)),
    Mutation("sdr-factored", "self.factored = self.coords and not sc.uncertain",
             "self.factored = False",
             ("tests/test_large_m_subspace.py::"
              "test_the_sdr_step_keeps_its_designs_as_factors_above_large_m",)),
)


def copy_project(dst: Path) -> None:
    """The working tree (tracked and untracked, not ignored files) into ``dst``."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = REPO / rel
        if src.is_file():
            target = dst / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)


def locate(root: Path, text: str) -> list[Path]:
    """Package files containing ``text``, once per occurrence."""
    hits = []
    for path in sorted((root / "nlp_isac").rglob("*.py")):
        hits += [path] * path.read_text(encoding="utf-8").count(text)
    return hits


def pytest(root: Path, targets: list[str], timeout: float) -> tuple[bool, float, str]:
    """Run ``pytest -q -x`` on ``targets`` in ``root``; (passed, seconds, output tail)."""
    env = {**os.environ, "PYTHONPATH": str(root), "MPLBACKEND": "Agg"}
    t0 = time.perf_counter()

    def limit_memory() -> None:  # a mutation that lets a huge size through fails, not swaps
        import resource

        cap = int(MEMORY_LIMIT_GB * 1e9)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    try:
        p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                            *targets], cwd=root, env=env, capture_output=True, text=True,
                           timeout=timeout, preexec_fn=limit_memory)
        ok, tail = p.returncode == 0, "\n".join((p.stdout + p.stderr).splitlines()[-15:])
    except subprocess.TimeoutExpired:
        ok, tail = False, "timed out"  # a mutation that hangs the suite is killed
    return ok, time.perf_counter() - t0, tail


def check_patterns(mutations: tuple[Mutation, ...]) -> int:
    """Each mutation's text found exactly once in the package, and its tests present (the
    file, and a ``def`` of the test function when one is named); 0 when all are, else 1."""
    bad = 0
    for m in mutations:
        hits = locate(REPO, m.old)
        where = ""
        if len(hits) == 1:
            text = hits[0].read_text(encoding="utf-8")
            line = text[:text.index(m.old)].count("\n") + 1
            where = f"{hits[0].relative_to(REPO)}:{line}"
        missing = []
        for t in m.tests:
            path, _, func = t.partition("::")
            f = REPO / path
            if not f.is_file() or (func and f"def {func}(" not in f.read_text(encoding="utf-8")):
                missing.append(t)
        ok = len(hits) == 1 and not missing
        bad += not ok
        state = "ok" if ok else (f"{len(hits)} matches" if len(hits) != 1 else "missing tests")
        print(f"{m.name:<27} {state:<14} {where}" + (f"  no {', '.join(missing)}"
                                                      if missing else ""))
    print(f"\n{len(mutations) - bad}/{len(mutations)} mutations match exactly once with their "
          "tests present")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated mutation names")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--check-patterns", action="store_true",
                    help="check that each mutation's text occurs once in the package and that "
                    "its tests exist, run nothing, and exit")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the run of the unmutated suite")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per suite run")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS
              if not args.only or m.name in {s.strip() for s in args.only.split(",")}]
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:<22} {m.old!r} -> {m.new!r}")
        return 0
    if args.check_patterns:
        return check_patterns(tuple(chosen))
    if not chosen:
        print(f"no mutation named {args.only!r} (see --list)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="mutation_check_") as tmp:
        root = Path(tmp)
        copy_project(root)
        if not args.no_baseline:
            ok, secs, tail = pytest(root, [], args.timeout)
            print(f"baseline (unmutated) suite: {'passes' if ok else 'FAILS'} ({secs:.0f} s)",
                  flush=True)
            if not ok:
                print(tail)
                return 1
        rows = []
        for m in chosen:
            hits = locate(root, m.old)
            if len(hits) != 1:
                rows.append((m.name, f"missing ({len(hits)} matches)", 0.0))
                print(f"{m.name:<22} missing ({len(hits)} matches)", flush=True)
                continue
            path = hits[0]
            original = path.read_text(encoding="utf-8")
            path.write_text(original.replace(m.old, m.new, 1), encoding="utf-8")
            try:
                killed, secs = False, 0.0
                if m.tests:
                    ok, secs, _ = pytest(root, list(m.tests), args.timeout)
                    killed = not ok
                if not killed:
                    ok, more, _ = pytest(root, [], args.timeout)
                    killed, secs = not ok, secs + more
            finally:
                path.write_text(original, encoding="utf-8")
            verdict = "killed" if killed else "SURVIVED"
            rows.append((m.name, verdict, secs))
            print(f"{m.name:<22} {verdict:<10} {secs:6.0f} s  "
                  f"({path.relative_to(root)}: {m.old!r})", flush=True)
    bad = [r for r in rows if r[1] != "killed"]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} mutations killed"
          + (": survivors/missing: " + ", ".join(r[0] for r in bad) if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
