"""The estimator's extended Kalman filter (MODEL.md §7, ``src/model/estimator/``) with
filterpy's ``ExtendedKalmanFilter`` on the numpy model of ``reduced.py``, built from the
tensors and settings ``examples/export_estimate.rs`` exports, run on the measurement sequence
it exports and checked against the estimates it exports; then timed per tick.

The same filter, step for step:
- state ``x = [q, q̇]`` (``q = [θm, θ, z]``), at rest at the start, ``P₀`` diagonal from the
  initial standard deviations (mode ``i``'s deflection std that of the first times
  ``(ω₁/ωᵢ)²``, over the largest tip weight; its rate that times ``ωᵢ``), as ``Estimator::new``;
- transition ``Φ(x, τ)``: one physics step of the twin's integrator, the 2-stage
  Gauss–Legendre method with the twin's sub-step count, from ``p = M(q) q̇`` to
  ``q̇ = M(q)⁻¹ p`` at the end, the torque held (``Integrator::advance_state``). Its stage
  equations are solved here in the ``(q, p)`` form (simplified Newton with the iteration
  matrix at rest) until the correction stops shrinking: the same collocation solution the
  twin's velocity-form solve converges to (to its 1e-13 stopping rule). ``reduced.py``'s RK4
  step is a different map (4e-4 σ from it in one step, ``rk4_step_difference``) and cannot
  give the same numbers;
- ``F = ∂Φ/∂x``, ``G = ∂Φ/∂τ`` by central differences with the twin's steps
  (``transition.rs``: ``εⱼ = 1e-4 · max(|xⱼ|, sⱼ)``, ``sⱼ`` 0.1 rad, 1 rad/s, 1e-3 of tip
  deflection per mode over its tip weight and that times ``ωᵢ``; torque ``1e-4 · max(|τ|, 0.1)``);
- ``Q = (σ_τ²/h) G Gᵀ`` plus each coordinate's white acceleration noise discretised exactly,
  ``σᵢ² [[h³/3, h²/2], [h²/2, h]]`` (the modes' density given at the tip, over the largest
  tip weight);
- the two encoders, ``h(x) = [θm, θ]``, ``R = diag(σ² + resolution²/12)``; filterpy's update
  is the Joseph form ``P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ``;
- ``P`` symmetrised after the prediction and after the update, as ours.

Usage: ekf.py ESTIMATE.json [OUT.json] [--floor]  (exit status 1 when the numbers disagree)
Without filterpy installed the same predict/update equations run on plain numpy
(``NumpyEKF``, filterpy's formulas), so the check runs on any venv with numpy.
"""

import json
import statistics
import sys
import time

import numpy as np

from reduced import Model

try:
    from filterpy.kalman import ExtendedKalmanFilter
except ImportError:  # pragma: no cover - exercised where filterpy is absent
    ExtendedKalmanFilter = None

# Gauss–Legendre 2-stage Butcher tableau.
_S3 = np.sqrt(3.0) / 6.0
A = np.array([[0.25, 0.25 - _S3], [0.25 + _S3, 0.25]])
C = A.sum(axis=1)
D = np.linalg.solve(A.T, [0.5, 0.5])
# Stage solve: block-wise relative correction regarded as converged (the twin stops at 1e-13).
CONVERGED = 1e-15
RELATIVE_STEP = 1e-4
# Agreement required: the largest |Δxᵢ| and |Δσᵢ| over the sequence, relative to our σᵢ.
# Not 1e-6: the stage solve is exact only to rounding (the twin stops at 1e-13 of each block;
# here the correction of the modal block stalls near 1e-12 of it, the momenta's rounding
# through the iteration matrix), and the Jacobians divide that by ε = 1e-4 of a coordinate's
# size, so each step's F carries ~1e-7..1e-6 of rounding (transition.rs) that P accumulates
# over the filter's memory; any rounding difference in x (1e-16) re-draws that noise at the
# next step. Measured (2026-12-22): two runs of this filter that differ only in the stage
# predictor (``--floor``), both converged, disagree by 2.4e-6 σ in the state and 2.6e-6 in σ;
# filterpy against NumpyEKF (the same formulas, other rounding: 6e-11 after one step, 8e-9
# after two) by 5.0e-6 and 2.9e-6; ours against this filter by 4.6e-6 and 6.1e-6. A wrong
# model shows far above it: one step of reduced.py's RK4 instead of Gauss–Legendre moves
# the state by 4e-4 σ.
STATE_TOL = 2e-5


