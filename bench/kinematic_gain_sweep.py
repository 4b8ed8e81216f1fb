"""Empirical companion to ``mdms analyse circle``: is the kinematic field stable at every gain?

Theory of operation
-------------------
The paper (§4.3.3) proves, by the circle criterion, that the orientation loop under the
kinematic rotational field (eq. 65) is stable for ``K'_theta`` below the bound of eq. 73,
and conjectures that it is stable at *all* gains. This script runs closed-loop rotations
with ideal wheels (no firmware, no network, ideal sensing at every plant step) directly on
``plant.Plant`` with ``firmware.fields.kinematic_rotational``:

    V_i = kinematic_rotational(X_i - X_cm, tau_d = K_theta (theta_r - theta), alpha)

at ``K'_theta = alpha K_theta`` = 1x, 10x, 100x, 1000x, 10000x the eq. 73 bound, for the
box at several positions relative to the lattice (including the configurations where the
sweep found k1 and k2), optionally with the position loop (uniform field, eq. 53) moving
the object at the same time so that ``phi`` is time-varying ("translating" runs).

For every run it reports the final error, the peak overshoot (fraction of the initial
error on the other side of zero), the 2 % settle time and the number of support changes.

**Numerical vs physical.** ``Plant.step(V)`` holds V over the step, so the loop is a
sampled-data controller at rate ``1/dt`` (zero-order hold). For a constant ``phi`` its
exact discretisation (``omega' = (phi/J)(K' e_k - omega)`` with ``e_k`` held) is unstable
once ``K' dt`` exceeds about 2 (the discrete-integrator limit; computed exactly per gain
below from the eigenvalues of the ZOH map). A run that diverges at ``dt`` is therefore
re-run at ``dt/2``, ``dt/4``, ...: if it then converges the instability was numerical
(sampling), not a property of the continuous-time loop. In continuous time with the CM at
rest (the kinematic field applies no force, eq. 63-64) ``phi`` is a function of ``theta``
alone and ``V = J omega^2/2 + K' int_0^theta phi(s) s ds`` is a Lyapunov function
(``V' = -phi omega^2``), so the conjecture holds there for every gain.

**The sweep file.** ``scenarios/sweeps/kinematic_gain.toml`` runs the rotate grid of this
script (positions x gains x plant steps) through the emulator itself — the scenario
schema, the orchestrator and ``supervisor.controller`` with ideal sensing at every plant
step, rather than the loop written out below — with ``mdms sweep``, its tables and its
stability chart. This script stays for what a sweep does not do: the zero-order-hold
critical gains, the automatic re-runs at smaller ``dt``, the translating runs' traces,
overshoot and settling times.

Usage: ``.venv/bin/python bench/kinematic_gain_sweep.py [--out DIR] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import expm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import plant
from firmware import fields
from supervisor.analysis import circle

W_BOX, H_BOX, MASS, MU, S = 0.37, 0.25, 1.0, 5.0, 0.12
ALPHA = 1.0
THETA_R = 0.1  # target orientation, rad (not lattice-aligned: see the report on theta_r = 0)
THETA0 = THETA_R + 0.5  # initial orientation, rad (error 0.5 rad)


def zoh_critical_gain(phi: float, J: float, dt: float) -> float:
    """Smallest K' at which the ZOH-sampled loop with constant phi is unstable."""

    def rho(K: float) -> float:
        lam = phi / J
        # continuous: theta' = omega, omega' = -lam omega + lam K' u, u = -theta_k held
        A = np.array([[0.0, 1.0, 0.0], [0.0, -lam, lam * K], [0.0, 0.0, 0.0]])
        E = expm(A * dt)
        Ad = E[:2, :2] + E[:2, 2:3] @ np.array([[-1.0, 0.0]])
        return float(np.max(np.abs(np.linalg.eigvals(Ad))))

    lo, hi = 1.0, 1.0
    while rho(hi) < 1.0:
        lo, hi = hi, hi * 2.0
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    return hi


