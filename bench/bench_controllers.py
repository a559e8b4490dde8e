#!/usr/bin/env python3
"""Per-step compute time of the controller cores (paper section 4), without ROS.

* ``eq15``: one closed-form MPC step (Eq. 15) at P = 68, M = 14 (Table 2, 4 bar);
  target p99 < 100 us;
* ``osqp``: one constrained OSQP step at P = 68, M = 14 with command, move and soft
  pressure bounds, in a closed loop whose reference steps make the bounds active;
  target p99 < 1 ms;
* ``kalman``: one Kalman filter sample (measurement and time update, Eq. 16-18, the
  augmented 3-state model); target p99 < 50 us;
* ``shipped_gs_mpc``: one controller sample of ``config/gs_mpc.yaml`` (the pilot-relay
  estimator and MPC with the reference preview) on the nonlinear plant over several
  scenarios of the envelope suite; target p99 < 1 ms (issue 11); wall and thread CPU
  time (CPU time does not count the preemptions of a loaded machine), the ratio p99 / 1 ms,
  and the same figures by the number of QPs the sample solved;
* ``gain_scheduled``: one gain-scheduled sample with three MPC + Kalman pairs
  (2/3/4 bar, Table 2 horizons, closed form), reference sweeping across the design points.

Each is timed with ``time.perf_counter_ns`` around the call, ~5000 samples after a
warm-up, in a closed loop on the paper's 4 bar model (Table 1) so that the inputs are
realistic.

* ``python-control``: the same MPC problem solved by python-control's
  ``control.optimal.create_mpc_iosystem`` (its update function, i.e. one receding-horizon
  solve warm-started from the shifted previous plan, as the I/O system runs it), against
  our step on identical states, first moves compared. The problem is exactly ours: the
  incremental model (A_a, B_a, C_a) with input du, P = 68, M = 14, r1 = 1. python-control
  optimises one input per time point, so its horizon is the M + 1 points 0..M (the move
  at M has no effect) and the P - M samples after the last move (input held, du = 0) are
  its terminal cost ``sum_j (C_a A_a^j x_M - r)^2``, j = 0..P-M; the integral cost
  ``(C_a x - r)^2 + r1 du^2`` adds the constant ``(C_a x_0 - r)^2``. Two variants:
  unconstrained (scipy's default, BFGS) against Eq. 15, and a move bound
  ``|du| <= 0.2`` (``input_range_constraint``, SLSQP) against our OSQP with the same
  bound (command range [-1, 1] not reached in this loop; checked). Ours is timed again on
  the same inputs in a loop of its own (interleaved with python-control's 80 ms solves it
  runs with cold caches, ~5x slower; both are reported). The loop stops after
  ``--pc-steps`` steps per variant or ``--duration`` seconds in all.

Prints a table and one JSON line.
Run: ``.venv/bin/python bench/bench_controllers.py [--iterations N] [--duration S]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import numpy as np

from airbrake_ros.core.control.kalman import KalmanFilter, KalmanParameters
from airbrake_ros.core.control.mpc import MpcController, MpcParameters
from airbrake_ros.core.control.scheduling import ControllerDesign, GainScheduledMpc
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import build
from airbrake_ros.core.units import PA_PER_BAR

TARGETS_US = {"eq15": 100.0, "osqp": 1000.0, "active_set": 1000.0, "kalman": 50.0,
              "shipped_gs_mpc": 1000.0}

# Table 1 of the paper: (theta1, theta2, theta3, theta4) per operating point (bar gauge)
TABLE1 = {2.0: (0.01497, 0.01529, -1.923, 0.9226), 3.0: (0.01482, 0.01585, -1.912, 0.913),
          4.0: (0.01474, 0.01851, -1.9, 0.902)}
TABLE2 = {2.0: (50, 10), 3.0: (60, 12), 4.0: (68, 14)}


def model(point: float) -> StateSpaceModel:
    b1, b2, a1, a2 = TABLE1[point]
    return SecondOrderModel(b1, b2, a1, a2).to_state_space()


def reference(k: int) -> float:
    """Steps of 1 bar every 1.5 s around 0 (deviation model): bounds become active."""
    return (0.0, 1.0, 0.3, 1.2, -0.5, 0.8)[(k // 150) % 6]


def percentiles(samples_ns: list[int]) -> dict:
    a = np.array(samples_ns, dtype=float) / 1e3
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max()), "mean_us": float(a.mean()), "n": int(a.size)}


def closed_loop(ctrl_step, n: int, warmup: int, plant=None):
    """Run ``ctrl_step(k, y) -> (u, timed_ns)`` in a loop on the 4 bar plant."""
    plant = plant if plant is not None else model(4.0)
    A, B, C = plant.A, plant.B, plant.C
    x0, x1 = 0.0, 0.0
    a00, a01, a10, a11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    b0, b1 = B[0, 0], B[1, 0]
    c0, c1 = C[0, 0], C[0, 1]
    times = []
    for k in range(warmup + n):
        y = c0 * x0 + c1 * x1
        u, dt = ctrl_step(k, y)
        if k >= warmup:
            times.append(dt)
        x0, x1 = a00 * x0 + a01 * x1 + b0 * u, a10 * x0 + a11 * x1 + b1 * u
    return times


def bench_mpc(n: int, warmup: int, solver: str) -> dict:
    """One MPC step at P = 68, M = 14 on the 4 bar model: Eq. 15 unconstrained, or the QP
    with command, move and soft pressure bounds (active in places)."""
    plant = model(4.0)
    bounds = {} if solver == "closed_form" else dict(
        u_min=-1.0, u_max=1.0, du_max=0.2, pressure_max_bar=1.1)
    mpc = MpcController(plant, build(MpcParameters, dict(
        prediction_horizon=68, control_horizon=14, move_weight=1.0, solver=solver,
        **bounds)))
    kf = KalmanFilter(plant, KalmanParameters())
    perf = time.perf_counter_ns
    statuses, iterations, slack = {}, [], 0

    def step(k, y):
        nonlocal slack
        est = kf.correct(y)
        r = reference(k)
        t0 = perf()
        res = mpc.step(est, r)
        dt = perf() - t0
        statuses[res.status] = statuses.get(res.status, 0) + 1
        iterations.append(res.iterations)
        slack += res.slack_bar > 1e-6
        kf.predict(res.u)
        return res.u, dt

    out = percentiles(closed_loop(step, n, warmup))
    it = np.array(iterations[warmup:])
    out.update(statuses=statuses, iterations_p50=float(np.percentile(it, 50)),
               iterations_p99=float(np.percentile(it, 99)), iterations_max=int(it.max()),
               steps_with_pressure_slack=int(slack))
    return out


#: Scenarios the shipped controller is timed on: steps, modulation, a staircase, ramps.
SHIPPED_SCENARIOS = ("paper_steps", "abs_sine_2bar_5hz", "staircase_0p25bar", "ramps_fast",
                     "complex_profile")


def bench_shipped(n: int, warmup: int) -> dict:
    """One controller sample of config/gs_mpc.yaml on the nonlinear plant: for the
    default pilot-relay design the estimator's measurement update, the MPC (with the
    reference preview) and the estimator's time update
    (``PilotRelayController.step``); for a second-order design the filters, the active
    MPCs and the blend. Timed over the scenarios of ``SHIPPED_SCENARIOS`` in turn."""
    from airbrake_ros.analysis import comparison
    from airbrake_ros.analysis.twin import offline_controller
    from airbrake_ros.core.control.pilot_mpc import PilotRelayController
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.system import config as config_files

    plant = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    times = []
    cpu = []          # the thread's CPU time: what the sample costs, without preemption
    qp_solves = []
    scenario = 0
    while len(times) < n + warmup:
        gs = offline_controller(supply_gauge_pa=plant.supply_pressure_gauge_pa)
        if isinstance(gs, PilotRelayController):
            def controller(t, r, y, preview=(), gs=gs):
                pv = [v / PA_PER_BAR for v in preview]
                c0 = time.thread_time_ns()
                t0 = time.perf_counter_ns()
                res = gs.step(y / PA_PER_BAR, r / PA_PER_BAR, pv)
                times.append(time.perf_counter_ns() - t0)
                cpu.append(time.thread_time_ns() - c0)
                qp_solves.append(res.qp_solves)
                return res.u
            controller.preview_samples = gs.mpc.P
        else:
            gs.reset(y_measured=0.0, u_applied=0.0)

            def controller(t, r, y, gs=gs):
                t0 = time.perf_counter_ns()
                u = gs.make_step(y / PA_PER_BAR, r / PA_PER_BAR)
                times.append(time.perf_counter_ns() - t0)
                return u
        comparison.offline_run(controller, SHIPPED_SCENARIOS[scenario % len(
            SHIPPED_SCENARIOS)], plant)
        scenario += 1
    t = np.array(times[warmup:]) / 1e3
    out = {"p50_us": float(np.percentile(t, 50)), "p99_us": float(np.percentile(t, 99)),
           "max_us": float(t.max()), "n": int(t.size),
           "scenarios": list(SHIPPED_SCENARIOS[:scenario])}
    if qp_solves:
        out["qp_solves_max"] = int(max(qp_solves))
    if cpu:
        c = np.array(cpu[warmup:]) / 1e3
        out.update(cpu_p50_us=float(np.percentile(c, 50)), cpu_p99_us=float(
            np.percentile(c, 99)), cpu_max_us=float(c.max()))
        target = TARGETS_US["shipped_gs_mpc"]
        out["p99_target_ratio"] = out["p99_us"] / target
        out["cpu_p99_target_ratio"] = out["cpu_p99_us"] / target
        out["by_qp_solves"] = by_qp_solves(np.array(qp_solves[warmup:]), t, c)
    return out


def by_qp_solves(solves: np.ndarray, wall_us: np.ndarray, cpu_us: np.ndarray) -> dict:
    """The samples grouped by how many QPs they solved (0: holds, landings, venting):
    share, wall and CPU p50 / p99 of each group (where the p99 of the whole comes from)."""
    out = {}
    for k in sorted(set(solves.tolist())):
        m = solves == k
        out[str(k)] = {"share": float(m.mean()),
                       "p50_us": float(np.percentile(wall_us[m], 50)),
                       "p99_us": float(np.percentile(wall_us[m], 99)),
                       "cpu_p50_us": float(np.percentile(cpu_us[m], 50)),
                       "cpu_p99_us": float(np.percentile(cpu_us[m], 99))}
    return out


def print_shipped(r: dict) -> None:
    """The shipped controller's wall and CPU percentiles, the target ratio and the
    breakdown by the number of QPs per sample."""
    print(f"shipped_gs_mpc wall p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us "
          f"(p99 / 1 ms = {r['p99_target_ratio']:.2f}), max {r['max_us']:.1f} us")
    print(f"shipped_gs_mpc CPU time (no preemption): p50 {r['cpu_p50_us']:.1f} us, "
          f"p99 {r['cpu_p99_us']:.1f} us (p99 / 1 ms = {r['cpu_p99_target_ratio']:.2f}), "
          f"max {r['cpu_max_us']:.1f} us; at most {r['qp_solves_max']} QPs in a sample")
    print(f"  {'QPs':>4}{'share %':>9}{'wall p50':>10}{'p99':>8}{'CPU p50':>10}{'p99':>8}  (us)")
    for k, g in r["by_qp_solves"].items():
        print(f"  {k:>4}{100 * g['share']:>9.1f}{g['p50_us']:>10.0f}{g['p99_us']:>8.0f}"
              f"{g['cpu_p50_us']:>10.0f}{g['cpu_p99_us']:>8.0f}")


def bench_kalman(n: int, warmup: int) -> dict:
    plant = model(4.0)
    kf = KalmanFilter(plant, KalmanParameters())
    mpc = MpcController(plant, build(MpcParameters, dict(
        prediction_horizon=68, control_horizon=14)))
    perf = time.perf_counter_ns
    pending = [0.0]

    def step(k, y):
        # one Kalman sample: correct with y(k), predict with the u applied at k
        # (u comes from the previous MPC call, so the MPC itself is not timed)
        t0 = perf()
        est = kf.correct(y)
        kf.predict(pending[0])
        dt = perf() - t0
        pending[0] = mpc.make_step(est, reference(k))
        return pending[0], dt

    return percentiles(closed_loop(step, n, warmup))


def bench_gain_scheduled(n: int, warmup: int) -> dict:
    designs = []
    for p in (2.0, 3.0, 4.0):
        P, M = TABLE2[p]
        plant = model(4.0 if p == 2.0 else p)  # Table 1's 2 bar row has a pole at 1.005
        designs.append(ControllerDesign(p, plant, build(MpcParameters, dict(
            prediction_horizon=P, control_horizon=M, move_weight=1.0)),
            KalmanParameters()))
    gs = GainScheduledMpc(designs)
    perf = time.perf_counter_ns
    active = {}

    def step(k, y):
        r = 2.0 + 2.0 * (0.5 - 0.5 * math.cos(2 * math.pi * k / 1000.0))  # 2 -> 4 -> 2
        t0 = perf()
        res = gs.step(y + 2.0, r)
        dt = perf() - t0
        na = sum(w > 0 for w in res.weights)
        active[na] = active.get(na, 0) + 1
        return res.u, dt

    out = percentiles(closed_loop(step, n, warmup))
    out["active_controllers"] = {str(k): v for k, v in sorted(active.items())}
    return out


PC_DU_MAX = 0.2


def pc_reference(k: int) -> float:
    """Deviation steps of at most 0.6 bar every 0.3 s: moves up to ~0.8, |u| < 1."""
    return (0.5, 0.1, 0.6, 0.0, -0.3, 0.4)[(k // 30) % 6]


def bench_python_control(steps: int, budget_s: float, warmup: int = 3) -> dict:
    """Our MPC step against python-control's MPC on the same problem and states."""
    import warnings

    import control as ct
    import control.optimal as opt

    plant = model(4.0)
    P, M = TABLE2[4.0]
    r1 = 1.0
    deadline = time.perf_counter() + budget_s
    out = {"version": ct.__version__, "P": P, "M": M}
    for variant in ("unconstrained", "move_bound"):
        params = dict(prediction_horizon=P, control_horizon=M, move_weight=r1)
        constraints = []
        if variant == "move_bound":
            params.update(solver="osqp", du_max=PC_DU_MAX)
        ours = MpcController(plant, build(MpcParameters, params))
        aug = ours.augmented_model
        Aa, Ba, Ca = aug.A, aug.B, aug.C
        pc_plant = ct.ss(Aa, Ba, Ca, 0, dt=0.01)
        if variant == "move_bound":
            constraints = [opt.input_range_constraint(pc_plant, -PC_DU_MAX, PC_DU_MAX)]
        c = Ca.reshape(-1)
        tail = np.array([c @ np.linalg.matrix_power(Aa, j) for j in range(P - M + 1)])
        ref = [0.0]

        def cost(x, u, c=c, ref=ref):
            e = c @ x - ref[0]
            return e * e + r1 * u[0] * u[0]

        def terminal(x, u, tail=tail, ref=ref):
            e = tail @ x - ref[0]
            return float(e @ e)

        ctrl = opt.create_mpc_iosystem(pc_plant, np.arange(M + 1) * 0.01, cost,
                                       constraints, terminal_cost=terminal)
        x = np.zeros(Aa.shape[0])
        xc = np.zeros(ctrl.nstates)
        t_pc, t_ours, diffs, moves, not_converged, u_abs = [], [], [], [], 0, []
        inputs = []   # (state, reference) of every step, replayed below
        perf = time.perf_counter_ns
        k = 0
        while k < steps + warmup and time.perf_counter() < deadline:
            r = pc_reference(k)
            ref[0] = r
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                t0 = perf()
                xc = ctrl.dynamics(0.0, xc, x)   # one solve; shifted plan = warm start
                t1 = perf()
            not_converged += any("unable to solve" in str(w.message) for w in caught)
            inputs.append((x.copy(), r))
            t2 = perf()
            res = ours.step(x, r)
            t3 = perf()
            if k >= warmup:
                t_pc.append(t1 - t0)
                t_ours.append(t3 - t2)
                diffs.append(abs(float(xc[0]) - float(res.delta_u_sequence[0])))
                moves.append(abs(float(res.delta_u_sequence[0])))
                u_abs.append(abs(res.u))
            x = Aa @ x + Ba.reshape(-1) * res.delta_u
            k += 1
        # interleaved with 80 ms solves ours runs with cold caches: time it again on the
        # same inputs in a loop of its own (a fresh controller: same u_prev, same plans)
        again = MpcController(plant, build(MpcParameters, params))
        t_warm = []
        for i, (xi, ri) in enumerate(inputs):
            t2 = perf()
            again.step(xi, ri)
            t3 = perf()
            if i >= warmup:
                t_warm.append(t3 - t2)
        pc, mine = percentiles(t_pc), percentiles(t_warm)
        out[variant] = {
            "python_control": pc, "ours": mine, "ours_interleaved": percentiles(t_ours),
            "ours_solver": "eq15" if variant == "unconstrained" else "osqp",
            "python_control_method": "BFGS" if variant == "unconstrained" else "SLSQP",
            "ratio_p50": pc["p50_us"] / mine["p50_us"],
            "first_move_max_abs_diff": float(max(diffs)),
            "first_move_max_abs": float(max(moves)),
            "python_control_not_converged": int(not_converged),
            "max_abs_u": float(max(u_abs)), "steps": len(t_pc)}
    return out


