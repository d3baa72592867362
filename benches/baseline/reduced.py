"""The twin's reduced nonlinear modal model (MODEL.md §5) in numpy, built from the very
tensors the crate computes (``examples/export_model.rs``), so both integrate the same model.

Hamiltonian form, ``q = [θm, θ, z]``, ``p = M(q) q̇``:
``q̇ = M⁻¹ p``, ``ṗ = ∂T/∂q|q̇ − ∂V/∂q + [τ, 0, 0…]``, with (n = len(z))
``M_θθ = J0 + zᵀ(Mw − G)z + ¼ zᵀH(z)z``, ``M_θz = c + S(·, z, z)``, ``M_zz = Mj + Y(z)``,
``R_ijk = Σ_l Q4_ijkl z_l``, ``Y_ij = Σ_k R_ikj z_k``, ``V = ½ zᵀKz z + ½ k (θm − θ)²``.

Two integrations of the bench's trajectory (3 N·m × 2 s, then 0.5 s free):
- ``fixed_step_rk4``: classical RK4 at the twin's step (1 ms) with the twin's sub-step count,
  torque held over each step: the loop a user would write;
- ``reference_solve_ivp``: ``scipy.integrate.solve_ivp`` (DOP853, tight tolerances), one
  segment per constant-torque interval, sampled at every step.
"""

import time

import numpy as np


class Model:
    """The exported tensors and the right-hand side of the Hamiltonian equations."""

    def __init__(self, red):
        n = red["modes"]
        self.n = n
        self.jm = red["motor_inertia"]
        self.k = red["joint_stiffness"]
        self.j0 = red["j0"]
        self.c = np.array(red["c"])
        self.mwg = np.array(red["mw_minus_g"]).reshape(n, n)
        self.mj = np.array(red["mj"]).reshape(n, n)
        self.kz = np.array(red["kz"]).reshape(n, n)
        self.s3 = np.array(red["s3"]).reshape(n, n, n)
        self.q4 = np.array(red["q4"]).reshape(n, n, n, n)
        self.h = red["step_s"]
        self.substeps = red["substeps"]

    def arm_mass(self, z):
        """Arm mass matrix over ``[θ, z]`` and the intermediate contractions."""
        n = self.n
        r = self.q4 @ z                        # R_ijk
        sz = self.s3 @ z                       # Sz_kj
        hz = np.einsum("ajk,k,j->a", r, z, z)  # (H z)_a
        m = np.empty((n + 1, n + 1))
        m[0, 0] = self.j0 + z @ self.mwg @ z + 0.25 * z @ hz
        m[0, 1:] = m[1:, 0] = self.c + sz @ z
        m[1:, 1:] = self.mj + np.einsum("ikj,k->ij", r, z)
        return m, r, sz, hz

    def momenta(self, q, qdot):
        m, *_ = self.arm_mass(q[2:])
        p = np.empty_like(q)
        p[0] = self.jm * qdot[0]
        p[1:] = m @ qdot[1:]
        return p

    def velocities(self, q, p):
        m, *_ = self.arm_mass(q[2:])
        v = np.empty_like(q)
        v[0] = p[0] / self.jm
        v[1:] = np.linalg.solve(m, p[1:])
        return v

    def rhs(self, y, tau):
        """``d(q, p)/dt`` at ``y = [q, p]`` under motor torque ``tau`` (N·m)."""
        d = self.n + 2
        q, p = y[:d], y[d:]
        z = q[2:]
        m, r, sz, hz = self.arm_mass(z)
        v = np.linalg.solve(m, p[1:])
        thd, zd = v[0], v[1:]
        spring = self.k * (q[0] - q[1])
        dy = np.empty_like(y)
        dy[0] = p[0] / self.jm
        dy[1:d] = v
        dy[d] = tau - spring
        dy[d + 1] = spring
        dy[d + 2 :] = (
            0.5 * thd * thd * (2 * self.mwg @ z + hz)
            + 2 * thd * (zd @ sz)
            + np.einsum("i,iaj,j->a", zd, r, zd)
            - self.kz @ z
        )
        return dy


def fixed_step_rk4(model, y0, torques):
    """RK4, ``model.substeps`` sub-steps per physics step; returns the states after each step."""
    hs = model.h / model.substeps
    out = np.empty((len(torques) + 1, len(y0)))
    out[0] = y = np.array(y0, dtype=float)
    f = model.rhs
    for i, tau in enumerate(torques):
        for _ in range(model.substeps):
            k1 = f(y, tau)
            k2 = f(y + 0.5 * hs * k1, tau)
            k3 = f(y + 0.5 * hs * k2, tau)
            k4 = f(y + hs * k3, tau)
            y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i + 1] = y
    return out


