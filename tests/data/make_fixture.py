"""Write ``fixture.npz``: the outputs of a broad set of public calls, to the bit.

The fixture was made from a wheel of main at commit 596e598, before the flight kernel was
reshaped; ``tests/test_fixture.py`` recomputes every entry with the installed build and compares
them exactly. Regenerate it only when a result is *meant* to change, and say so in the commit.

    python tests/data/make_fixture.py            # writes tests/data/fixture.npz
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable, Dict

import numpy as np

import quadrs as qr

OUT = Path(__file__).with_name("fixture.npz")


def _solution(result: Any) -> np.ndarray:
    """X of ``care``/``dare``: the whole result before they returned python-control's (X, L, G)."""
    return np.asarray(result[0] if isinstance(result, tuple) else result)


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def linear(out: Dict[str, np.ndarray]) -> None:
    for name in ("f450", "crazyflie"):
        for layout in ("+", "x"):
            p = qr.QuadParams.preset(name, layout=layout)
            tag = f"{name}_{'plus' if layout == '+' else 'x'}"
            s3 = qr.model_3dof(p)
            s6 = qr.model_6dof(p)
            s6r = qr.model_6dof(p, inputs="rotor")
            for s, m in (("m3", s3), ("m6", s6), ("m6r", s6r)):
                out[f"lin/{tag}/{s}/A"] = m.A
                out[f"lin/{tag}/{s}/B"] = m.B
                for method in ("zoh", "euler", "tustin"):
                    d = m.discretize(0.01, method=method)
                    out[f"lin/{tag}/{s}/{method}/A"] = d.A
                    out[f"lin/{tag}/{s}/{method}/B"] = d.B
    p = qr.QuadParams.preset("f450")
    s6 = qr.model_6dof(p)
    d = s6.discretize(0.01)
    r = _rng(1)
    u = r.normal(scale=1e-2, size=(300, 4))
    x0 = r.normal(size=12)
    tr = d.simulate(u, x0=x0)
    out["lin/sim/x"], out["lin/sim/y"] = tr.x, tr.y
    tr = s6.simulate(u, x0, dt=0.01, method="rk4")
    out["lin/rk4/x"], out["lin/rk4/y"] = tr.x, tr.y
    X0 = r.normal(size=(37, 12))
    out["lin/prop/shared"] = d.propagate(u, X0)
    U = r.normal(scale=1e-2, size=(37, 300, 4))
    out["lin/prop/perrun"] = d.propagate(U, X0)
    out["lin/prop/const"] = d.propagate(np.array([1e-3, 0, 2e-4, 0]), X0, steps=250)
    out["lin/sim/batch"] = d.simulate(U[:5], x0=X0[:5]).x
    out["lin/prop/rk4"] = s6.propagate(u, X0, dt=0.01, method="rk4")
    s3 = qr.model_3dof(p)
    out["lin/prop/m3"] = s3.discretize(0.005).propagate(r.normal(scale=1e-2, size=(200, 4)), r.normal(size=(9, 6)))


