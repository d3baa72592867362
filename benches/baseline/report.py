"""Assembles the comparison table (Markdown) from one ``scripts/bench`` run's results.

Usage: report.py RESULTS_DIR CRITERION_DIR COMMAND
Reads RESULTS_DIR/{offline.json, ekf.json, floor.json, floor_fifo.json, rt_ours.json,
rt_rclpy.json} (the real-time ones and ekf.json optional) and criterion's medians for
``fem_spectrum_free_motor/N``, ``twin_step/4_modes``, ``node_tick`` and ``estimator_tick/*``.
Exits with status 1 when ours and the baseline disagree beyond the stated tolerances.
"""

import datetime
import json
import os
import platform
import subprocess
import sys

MATRIX_TOL = 1e-12       # relative to the largest entry, assembled matrices
TRAJ_TOL = 1e-5          # one step from our states: ours vs the solve_ivp reference, rel. to peak


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        return None


def criterion_median(root, group, bench):
    est = load(os.path.join(root, group, bench, "new", "estimates.json"))
    return None if est is None else est["median"]["point_estimate"] * 1e-9


def us(s):
    return "–" if s is None else f"{s * 1e6:.1f} µs"


def ms(s):
    return "–" if s is None else f"{s * 1e3:.2f} ms"


def verdict(ok):
    return "met" if ok else "**missed**"


def cpu_model():
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor()