def reference_solve_ivp(model, y0, torques, rtol=1e-10, atol=1e-13):
    """solve_ivp (DOP853) over each constant-torque segment, sampled at every physics step."""
    # Imported here: the model alone needs numpy only (ekf.py's check runs on such a venv).
    import scipy.integrate
    torques = np.asarray(torques)
    out = [np.array(y0, dtype=float)]
    y = out[0]
    start = 0
    nfev = 0
    while start < len(torques):
        end = start
        while end < len(torques) and torques[end] == torques[start]:
            end += 1
        tau = float(torques[start])
        t_eval = model.h * np.arange(start + 1, end + 1)
        sol = scipy.integrate.solve_ivp(
            lambda _t, yy: model.rhs(yy, tau), (model.h * start, model.h * end), y,
            method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol,
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        nfev += sol.nfev
        out.extend(sol.y.T)
        y = sol.y[:, -1]
        start = end
    return np.array(out), nfev


def _errors(model, traj_y, ours_q, ours_qdot, scale_q, scale_v):
    """Largest error of a trajectory against ours, per block, relative to the block's peak."""
    d = model.n + 2
    q = traj_y[:, :d]
    v = np.array([model.velocities(y[:d], y[d:]) for y in traj_y])
    return {
        "angles": float(np.abs(q[:, :2] - ours_q[:, :2]).max() / scale_q[0]),
        "modal": float(np.abs(q[:, 2:] - ours_q[:, 2:]).max() / scale_q[1]),
        "rates": float(np.abs(v[:, :2] - ours_qdot[:, :2]).max() / scale_v[0]),
        "modal_rates": float(np.abs(v[:, 2:] - ours_qdot[:, 2:]).max() / scale_v[1]),
    }


def one_step_errors(model, torques, ours_q, ours_qdot, scale_q, scale_v, samples=50):
    """Same-model check, free of the scheme's accumulated phase error: from ``samples`` of our
    states, one physics step of the tight reference; the largest difference from our next state,
    per block, relative to the block's peak (the scheme's local error, O((hω)⁵))."""
    import scipy.integrate

    d = model.n + 2
    worst = {"angles": 0.0, "modal": 0.0, "rates": 0.0, "modal_rates": 0.0}
    for i in np.linspace(0, len(torques) - 1, samples).astype(int):
        y0 = np.concatenate([ours_q[i], model.momenta(ours_q[i], ours_qdot[i])])
        tau = float(torques[i])
        sol = scipy.integrate.solve_ivp(lambda _t, yy: model.rhs(yy, tau), (0.0, model.h), y0,
                                        method="DOP853", rtol=1e-12, atol=1e-15)
        y1 = sol.y[:, -1]
        v1 = model.velocities(y1[:d], y1[d:])
        e = {
            "angles": np.abs(y1[:2] - ours_q[i + 1, :2]).max() / scale_q[0],
            "modal": np.abs(y1[2:d] - ours_q[i + 1, 2:]).max() / scale_q[1],
            "rates": np.abs(v1[:2] - ours_qdot[i + 1, :2]).max() / scale_v[0],
            "modal_rates": np.abs(v1[2:] - ours_qdot[i + 1, 2:]).max() / scale_v[1],
        }
        worst = {k: max(worst[k], float(e[k])) for k in worst}
    return worst


def compare(export):
    """Integrate the exported trajectory both ways; errors against ours and wall times."""
    model = Model(export["reduced"])
    tr = export["trajectory"]
    torques = tr["torque"]
    ours_q, ours_qdot = np.array(tr["q"]), np.array(tr["qdot"])
    q0, v0 = ours_q[0], ours_qdot[0]
    y0 = np.concatenate([q0, model.momenta(q0, v0)])
    scale_q = (np.abs(ours_q[:, :2]).max(), np.abs(ours_q[:, 2:]).max())
    scale_v = (np.abs(ours_qdot[:, :2]).max(), np.abs(ours_qdot[:, 2:]).max())

    t0 = time.perf_counter()
    rk4 = fixed_step_rk4(model, y0, torques)
    t_rk4 = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref, nfev = reference_solve_ivp(model, y0, torques)
    t_ivp = time.perf_counter() - t0
    steps = len(torques)
    # The exact solution's distance from ours, from the reference and RK4.
    return {
        "modes": model.n,
        "steps": steps,
        "substeps": model.substeps,
        "step_s": model.h,
        "rk4_s_per_step": t_rk4 / steps,
        "solve_ivp_s_per_step": t_ivp / steps,
        "solve_ivp_nfev": nfev,
        "ours_one_step_vs_reference": one_step_errors(model, torques, ours_q, ours_qdot, scale_q, scale_v),
        "ours_vs_reference": _errors(model, ref, ours_q, ours_qdot, scale_q, scale_v),
        "rk4_vs_reference": _errors(
            model, rk4, ref[:, : model.n + 2], np.array([model.velocities(y[: model.n + 2], y[model.n + 2 :]) for y in ref]),
            scale_q, scale_v,
        ),
        "rk4_vs_ours": _errors(model, rk4, ours_q, ours_qdot, scale_q, scale_v),
    }