def nonlinear(out: Dict[str, np.ndarray]) -> None:
    for name, layout in (("f450", "+"), ("crazyflie", "x")):
        p = qr.QuadParams.preset(name, layout=layout)
        tag = f"{name}_{'plus' if layout == '+' else 'x'}"
        nl = qr.NonlinearQuad(p)
        r = _rng(2)
        x = r.normal(scale=0.3, size=12)
        F = p.hover_force * (1 + r.normal(scale=0.1, size=4))
        out[f"nl/{tag}/deriv"] = nl.derivative(x, F)
        Fs = p.hover_force * (1 + r.normal(scale=0.2, size=(400, 4)))
        x0 = r.normal(scale=0.2, size=12)
        tr = nl.simulate(Fs, x0, dt=2e-3)
        out[f"nl/{tag}/sim/x"] = tr.x
        out[f"nl/{tag}/sim/sat"] = np.asarray(tr.saturated_steps)
        X0 = r.normal(scale=0.3, size=(29, 12))
        X0[3, 7] = 1.55  # near the singularity: some runs freeze
        X0[4, 10] = 40.0
        xf, status, step, sat = nl.propagate(Fs, X0, dt=2e-3, return_status=True)
        out[f"nl/{tag}/prop/x"] = xf
        out[f"nl/{tag}/prop/status"] = np.asarray(status).astype("U10")
        out[f"nl/{tag}/prop/step"] = np.asarray(step)
        out[f"nl/{tag}/prop/sat"] = np.asarray(sat)
        Fp = p.hover_force * (1 + r.normal(scale=0.2, size=(29, 100, 4)))
        out[f"nl/{tag}/prop/perrun"] = nl.propagate(Fp, X0 * 0.5, dt=2e-3)
        out[f"nl/{tag}/prop/const"] = nl.propagate(np.full(4, p.hover_force * 1.01), X0 * 0.5, dt=2e-3, steps=300)
        w = qr.NonlinearQuad(p, inputs="wrench")
        W = np.tile([p.mass * p.g, 1e-4, -2e-4, 1e-5], (300, 1))
        out[f"nl/{tag}/wrench"] = w.simulate(W, X0[0] * 0.5, dt=2e-3).x
        lin = qr.linearize(p, x_eq=r.normal(scale=0.2, size=12), u_eq=F)
        out[f"nl/{tag}/jac/A"], out[f"nl/{tag}/jac/B"] = lin.A, lin.B


def control(out: Dict[str, np.ndarray]) -> None:
    for name in ("f450", "crazyflie"):
        p = qr.QuadParams.preset(name)
        Q, R = qr.default_weights(p)
        out[f"ctl/{name}/Q"], out[f"ctl/{name}/R"] = Q, R
        s6 = qr.model_6dof(p)
        K, S, E = qr.lqr(s6, Q, R)
        out[f"ctl/{name}/lqr/K"], out[f"ctl/{name}/lqr/S"] = K, S
        Kd, Sd, Ed = qr.dlqr(s6.discretize(2e-3), Q, R)
        out[f"ctl/{name}/dlqr/K"], out[f"ctl/{name}/dlqr/S"] = Kd, Sd
        s3 = qr.model_3dof(p)
        out[f"ctl/{name}/care3"] = _solution(qr.care(s3.A, s3.B, np.eye(6), np.eye(4)))
        d3 = s3.discretize(0.01)
        out[f"ctl/{name}/dare3"] = _solution(qr.dare(d3.A, d3.B, np.eye(6), np.eye(4)))
        out[f"ctl/{name}/poles"] = qr.closed_loop_poles(s6.discretize(2e-3), Kd)


def closed_loop(out: Dict[str, np.ndarray]) -> None:
    for name in ("f450", "crazyflie"):
        p = qr.QuadParams.preset(name)
        Q, R = qr.default_weights(p)
        K, _, _ = qr.dlqr(qr.model_6dof(p).discretize(2e-3), Q, R)
        r = _rng(3)
        for plant in ("nonlinear", "linear"):
            tag = f"cl/{name}/{plant}"
            cl = qr.closed_loop(p, K, plant=plant, x0=np.zeros(12), reference=(1, 1, -1, 0.3), dt=2e-3, steps=600)
            out[f"{tag}/x"], out[f"{tag}/u"], out[f"{tag}/F"] = cl.x, cl.u, cl.F
            out[f"{tag}/sat"] = cl.saturated
            X0 = r.normal(scale=0.4, size=(13, 12))
            X0[0, 6] = 1.45  # outside the envelope from the start
            X0[1, 7], X0[1, 10] = 1.2, 30.0  # leaves it in flight
            ptrue = [p.replace(mass=p.mass * (1 + 0.1 * k / 13)) for k in range(13)]
            cl = qr.closed_loop(p, K, plant=plant, x0=X0, reference=(0.5, -0.5, -1, 0), dt=2e-3, steps=300,
                                control_every=2, p_true=ptrue)
            out[f"{tag}/batch/x"], out[f"{tag}/batch/F"] = cl.x, cl.F
            out[f"{tag}/batch/status"] = np.asarray(cl.status).astype("U10")
            out[f"{tag}/batch/step"] = np.asarray(cl.status_step)
            out[f"{tag}/batch/satsteps"] = np.asarray(cl.saturated_steps)
            ref = np.zeros((400, 4))
            ref[100:, 0] = 1.0
            cl = qr.closed_loop(p, K, plant=plant, x0=X0[1] * 0.3, reference=ref, dt=2e-3, steps=400,
                                feedforward=np.array([0.01, 0, 0, 0]), full=False)
            out[f"{tag}/series/x"] = cl.x