def print_python_control(pc: dict) -> None:
    print(f"\npython-control {pc['version']} create_mpc_iosystem vs ours, P = {pc['P']}, "
          f"M = {pc['M']}, same states:")
    print(f"{'problem':<15}{'steps':>6}{'theirs p50 us':>15}{'p99':>10}{'ours p50 us':>13}"
          f"{'p99':>8}{'ratio p50':>11}{'max |du diff|':>15}")
    for v in ("unconstrained", "move_bound"):
        r = pc[v]
        name = f"{v} ({r['python_control_method']}/{r['ours_solver']})"
        print(f"{v:<15}{r['steps']:>6}{r['python_control']['p50_us']:>15.0f}"
              f"{r['python_control']['p99_us']:>10.0f}{r['ours']['p50_us']:>13.1f}"
              f"{r['ours']['p99_us']:>8.1f}{r['ratio_p50']:>11.0f}"
              f"{r['first_move_max_abs_diff']:>15.1e}")
        print(f"  {name}: ours interleaved with theirs p50 {r['ours_interleaved']['p50_us']:.1f}"
              f" us (cold caches); largest move {r['first_move_max_abs']:.3f}, max |u| "
              f"{r['max_abs_u']:.3f}, python-control 'unable to solve' warnings "
              f"{r['python_control_not_converged']}")