def main():
    res, crit, command = sys.argv[1], sys.argv[2], sys.argv[3]
    off = load(os.path.join(res, "offline.json"))
    lines = []
    p = lines.append
    load1, load5, load15 = os.getloadavg()
    p("# sff_twin vs what a user would otherwise write")
    p("")
    p(f"- command: `{command}`")
    p(f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}")
    p(f"- machine: {os.cpu_count()} CPUs (`nproc` {subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()}), {cpu_model()}")
    p(f"- load average at the end: {load1:.1f} / {load5:.1f} / {load15:.1f}")
    p(f"- ours: criterion medians (`cargo bench`); baseline: medians of repeated calls, same run")
    p("")
    ok_all = True
    p("## FEM natural frequencies (MODEL.md §4.2; free motor, Ω = 20 rad/s, softening, 5 modes)")
    p("")
    p("| elements | ours (assembly + solve) | numpy assembly + `eigh` | `eigh(K, M)` alone (values) | `eigh` with vectors | ours vs full | ours vs `eigh` alone | max rel. freq. diff (allowed) | matrices rel. diff |")
    p("|---|---|---|---|---|---|---|---|---|")
    fem_ratio = {}
    for row in off["fem"]:
        n = row["elements"]
        ours = criterion_median(crit, "fem_spectrum_free_motor", str(n))
        r_full = row["python_full_s"] / ours if ours else None
        r_eigh = row["eigh_s"] / ours if ours else None
        fem_ratio[n] = (r_full, r_eigh)
        mat = max(row["mass_rel_diff"], row["stiffness_rel_diff"])
        ok = row["freq_rel_diff"] < row["freq_tol"] and mat < MATRIX_TOL
        ok_all &= ok
        p(f"| {n} | {us(ours)} | {us(row['python_full_s'])} | {us(row['eigh_s'])} | {us(row['eigh_vectors_s'])} "
          f"| {r_full:.2f}× | {r_eigh:.2f}× | {row['freq_rel_diff']:.1e} ({row['freq_tol']:.0e}) | {mat:.1e} |")
    p("")
    p(f"Agreement required: frequencies to 1e-9 relative or 100× the round-off floor ½ε·ω²max/ω²1 of the pencil, "
      f"whichever is larger; matrices < {MATRIX_TOL:g} of the largest entry. Baseline BLAS single-threaded "
      "(`OPENBLAS_NUM_THREADS=1`: faster and steadier than threaded on these sizes here).")
    p("")
    red = off["reduced"]
    ours_step = criterion_median(crit, "twin_step", f"{red['modes']}_modes")
    p(f"## Physics step (MODEL.md §5; {red['modes']} modes, h = {red['step_s'] * 1e3:g} ms, {red['substeps']} sub-steps)")
    p("")
    p("| integrator | time per 1 ms step | steps/s | ours faster by | max error vs solve_ivp reference (angles / z / rates / ż, rel. to peak) |")
    p("|---|---|---|---|---|")

    def err(e):
        return " / ".join(f"{e[k]:.1e}" for k in ("angles", "modal", "rates", "modal_rates"))

    p(f"| ours: `Twin::step` (Gauss–Legendre 4) | {us(ours_step)} | {1 / ours_step:,.0f} | 1× | {err(red['ours_vs_reference'])} |")
    p(f"| numpy fixed-step RK4, same step and sub-steps | {us(red['rk4_s_per_step'])} | {1 / red['rk4_s_per_step']:,.0f} | {red['rk4_s_per_step'] / ours_step:,.0f}× | {err(red['rk4_vs_reference'])} |")
    p(f"| `solve_ivp` DOP853, rtol 1e-10 (reference) | {us(red['solve_ivp_s_per_step'])} | {1 / red['solve_ivp_s_per_step']:,.0f} | {red['solve_ivp_s_per_step'] / ours_step:,.0f}× | 0 (reference, {red['solve_ivp_nfev']} evaluations) |")
    p("")
    tick = criterion_median(crit, "node_tick", "step_and_messages")
    if tick is not None:
        p(f"The node's per-tick work at 1 kHz without the transport (`node_tick`: one step of the default twin, "
          f"its sample, the three state messages built and CDR-serialized): {us(tick)}, "
          f"{100 * tick / 1e-3:.2f} % of the 1 ms period.")
        p("")
    traj_ok = max(red["ours_one_step_vs_reference"].values()) < TRAJ_TOL
    ok_all &= traj_ok
    p(f"Same model: the numpy code uses the tensors exported by `examples/export_model.rs`; trajectory = 3 N·m × 2 s then 0.5 s free "
      f"({red['steps']} steps). Same-model check: one reference step (DOP853, rtol 1e-12) from 50 of our states lands on our next state "
      f"within {err(red['ours_one_step_vs_reference'])} of each block's peak (required < {TRAJ_TOL:g}, the scheme's local error: "
      f"{verdict(traj_ok)}). The whole-trajectory errors above are the schemes' accumulated phase error at h = 1 ms.")
    p("")
    ekf = load(os.path.join(res, "ekf.json"))
    est = {b: criterion_median(crit, "estimator_tick", b) for b in ("twin_step", "predict", "encoders", "all_sensors")}
    if ekf is not None and est["predict"] is not None:
        p(f"## Estimator (MODEL.md §7; EKF on the reduced model, {ekf['modes']} modes, one tick = one 1 ms step)")
        p("")
        p("| per tick | ours | ours vs `Twin::step` (same run) | filterpy EKF, same filter on the numpy model | ours faster by |")
        p("|---|---|---|---|---|")
        base = est["twin_step"]
        rows = [
            ("`Twin::step` (the transition the prediction repeats 27 times)", "twin_step", None),
            ("prediction (Φ, F and G by central differences, F P Fᵀ + Q)", "predict", ekf["predict_s_median"]),
            ("prediction + update with both encoders (Joseph form)", "encoders", ekf["tick_s_median"]),
            ("prediction + update with every channel (encoders, root moment, accelerometer)", "all_sensors", None),
        ]
        for label, key, theirs in rows:
            ours = est[key]
            rel = f"{ours / base:.0f}×" if base and key != "twin_step" else "1×"
            p(f"| {label} | {us(ours)} | {rel} | {ms(theirs) if theirs else '–'} | "
              f"{f'{theirs / ours:,.0f}×' if theirs and ours else ''} |")
        p("")
        ekf_ok = ekf["state_diff_over_std"] < ekf["tolerance"] and ekf["std_rel_diff"] < ekf["tolerance"]
        ok_all &= ekf_ok
        floor_txt = ""
        if "floor_state_diff_over_std" in ekf:
            floor_txt = (f"; the rounding floor, two runs of the python filter differing only in the stage predictor: "
                         f"{ekf['floor_state_diff_over_std']:.1e} / {ekf['floor_std_rel_diff']:.1e}")
        p(f"Same filter: `benches/baseline/ekf.py` ({ekf['backend']}) builds the model from the tensors "
          f"`examples/export_estimate.rs` exports, steps it with the twin's Gauss–Legendre scheme ({ekf['substeps']} sub-step, "
          f"stage solve to rounding), takes the same central-difference Jacobians, Q, R, P₀ and Joseph update, and runs "
          f"the exported {ekf['steps']} ticks (torque, noisy encoders). Largest difference from our estimates, relative to our σ: "
          f"state {ekf['state_diff_over_std']:.1e}, σ {ekf['std_rel_diff']:.1e} (required < {ekf['tolerance']:g}: {verdict(ekf_ok)}"
          f"{floor_txt}; one RK4 step instead moves the state {ekf['rk4_step_diff_over_std']:.0e} σ). "
          f"The python times are medians over those ticks ({ekf['rhs_evaluations_per_tick']:.0f} model evaluations per tick).")
        p("")
    elif est["predict"] is not None:
        # Our ticks were measured but the python filter left no result: it failed.
        ok_all = False
        p("## Estimator")
        p("")
        p(f"**`benches/baseline/ekf.py` wrote no result** (ours: prediction {us(est['predict'])}, "
          f"with the encoders {us(est['encoders'])}): no comparison, the report fails.")
        p("")
    floor, fifo = load(os.path.join(res, "floor.json")), load(os.path.join(res, "floor_fifo.json"))
    rt = {w: load(os.path.join(res, f"rt_{w}.json")) for w in ("ours", "rclpy")}
    if rt["ours"] or floor:
        p("## Real time (loopback-only network namespace, 1 kHz)")
        p("")
        p("| figure | machine floor (normal / SCHED_FIFO 50) | ours (`sff_twin run`) | rclpy twin (numpy RK4 in a 1 kHz timer) | target |")
        p("|---|---|---|---|---|")

        def g(d, *keys):
            for k in keys:
                if d is None:
                    return None
                d = d.get(k)
            return d

        def trip(d, key, fmt):
            v = g(d, key)
            if v is None:
                return "–"
            return f"{fmt(v['p50'])} / {fmt(v['p99'])} / {fmt(v['max'])}"

        fl = "–"
        if floor:
            fl = f"{us(floor['jitter_p50_s'])} / {us(floor['jitter_p99_s'])} / {us(floor['jitter_max_s'])}"
            if fifo:
                fl += f" (FIFO: {us(fifo['jitter_p50_s'])} / {us(fifo['jitter_p99_s'])} / {us(fifo['jitter_max_s'])})"
        p(f"| period jitter on the wire p50 / p99 / max | {fl} | {trip(rt['ours'], 'wire_jitter_s', us)} | {trip(rt['rclpy'], 'wire_jitter_s', us)} | p99 < 200 µs |")
        p(f"| period jitter at an rclpy subscriber p50 / p99 / max | | {trip(rt['ours'], 'sub_jitter_s', us)} | {trip(rt['rclpy'], 'sub_jitter_s', us)} | |")
        def rust(d):
            r = g(d, "rust_subscriber")
            if r is None or r.get("jitter") is None:
                return "–"
            j = r["jitter"]
            return (f"{us(j['p50_s'])} / {us(j['p99_s'])} / {us(j['max_s'])}; gaps > 3 ms: {r['long_gaps']}, "
                    f"{r['unexplained_long_gaps']} without a machine stall ({r['machine_stalls']} stalls, longest {ms(r['machine_max_stall_s'])})")

        p(f"| period jitter at a Rust subscriber (`sff_twin hz`) p50 / p99 / max | | {rust(rt['ours'])} | {rust(rt['rclpy'])} | |")
        rate = lambda d: "–" if d is None or d.get("wire_jitter_s") is None else f"{d['wire_jitter_s']['rate_hz']:.1f} Hz"
        p(f"| joint_states rate on the wire | | {rate(rt['ours'])} | {rate(rt['rclpy'])} | 1000 Hz |")
        p(f"| reaction torque → joint_states p50 / p99 / max | | {trip(rt['ours'], 'reaction_s', ms)} | {trip(rt['rclpy'], 'reaction_s', ms)} | p99 < 2 ms |")
        p(f"| get_natural_frequencies cold p50 / p99 / max | | {trip(rt['ours'], 'service_cold_s', ms)} | (no service) | p99 < 5 ms |")
        p(f"| get_natural_frequencies cached p50 / p99 / max | | {trip(rt['ours'], 'service_cached_s', ms)} | (no service) | p99 < 1 ms |")
        cpu = lambda d: "–" if d is None or "cpu_share" not in d else f"{100 * d['cpu_share']:.1f} %"
        p(f"| CPU (share of one core) | | {cpu(rt['ours'])} | {cpu(rt['rclpy'])} | < 15 % |")
        rss = lambda d: "–" if d is None or "rss_bytes" not in d else "{:.1f} → {:.1f} MB (max {:.1f})".format(
            d["rss_bytes"]["start"] / 1e6, d["rss_bytes"]["end"] / 1e6, d["rss_bytes"]["max"] / 1e6)
        p(f"| RSS start → end of the window | | {rss(rt['ours'])} | {rss(rt['rclpy'])} | < 50 MB, flat |")
        p("")
        p("Floor: a minimal C loop on absolute `clock_nanosleep` deadlines, same run, period jitter `|Δt − 1 ms|`. "
          "Wire: tcpdump on `lo` inside the namespace, RTPS DATA of the joint_states writer, one time per sequence number. "
          "Rust subscriber: `sff_twin hz` under SCHED_FIFO 45, with a SCHED_FIFO 99 sleeper per CPU; a machine stall is a sleeper "
          "waking over 0.5 ms late, and a gap is the machine's when the stalls cover all of it but 3 ms.")
        p("")
    p("## Targets")
    p("")
    r40 = fem_ratio.get(40, (None, None))
    p(f"- physics step ≥ 1e6 steps/s at 4 modes: {1 / ours_step:,.0f}/s: {verdict(1 / ours_step >= 1e6)}")
    p(f"- ≥ 100× the numpy fixed-step loop: {red['rk4_s_per_step'] / ours_step:,.0f}×: {verdict(red['rk4_s_per_step'] / ours_step >= 100)}")
    if r40[0] is not None:
        p(f"- FEM 40 elements ≥ 5× numpy assembly + eigh: {r40[0]:.2f}×: {verdict(r40[0] >= 5)}")
        p(f"- FEM 40 elements ≥ 1.5× eigh alone: {r40[1]:.2f}×: {verdict(r40[1] >= 1.5)}")
    print("\n".join(lines))
    sys.exit(0 if ok_all else 1)


if __name__ == "__main__":
    main()
