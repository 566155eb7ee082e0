"""Trajectory sampling: cableref (batch, cycle by cycle), vectorised NumPy, ruckig; a 1 ms loop.

Prints one JSON object. ``python benches/bench_sampler.py [--repeat N] [--loop-s S]``.
The same 2 s septic move of IPAnema 3 (8 pulley cables) sampled at 1 ms by each contender.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import cableref as cr
from cableref import rotation as rot

ROOT = Path(__file__).resolve().parents[1]
START = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
END = np.array([0.2, -0.1, 1.1, 0.02, -0.03, 0.1])
DURATION = 2.0
DT = 0.001


def numpy_move(robot: cr.Robot, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same math as the core, vectorised: septic law, line + geodesic, pulley IK and dL/dt."""
    tau = t / DURATION
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    sd = 140 * tau**3 * (1 - tau) ** 3 / DURATION
    R0 = rot.matrix_from_euler(START[3:])
    w = rot.log(rot.matrix_from_euler(END[3:]) @ R0.T)
    theta = np.linalg.norm(w)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = s * theta
    R = (
        np.eye(3)[None]
        + np.sin(ang)[:, None, None] * K[None]
        + (1 - np.cos(ang))[:, None, None] * (K @ K)[None]
    ) @ R0
    r = START[:3] + s[:, None] * (END[:3] - START[:3])
    v_lin = sd[:, None] * (END[:3] - START[:3])
    omega = sd[:, None] * w
    z = robot.pulley_axis
    x = robot.pulley_ref
    RA = np.stack([x, np.cross(z, x), z], axis=2)  # (m, 3, 3) columns x, y, z
    rb = np.einsum("nij,mj->nmi", R, robot.platform)  # (N, m, 3)
    p = r[:, None, :] + rb
    v = np.einsum("mji,nmj->nmi", RA, p - robot.base[None])  # R_A^T (p - A)
    rho = np.hypot(v[..., 0], v[..., 1])
    rp = robot.pulley_radius[None]
    d = np.hypot(rho - rp, v[..., 2])
    lf = np.sqrt(d * d - rp * rp)
    beta = np.arccos(lf / d) + np.arccos(v[..., 2] / d)
    lengths = rp * beta + lf
    cg, sg = v[..., 0] / rho, v[..., 1] / rho
    radial = rp * (1 - np.cos(beta))
    leave = np.stack([radial * cg, radial * sg, rp * np.sin(beta)], axis=-1)
    u = (leave - v) / lf[..., None]
    pdot = v_lin[:, None, :] + np.cross(omega[:, None, :], rb)
    wloc = np.einsum("mji,nmj->nmi", RA, pdot)
    vel = -np.einsum("nmi,nmi->nm", u, wloc)
    poses_r = r
    return poses_r, lengths, vel