BENCHES = {
    "eq15": lambda n, w: bench_mpc(n, w, "closed_form"),
    "osqp": lambda n, w: bench_mpc(n, w, "osqp"),
    # the same constrained QP, solved exactly by the dual active-set method
    "active_set": lambda n, w: bench_mpc(n, w, "active_set"),
    "shipped_gs_mpc": bench_shipped,
    "kalman": bench_kalman,
    "gain_scheduled": bench_gain_scheduled,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--pc-steps", type=int, default=150,
                        help="python-control comparison: steps per variant")
    parser.add_argument("--duration", type=float, default=120.0,
                        help="python-control comparison: at most this many seconds in all")
    parser.add_argument("--no-python-control", action="store_true")
    parser.add_argument("--only", nargs="+", choices=list(BENCHES),
                        help="run only these benchmarks")
    args = parser.parse_args()
    load_before = os.getloadavg()
    results = {name: bench(args.iterations, args.warmup)
               for name, bench in BENCHES.items() if not args.only or name in args.only}
    pc = None if args.no_python_control else bench_python_control(args.pc_steps,
                                                                    args.duration)
    print(f"{'step':<16}{'p50 us':>10}{'p99 us':>10}{'max us':>10}{'target p99':>12}  ok")
    for name, r in results.items():
        target = TARGETS_US.get(name)
        ok = "-" if target is None else ("yes" if r["p99_us"] < target else "NO")
        r["target_p99_us"] = target
        r["meets_target"] = None if target is None else r["p99_us"] < target
        tgt = "-" if target is None else f"{target:.0f}"
        print(f"{name:<16}{r['p50_us']:>10.1f}{r['p99_us']:>10.1f}{r['max_us']:>10.1f}"
              f"{tgt:>12}  {ok}")
    for name in ("osqp", "active_set"):
        if name not in results:
            continue
        o = results[name]
        print(f"{name}: iterations p50/p99/max {o['iterations_p50']:.0f}/"
              f"{o['iterations_p99']:.0f}/{o['iterations_max']}, statuses {o['statuses']}, "
              f"steps using the pressure slack {o['steps_with_pressure_slack']}")
    if "cpu_p99_us" in results.get("shipped_gs_mpc", {}):
        print_shipped(results["shipped_gs_mpc"])
    if pc is not None:
        print_python_control(pc)
    load_after = os.getloadavg()
    print(f"load average (1 min) {load_before[0]:.1f} before, {load_after[0]:.1f} after: "
          "timings on a loaded machine are the machine's as much as the controller's")
    print(json.dumps({"benchmark": "controllers", "python": platform.python_version(),
                      "load_average_1min": [load_before[0], load_after[0]],
                      "machine": platform.machine(), "iterations": args.iterations,
                      "results": results, "python_control": pc}))


if __name__ == "__main__":
    main()