class GaussLegendre:
    """The twin's integrator step on ``reduced.Model``: ``substeps`` Gauss–Legendre sub-steps
    per physics step, stage equations in ``(q, p)`` solved to convergence."""

    def __init__(self, model, predict=True):
        self.model = model
        d = model.n + 2
        self.d = d
        m0 = np.zeros((d, d))
        m0[0, 0] = model.jm
        m0[1, 1] = model.j0
        m0[1, 2:] = m0[2:, 1] = model.c
        m0[2:, 2:] = model.mj
        k0 = np.zeros((d, d))
        k0[:2, :2] = model.k * np.array([[1.0, -1.0], [-1.0, 1.0]])
        k0[2:, 2:] = model.kz
        jac = np.zeros((2 * d, 2 * d))
        jac[:d, d:] = np.linalg.inv(m0)
        jac[d:, :d] = -k0
        self.hs = model.h / model.substeps
        it = np.eye(4 * d) - self.hs * np.kron(A, jac)
        self.newton = np.linalg.inv(it)
        self.starts = np.array([0, 2, d, d + 2])
        self.predict = predict
        self.evaluations = 0

    def substep(self, y, tau):
        s = 2 * self.d
        hs = self.hs
        f = self.model.rhs
        if self.predict:
            # Stages predicted along the start derivative.
            f0 = f(y, tau)
            z = np.concatenate([C[0] * hs * f0, C[1] * hs * f0])
            self.evaluations += 1
        else:
            z = np.zeros(2 * s)
        last = np.inf
        for _ in range(60):
            f1 = f(y + z[:s], tau)
            f2 = f(y + z[s:], tau)
            self.evaluations += 2
            res = np.concatenate([hs * (A[0, 0] * f1 + A[0, 1] * f2),
                                  hs * (A[1, 0] * f1 + A[1, 1] * f2)]) - z
            dz = self.newton @ res
            # Block-wise relative size of the correction: angles, z, their momenta.
            num = np.maximum.reduceat(np.abs(dz).reshape(2, s).max(axis=0), self.starts)
            den = np.maximum.reduceat(np.maximum(np.abs(y), np.abs(z).reshape(2, s).max(axis=0)),
                                      self.starts)
            err = float((num / np.maximum(den, np.finfo(float).tiny)).max())
            z += dz
            # Converged, or at the rounding floor: the correction no longer contracts.
            if err < CONVERGED or (err < 1e-10 and err > 0.1 * last):
                # y₁ = y₀ + Σ dᵢ Zᵢ with dᵀ = bᵀA⁻¹: the collocation update h Σ bᵢ F(Yᵢ).
                return y + D[0] * z[:s] + D[1] * z[s:]
            last = err
        raise RuntimeError("Gauss-Legendre stage solve did not converge")

    def advance_state(self, x, tau):
        """``Φ(x, τ)`` for ``x = [q, q̇]``: one physics step, velocities in and out."""
        d = self.d
        q, qdot = x[:d], x[d:]
        y = np.concatenate([q, self.model.momenta(q, qdot)])
        for _ in range(self.model.substeps):
            y = self.substep(y, tau)
        return np.concatenate([y[:d], self.model.velocities(y[:d], y[d:])])