def run(obj, layout, pose, K, dt, duration, target=None, kf=40.0, theta_r=THETA_R):
    """One closed-loop run; returns a dict of metrics and the (t, theta - theta_r) trace."""
    p = plant.Plant(layout, [obj], [pose], MU, "viscous", dt)
    pos = layout.positions
    t_hist, th_hist = [0.0], [pose[2] - theta_r]
    n = round(duration / dt)
    diverged = False
    for _ in range(n):
        x, y, th = p.state[0, :3]
        rel = pos - (x, y)
        V = fields.kinematic_rotational(rel, K / ALPHA * (theta_r - th), ALPHA)
        if target is not None:
            # position loop (eq. 67): f = K_f (x_r - x), through the uniform field (eq. 53)
            f = kf * (np.asarray(target) - (x, y))
            V = V + fields.uniform(rel, f, MU, obj.weight)
        p.step(V)
        th = float(p.state[0, 2]) - theta_r
        t_hist.append(p.t)
        th_hist.append(th)
        if not math.isfinite(th) or abs(th) > 20.0:
            diverged = True
            break
        if p.status[0] != "moving":
            break
    t = np.array(t_hist)
    th = np.array(th_hist)
    e0 = abs(pose[2] - theta_r)
    over = float(max(0.0, np.max(-np.sign(pose[2] - theta_r) * th) / e0))
    out_band = np.nonzero(np.abs(th) > 0.02 * e0)[0]
    settle = float(t[out_band[-1] + 1]) if len(out_band) and out_band[-1] + 1 < len(t) else math.inf
    final = float(abs(th[-1]))
    ok = (not diverged) and final < 1e-3 * e0 and p.status[0] == "moving"
    return {
        "converged": bool(ok),
        "diverged": bool(diverged),
        "final_error": final,
        "max_abs_theta": float(np.max(np.abs(th))),
        "overshoot": over,
        "settle_time": settle,
        "support_changes": int(p.n_support_changes[0]),
        "status": p.status[0],
        "stop_reason": p.stop_reason[0],
        "trace": (t, th),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="mdms-out/kinematic_gain_sweep")
    ap.add_argument("--quick", action="store_true", help="fewer positions and gains")
    ap.add_argument("--dt", type=float, default=1e-3)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    obj = plant.RigidObject("box", plant.Shape.rectangle(W_BOX, H_BOX), MASS)
    t0 = time.perf_counter()
    res = circle.circle_criterion(obj, S, MU, alpha=ALPHA, grid=8)
    print(res)
    print(f"  (sweep {time.perf_counter() - t0:.1f} s)")
    B = res.gain_bound_eq73
    J = obj.J
    layout = plant.ArrayLayout.grid(11, 11, S)
    o = 5 * S
    positions = {
        "on_cell": (0.0, 0.0),
        "half_x (k2 config)": (0.06, 0.0),
        "cell_centre": (0.06, 0.06),
        "k1 config": tuple(res.sector.argmin[:2]),
        "generic": (0.031, 0.047),
    }
    multiples = [1, 10, 100, 1000, 10000]
    if args.quick:
        positions = dict(list(positions.items())[:2])
        multiples = [1, 100]
    rows = []
    traces = {}
    for dt0 in (args.dt,):
        for pname, (dx, dy) in positions.items():
            for mode in ("rotate", "translate"):
                if mode == "translate" and pname not in ("on_cell", "generic"):
                    continue
                for mlt in multiples:
                    if mlt >= 10000 and (pname, mode) != ("half_x (k2 config)", "rotate"):
                        continue  # dt ~ 1/K' makes these slow: one configuration only
                    K = mlt * B
                    pose = (o + dx, o + dy, THETA0)
                    target = (o + dx + 0.17, o + dy + 0.11) if mode == "translate" else None
                    # slowest mode: decay phi/(2J) (k1: ~10 1/s) or the real pole ~K' (low gains)
                    duration = 3.0 if mode == "translate" else (1.0 if K > 100 else 2.0)
                    dt = dt0
                    attempts = []
                    while True:
                        r = run(obj, layout, pose, K, dt, duration, target)
                        attempts.append((dt, r))
                        if r["converged"] or r["status"] != "moving" or len(attempts) >= 3:
                            break
                        # halve dt, or jump to K' dt <= 1 (the ZOH limit is K' dt ~ 2)
                        dt = min(dt / 2.0, 2.0 ** math.floor(math.log2(1.0 / K)))
                    first = attempts[0][1]
                    last_dt, last = attempts[-1]
                    if first["converged"]:
                        verdict = "stable"
                    elif last["converged"]:
                        verdict = f"numerical (stable at dt={last_dt:.3g})"
                    elif last["status"] != "moving":
                        verdict = f"plant stopped ({last['status']}: {last['stop_reason']})"
                    else:
                        verdict = f"unstable at every dt tried (down to {last_dt:.3g})"
                    crit = {
                        "k1": zoh_critical_gain(res.k1, J, dt0),
                        "k2": zoh_critical_gain(res.k2, J, dt0),
                    }
                    row = {
                        "position": pname,
                        "mode": mode,
                        "multiple": mlt,
                        "K_prime": K,
                        "dt": dt0,
                        "verdict": verdict,
                        "zoh_critical_K_at_k1": crit["k1"],
                        "zoh_critical_K_at_k2": crit["k2"],
                        "attempts": [
                            {k: v for k, v in a[1].items() if k != "trace"} | {"dt": a[0]}
                            for a in attempts
                        ],
                    }
                    rows.append(row)
                    traces[(pname, mode, mlt)] = attempts
                    f = first
                    print(
                        f"{pname:20s} {mode:9s} {mlt:6d}x K'={K:10.4g} dt={dt0:g}: "
                        f"{'conv' if f['converged'] else 'DIV ' if f['diverged'] else 'no  '} "
                        f"final={f['final_error']:.2e} over={f['overshoot']:.3f} "
                        f"settle={f['settle_time']:.3f}s sup.chg={f['support_changes']:5d} "
                        f"-> {verdict}"
                    )
    (out / "gain_sweep.json").write_text(
        json.dumps({"circle": res.to_dict(), "runs": rows}, indent=2, default=str)
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, mode_pos in zip(
        axes, [("half_x (k2 config)", "rotate"), ("generic", "translate")], strict=False
    ):
        pname, mode = mode_pos
        for mlt in multiples:
            key = (pname, mode, mlt)
            if key not in traces:
                continue
            for dt, r in traces[key]:
                t, th = r["trace"]
                ax.plot(t, th, lw=0.8, label=f"{mlt}x (K'={mlt * B:.3g}), dt={dt:g}")
        ax.set_ylim(-1.0, 1.0)
        ax.set_xlim(0, 1.5)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("theta (rad)")
        ax.set_title(f"kinematic field, {pname}, {mode}")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "gain_sweep_theta.png", dpi=110)
    plt.close(fig)
    print(f"wrote {out / 'gain_sweep.json'} and {out / 'gain_sweep_theta.png'}")
    print(
        f"ZOH critical K' (constant phi, dt={args.dt:g}): at k1 {rows[0]['zoh_critical_K_at_k1']:.4g}, "
        f"at k2 {rows[0]['zoh_critical_K_at_k2']:.4g} (K' dt = "
        f"{rows[0]['zoh_critical_K_at_k1'] * args.dt:.3g} / {rows[0]['zoh_critical_K_at_k2'] * args.dt:.3g})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