def montecarlo(out: Dict[str, np.ndarray]) -> None:
    for name, plant in (("f450", "nonlinear"), ("crazyflie", "nonlinear"), ("f450", "linear")):
        p = qr.QuadParams.preset(name)
        tag = f"mc/{name}/{plant}"
        mc = qr.MonteCarlo(
            params=p, plant=plant, reference=(0.2, -0.1, -0.5, 0.1), dt=2e-3, steps=300, runs=2100, seed=11,
            dispersion=qr.Dispersion(mass=0.1, inertia=0.1, arm=0.05, yaw_coeff=0.05,
                                     max_rotor_force=0.05 if p.max_rotor_force else 0.0),
            initial=qr.InitialState(mean=np.zeros(12), std=[0.3] * 3 + [0.1] * 3 + [0.3] * 3 + [1.5] * 3),
            disturbance=qr.Disturbance(force_std=0.02 * p.mass * p.g, torque_std=1e-4 if name == "f450" else 1e-7),
            envelope=qr.Envelope(max_tilt=0.8, max_position=1.5),  # some runs leave it
        )
        res = mc.run(keep=5, threads=2)
        for k in ("final", "mean", "std", "min", "max", "count", "trajectories", "status_step",
                  "saturated_steps", "max_tilt"):
            out[f"{tag}/{k}"] = np.asarray(getattr(res, k))
        out[f"{tag}/status"] = np.asarray(res.status).astype("U10")
        for k, v in sorted(res.samples.items()):
            out[f"{tag}/samples/{k}"] = np.asarray(v)
        for k, v in sorted(res.metrics.items()):
            a = np.asarray(v)
            if a.dtype.kind in "biuf":
                out[f"{tag}/metrics/{k}"] = a
    p = qr.QuadParams.preset("f450")
    r = _rng(4)
    n = 1003
    samples = {"mass": p.mass * (1 + 0.05 * r.uniform(-1, 1, n)), "x0": r.normal(scale=0.2, size=(n, 12))}
    mc = qr.MonteCarlo(params=p, plant="nonlinear", controller=qr.LQR(discrete=False), reference=np.zeros(12),
                       dt=4e-3, steps=200, seed=5, samples=samples, control_every=2,
                       dispersion=qr.Dispersion(inertia=0.2, kind="normal"),
                       envelope=qr.Envelope(max_tilt=0.6, max_position=2.0))
    res = mc.run(keep=3)
    for k in ("final", "mean", "std", "min", "max", "count", "trajectories", "status_step", "max_tilt"):
        out[f"mc/samples/{k}"] = np.asarray(getattr(res, k))
    out["mc/samples/status"] = np.asarray(res.status).astype("U10")


SECTIONS: Dict[str, Callable[[Dict[str, np.ndarray]], None]] = {
    "lin": linear,
    "nl": nonlinear,
    "ctl": control,
    "cl": closed_loop,
    "mc": montecarlo,
}


def compute() -> Dict[str, np.ndarray]:
    out: Dict[str, np.ndarray] = {}
    for fn in SECTIONS.values():
        fn(out)
    return out


if __name__ == "__main__":
    data = compute()
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT} ({len(data)} arrays, {OUT.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)