class Transition:
    """``Φ``, its central-difference Jacobians and the process noise, as ``transition.rs``."""

    def __init__(self, red, settings, step, predict=True):
        self.model = Model(red)
        self.step = step
        n = red["modes"]
        d = n + 2
        tip = np.array(red["tip_w"])
        tip_max = np.abs(tip).max()
        omega = 2 * np.pi * np.array(red["retained_hz"][:n])
        scale = np.zeros(2 * d)
        scale[[0, 1]] = 0.1
        scale[[d, d + 1]] = 1.0
        per_tip = 1.0 / np.maximum(np.abs(tip), 1e-3 * tip_max)
        scale[2:d] = 1e-3 * per_tip
        scale[d + 2:] = 1e-3 * per_tip * omega
        self.scale = scale
        modal = settings["modal_acceleration_noise"]
        modal = modal * n if len(modal) == 1 else modal
        self.accel_noise = np.concatenate([settings["rigid_acceleration_noise"],
                                           np.array(modal) / tip_max])
        self.torque_noise = settings["torque_noise"]
        self.omega, self.tip_max = omega, tip_max
        self.integrator = GaussLegendre(self.model, predict)

    def linearise(self, x, tau):
        """``(Φ(x, τ), F, G)``."""
        s = len(x)
        phi = self.integrator.advance_state
        f = np.empty((s, s))
        for j in range(s):
            eps = RELATIVE_STEP * max(abs(x[j]), self.scale[j])
            plus, minus = x.copy(), x.copy()
            plus[j] += eps
            minus[j] -= eps
            f[:, j] = (phi(plus, tau) - phi(minus, tau)) / (2 * eps)
        eps = RELATIVE_STEP * max(abs(tau), 0.1)
        g = (phi(x, tau + eps) - phi(x, tau - eps)) / (2 * eps)
        return phi(x, tau), f, g

    def process_noise(self, g, dt):
        d = len(g) // 2
        q = (self.torque_noise ** 2 / dt) * np.outer(g, g)
        for i, sigma in enumerate(self.accel_noise):
            v = sigma * sigma
            q[i, i] += v * dt ** 3 / 3
            q[i, d + i] += v * dt ** 2 / 2
            q[d + i, i] += v * dt ** 2 / 2
            q[d + i, d + i] += v * dt
        return q


class NumpyEKF:
    """filterpy's ``ExtendedKalmanFilter`` predict/update equations on plain numpy, for a venv
    without filterpy (the same attributes and formulas, Joseph-form update)."""

    def __init__(self, dim_x, dim_z):
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self._I = np.eye(dim_x)

    def predict_x(self, u=0):
        self.x = self.F @ self.x

    def predict(self, u=0):
        self.predict_x(u)
        self.P = self.F @ self.P @ self.F.T + self.Q

    def update(self, z, HJacobian, Hx, R=None):
        R = self.R if R is None else R
        H = HJacobian(self.x)
        PHT = self.P @ H.T
        S = H @ PHT + R
        K = PHT @ np.linalg.inv(S)
        self.x = self.x + K @ (z - Hx(self.x))
        I_KH = self._I - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T


def initial_covariance(tr, settings, d):
    n = d - 2
    p = np.zeros(2 * d)
    a, w = settings["initial_angle_std"], settings["initial_speed_std"]
    p[[0, 1]] = a * a
    p[[d, d + 1]] = w * w
    z = settings["initial_tip_deflection_std"] / tr.tip_max * (tr.omega[0] / tr.omega[:n]) ** 2
    p[2:d] = z * z
    p[d + 2:] = (z * tr.omega) ** 2
    return np.diag(p)


class Filter:
    """The estimator on filterpy: the transition sets ``F`` and ``Q`` and the predicted state
    before each ``predict``; the encoders update through ``update``."""

    def __init__(self, export, use_filterpy=True, predict=True):
        red, settings = export["reduced"], export["settings"]
        self.h = red["step_s"]
        self.tr = Transition(red, settings, self.h, predict)
        d = red["modes"] + 2
        self.d = d
        cls = ExtendedKalmanFilter if use_filterpy and ExtendedKalmanFilter else NumpyEKF
        self.backend = "filterpy" if cls is not NumpyEKF else "numpy"
        ekf = cls(dim_x=2 * d, dim_z=2)
        ekf.x = np.zeros((2 * d, 1))
        ekf.P = initial_covariance(self.tr, settings, d)
        var = np.array(settings["encoder_noise_std"]) ** 2 + np.array(settings["encoder_resolution"]) ** 2 / 12
        ekf.R = np.diag(var)
        self._next = None
        ekf.predict_x = lambda u=0: setattr(ekf, "x", self._next)
        self.ekf = ekf
        hm = np.zeros((2, 2 * d))
        hm[0, 0] = hm[1, 1] = 1.0
        self.H = hm

    def predict(self, tau):
        ekf = self.ekf
        x = ekf.x[:, 0]
        phi, f, g = self.tr.linearise(x, tau)
        self._next = phi.reshape(-1, 1)
        ekf.F = f
        ekf.Q = self.tr.process_noise(g, self.h)
        ekf.predict()
        ekf.P = 0.5 * (ekf.P + ekf.P.T)

    def update(self, encoders):
        ekf = self.ekf
        hm = self.H
        ekf.update(np.reshape(encoders, (2, 1)), lambda _x: hm, lambda x: hm @ x)
        ekf.P = 0.5 * (ekf.P + ekf.P.T)

    def state(self):
        return self.ekf.x[:, 0].copy(), np.sqrt(np.maximum(np.diag(self.ekf.P), 0.0))