def median_time(fn, repeat: int, warmup_s: float = 0.5) -> float:  # type: ignore[no-untyped-def]
    # warm up first (thread pool, caches, CPU clock), as criterion does
    t_end = time.perf_counter() + warmup_s
    while time.perf_counter() < t_end:
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def pct(a: list[float], q: float) -> float:
    return float(np.percentile(np.array(a), q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=100)
    ap.add_argument("--loop-s", type=float, default=2.0, help="length of the 1 ms loop (s)")
    args = ap.parse_args()

    robot = cr.Robot.from_toml(ROOT / "examples" / "robots" / "ipanema3.toml")
    traj = cr.Trajectory(robot, START, END, duration=DURATION)
    samples = traj.sample(DT)
    n = len(samples.t)

    # cableref first: NumPy's BLAS threads keep spinning for a while after a call and would
    # take the cores from cableref's sampling threads
    batch = median_time(lambda: traj.sample(DT), args.repeat)

    # the NumPy version computes the same lengths
    _, l_np, v_np = numpy_move(robot, samples.t)
    max_dev = float(np.abs(l_np - samples.lengths).max())
    max_dev_v = float(np.abs(v_np - samples.velocities).max())
    numpy_t = median_time(lambda: numpy_move(robot, samples.t), args.repeat)

    out = np.zeros(robot.n_cables)

    def cycle_run() -> None:
        sp = traj.sampler(DT)
        while sp.next_into(out) is not None:
            pass

    # per call, excluding the up-front check that sampler() does once
    per_call = []
    for _ in range(args.repeat):
        sp = traj.sampler(DT)
        t0 = time.perf_counter()
        while sp.next_into(out) is not None:
            pass
        per_call.append((time.perf_counter() - t0) / n)
    cycle = statistics.median(per_call)

    ruckig_stats: dict[str, object]
    try:
        from ruckig import InputParameter, Ruckig
        from ruckig import Trajectory as RTraj

        otg = Ruckig(6)
        inp = InputParameter(6)
        w = rot.log(rot.matrix_from_euler(END[3:]) @ rot.matrix_from_euler(START[3:]).T)
        inp.current_position = [0.0] * 6
        inp.target_position = [*(END[:3] - START[:3]), *w]
        inp.max_velocity = [0.1] * 3 + [0.2] * 3
        inp.max_acceleration = [0.5] * 3 + [1.0] * 3
        inp.max_jerk = [5.0] * 3 + [10.0] * 3
        rt = RTraj(6)
        t0 = time.perf_counter()
        otg.calculate(inp, rt)
        plan = time.perf_counter() - t0
        ts = np.arange(0, rt.duration, DT).tolist()

        def ruckig_run() -> None:
            for t in ts:
                rt.at_time(t)

        r_total = median_time(ruckig_run, max(3, args.repeat // 5))
        ruckig_stats = {
            "plan_us": plan * 1e6,
            "duration_s": rt.duration,
            "at_time_per_sample_us": r_total / len(ts) * 1e6,
            "note": "ruckig samples the pose only; cableref's per-sample figures include IK",
        }
    except ImportError:
        ruckig_stats = {"skipped": "ruckig not installed (pip install ruckig)"}

    # a 1 ms loop: next_into once per period, sleeping until the next deadline
    sp = traj.sampler(DT)
    compute: list[float] = []
    periods: list[float] = []
    missed = 0
    cycles = int(args.loop_s / DT)
    next_deadline = time.perf_counter()
    last = None
    for _ in range(cycles):
        now = time.perf_counter()
        if last is not None:
            periods.append(now - last)
        last = now
        t0 = time.perf_counter()
        if sp.next_into(out) is None:
            sp = traj.sampler(DT)
            sp.next_into(out)
        compute.append(time.perf_counter() - t0)
        next_deadline += DT
        slack = next_deadline - time.perf_counter()
        if slack > 0.0002:
            time.sleep(slack - 0.0002)
        while time.perf_counter() < next_deadline:
            pass
        if time.perf_counter() - next_deadline > DT:
            missed += 1

    print(
        json.dumps(
            {
                "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                "python": platform.python_version(),
                "move": {"duration_s": DURATION, "dt_s": DT, "samples": n, "cables": 8},
                "numpy_max_length_deviation_m": max_dev,
                "numpy_max_velocity_deviation_m_s": max_dev_v,
                "cableref_batch_ms": batch * 1e3,
                "cableref_batch_per_sample_us": batch / n * 1e6,
                "cableref_cycle_per_call_us": cycle * 1e6,
                "numpy_batch_ms": numpy_t * 1e3,
                "ratio_numpy_over_cableref_batch": numpy_t / batch,
                "ruckig": ruckig_stats,
                "loop_1ms": {
                    "cycles": cycles,
                    "compute_us": {
                        "p50": pct(compute, 50) * 1e6,
                        "p99": pct(compute, 99) * 1e6,
                        "max": max(compute) * 1e6,
                    },
                    "period_ms": {
                        "p50": pct(periods, 50) * 1e3,
                        "p99": pct(periods, 99) * 1e3,
                        "max": max(periods) * 1e3,
                    },
                    "late_by_more_than_a_cycle": missed,
                },
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