def rk4_step_difference(export):
    """How far ``reduced.py``'s RK4 step at the same step and sub-steps lands from the
    Gauss–Legendre step, over the exported estimates' states, in each coordinate's
    standard deviation: why the check needs the twin's own scheme."""
    model = Model(export["reduced"])
    gl = GaussLegendre(model)
    d = model.n + 2
    hs = model.h / model.substeps
    worst = 0.0
    states = export["estimate"]["state"]
    stds = export["estimate"]["std"]
    torques = export["sequence"]["torque"]
    for k in range(0, len(states) - 1, 25):
        x, tau = np.array(states[k]), torques[k + 1]
        y = np.concatenate([x[:d], model.momenta(x[:d], x[d:])])
        for _ in range(model.substeps):
            k1 = model.rhs(y, tau)
            k2 = model.rhs(y + 0.5 * hs * k1, tau)
            k3 = model.rhs(y + 0.5 * hs * k2, tau)
            k4 = model.rhs(y + hs * k3, tau)
            y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        rk4 = np.concatenate([y[:d], model.velocities(y[:d], y[d:])])
        worst = max(worst, float((np.abs(rk4 - gl.advance_state(x, tau)) / np.array(stds[k + 1])).max()))
    return worst


def run(export, use_filterpy=True, predict=True):
    """The filter over the exported sequence: the state and σ after each tick, and the
    per-tick times (s) of prediction and update."""
    flt = Filter(export, use_filterpy, predict)
    seq = export["sequence"]
    xs, ss, t_predict, t_update = [], [], [], []
    for tau, enc in zip(seq["torque"], seq["encoders"]):
        t0 = time.perf_counter()
        flt.predict(tau)
        t1 = time.perf_counter()
        flt.update(enc)
        t2 = time.perf_counter()
        t_predict.append(t1 - t0)
        t_update.append(t2 - t1)
        x, s = flt.state()
        xs.append(x)
        ss.append(s)
    return flt, np.array(xs), np.array(ss), t_predict, t_update


def largest(xs, ss, ref_x, ref_s, over_s):
    """Largest |Δx| and |Δσ|, each coordinate relative to its σ ``over_s``."""
    return float((np.abs(xs - ref_x) / over_s).max()), float((np.abs(ss - ref_s) / over_s).max())


def check(export, use_filterpy=True, floor=False):
    """Runs the exported sequence; the largest differences from our estimates, each
    coordinate relative to our σ, and the per-tick medians (s). With ``floor``, runs it a
    second time with the stage solve started from zero instead of the predictor (the same
    converged solution, a different rounding) and gives the two runs' own largest
    differences: the rounding floor of the comparison (see ``STATE_TOL``)."""
    ours_x = np.array(export["estimate"]["state"])
    ours_s = np.array(export["estimate"]["std"])
    flt, xs, ss, t_predict, t_update = run(export, use_filterpy)
    dx, ds = largest(xs, ss, ours_x, ours_s, ours_s)
    ticks = [a + b for a, b in zip(t_predict, t_update)]
    out = {
        "backend": flt.backend,
        "steps": len(ticks),
        "modes": flt.d - 2,
        "substeps": flt.tr.model.substeps,
        "state_diff_over_std": dx,
        "std_rel_diff": ds,
        "tolerance": STATE_TOL,
        "rk4_step_diff_over_std": rk4_step_difference(export),
        "predict_s_median": statistics.median(t_predict),
        "update_s_median": statistics.median(t_update),
        "tick_s_median": statistics.median(ticks),
        "rhs_evaluations_per_tick": flt.tr.integrator.evaluations / len(ticks),
    }
    if floor:
        _, xs2, ss2, _, _ = run(export, use_filterpy, predict=False)
        out["floor_state_diff_over_std"], out["floor_std_rel_diff"] = largest(xs2, ss2, xs, ss, ours_s)
    out["agree"] = dx < STATE_TOL and ds < STATE_TOL
    return out


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    with open(args[0]) as f:
        export = json.load(f)
    out = check(export, floor="--floor" in sys.argv)
    text = json.dumps(out, indent=1)
    if len(args) > 1:
        with open(args[1], "w") as f:
            f.write(text)
    print(text)
    sys.exit(0 if out["agree"] else 1)


if __name__ == "__main__":
    main()
