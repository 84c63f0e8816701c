"""Condensing the LPV-MPC prediction (paper eqs. 27-30): the Δu-augmented stage, the free response and the dense
QP of one tick. Split out of :mod:`autopilot.control.mpc`, which re-exports these names."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def augmented(Ad: Array, Bd: Array) -> tuple[Array, Array]:
    """Ã = [[Ad, Bd], [0, I]], B̃ = [Bd; I] of one stage (eq. 22)."""
    nx, nu = Bd.shape
    At = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    return At, np.vstack([Bd, np.eye(nu)])


@dataclass
class Condensed:
    """The condensed problem: projected prediction Y = Φ x̃_k + Γ ΔU and the QP ½ΔUᵀHΔU + fᵀΔU + c0 = J."""

    Phi: Array
    """Φ (Np×(nx+m)): free response of the tracked outputs y_{k+1..k+N}."""
    Gamma: Array
    """Γ (Np×Nm): forced response, block lower triangular."""
    H: Array
    """H = Γᵀ Q̄ Γ + R̄ (Nm×Nm), eq. 30."""
    f: Array
    """f = Γᵀ Q̄ (Φ x̃_k − r_G) (Nm), eq. 30."""
    c0: float
    """½ (Φ x̃_k − r_G)ᵀ Q̄ (Φ x̃_k − r_G): the cost of ΔU = 0, so that J(ΔU) = ½ΔUᵀHΔU + fᵀΔU + c0."""


def condense_reference(
    Ad: Array,
    Bd: Array,
    tracked: Sequence[int],
    Q: Array,
    S: Array,
    R: Array,
    x_aug: Array,
    r: Array,
    Ed: Array | None = None,
) -> Condensed:
    """Plain-numpy condensing, literally eq. 28 (explicit Â, B̂) then eq. 30: the reference for the kernel.

    Ad (N,nx,nx), Bd (N,nx,m), x_aug = x̃_k (nx+m), r = r_{k+1..k+N} (N,p). The affine terms Ed (N,nx) (None =
    zero) add the forced-free offset y_E = Σ C̃ Ã…[Ed_j; 0] to the prediction, which the QP sees through f and c0
    as if it were part of r: Y = Φ x̃_k + y_E + Γ ΔU; ``Condensed.Phi`` stays the linear map of x̃_k.
    """
    N, nx, nu = Bd.shape
    nt = nx + nu
    stages = [augmented(Ad[i], Bd[i]) for i in range(N)]
    A_hat = np.zeros((N, nt, nt))
    B_hat = np.zeros((N, nt, N, nu))
    product = np.eye(nt)
    for i in range(N):
        product = stages[i][0] @ product  # Ã_{k+i}…Ã_{k+1}Ã_k
        A_hat[i] = product
        for j in range(i + 1):
            block = stages[j][1]
            for l in range(j + 1, i + 1):
                block = stages[l][0] @ block  # Ã_{k+i}…Ã_{k+j+1} B̃_{k+j}
            B_hat[i, :, j, :] = block
    C_tilde = np.zeros((len(tracked), nt))
    C_tilde[np.arange(len(tracked)), list(tracked)] = 1.0
    C_bar = np.kron(np.eye(N), C_tilde).astype(np.float64)
    Phi = C_bar @ A_hat.reshape(N * nt, nt)
    Gamma = C_bar @ B_hat.reshape(N * nt, N * nu)
    y_E = np.zeros(N * len(tracked))
    if Ed is not None:
        xe = np.zeros(nt)  # the response to the affine terms alone: x̃_{i+1} = Ã_i x̃_i + [Ed_i; 0], x̃_0 = 0
        for i in range(N):
            xe = stages[i][0] @ xe + np.concatenate([Ed[i], np.zeros(nu)])
            y_E[i * len(tracked) : (i + 1) * len(tracked)] = xe[list(tracked)]
    Q_bar = scipy.linalg.block_diag(*([Q] * (N - 1) + [S]))
    R_bar = np.kron(np.eye(N), R)
    e_free = Phi @ x_aug + y_E - r.reshape(-1)
    return Condensed(
        Phi=Phi,
        Gamma=Gamma,
        H=Gamma.T @ Q_bar @ Gamma + R_bar,
        f=Gamma.T @ Q_bar @ e_free,
        c0=0.5 * float(e_free @ Q_bar @ e_free),
    )


# No reassociation: with it LLVM vectorises the sums with a loop peel that depends on the arrays' alignment,
# so the same inputs gave results differing in the last bit between processes (campaign executors, lockstep
# reruns). Contraction (FMA) is deterministic. No-NaN/no-inf flags stay off so bad data propagates.
@njit(cache=True, fastmath={"contract"})
def condense_kernel(
    Ad: Array,
    Bd: Array,
    Ed: Array,
    tracked: IntArray,
    Q_stage: Array,
    Q_diag: bool,
    R: Array,
    x_aug: Array,
    r: Array,
    Gamma: Array,
    H: Array,
    f: Array,
    y_free: Array,
    Z: Array,
    QG: Array,
    xf: Array,
) -> float:
    """Fill Γ, H, f and the free response y_free = Φ x̃_k + y_E in place (eqs. 27-30; y_E the response to the
    model's affine terms Ed (N,nx)) and return c0; Z (2,nx,Nm),
    QG (Np,Nm), xf (2,nx) are scratch. Q_diag: every Q_stage[i] is diagonal (skips the Q̄Γ product). Only the
    block lower triangle of Γ is written: its strictly upper blocks (j > i) must be zero on entry and stay so.

    Forward recursion on the x-rows of the products in B̂ (eq. 28), Z_i = [G_i0 … G_ii]:
        Z_i = Ad_i Z_{i-1} + [Bd_i … Bd_i],  G_ii = Bd_i,
    because Ã_{k+i}[G; I] = [Ad_i G + Bd_i; I] (eq. 22); Γ_ij = C G_ij. The free response (ΔU = 0, u held at
    u_{k-1}) is stepped directly, x_{i+1} = Ad_i x_i + Bd_i u_{k-1} + Ed_i, instead of forming Φ's state block (the
    products Ad_i…Ad_0): the tick needs only Φ x̃_k. O(N²) stage products, no matrix powers; inner loops run
    along contiguous rows.
    """
    N, nx, nu = Bd.shape
    p = tracked.shape[0]
    m = N * nu
    u_prev = x_aug[nx:]
    xo, xn = xf[0], xf[1]
    xo[:] = x_aug[:nx]
    for i in range(N):
        Zo, Zn = Z[i % 2], Z[(i + 1) % 2]
        width = i * nu  # the columns of Z_{i-1}
        for row in range(nx):
            s = 0.0
            for k in range(nx):
                s += Ad[i, row, k] * xo[k]
            for b in range(nu):
                s += Bd[i, row, b] * u_prev[b]
            xn[row] = s + Ed[i, row]
        last = i == N - 1  # the last Z_i is read only in the tracked rows
        for rr in range(p if last else nx):
            row = tracked[rr] if last else rr
            Zn[row, :width] = 0.0
            # Three rows of Z_{i-1} per pass over the columns: a third of the loads and stores of Zn; the
            # kinematic rows of Ad are zero on the linear velocities, a whole group skipped.
            for k in range(0, nx - 2, 3):
                a0, a1, a2 = Ad[i, row, k], Ad[i, row, k + 1], Ad[i, row, k + 2]
                if a0 == 0.0 and a1 == 0.0 and a2 == 0.0:
                    continue
                for q in range(width):
                    Zn[row, q] += a0 * Zo[k, q] + a1 * Zo[k + 1, q] + a2 * Zo[k + 2, q]
            for k in range(nx - nx % 3, nx):
                a0 = Ad[i, row, k]
                for q in range(width):
                    Zn[row, q] += a0 * Zo[k, q]
            for j in range(i):
                for b in range(nu):
                    Zn[row, j * nu + b] += Bd[i, row, b]
            for b in range(nu):
                Zn[row, width + b] = Bd[i, row, b]
        xo[:] = xn
        for c in range(p):
            Gamma[i * p + c, : width + nu] = Zn[tracked[c], : width + nu]
            y_free[i * p + c] = xn[tracked[c]]
    # e_i = Φ_i x̃ − r_i, c0 = ½ Σ e_iᵀ Q_i e_i; H = Γᵀ Q̄ Γ + R̄ (eq. 30) as a sum of row outer products, upper
    # triangle first (Γ_ij = 0 for j > i); f = (Q̄Γ)ᵀ e. Q̄ = blockdiag(Q_stage).
    c0 = 0.0
    H[:, :] = 0.0
    f[:] = 0.0
    for i in range(N):
        width = (i + 1) * nu
        for c in range(p):
            for d in range(p):
                c0 += 0.5 * (y_free[i * p + c] - r[i, c]) * Q_stage[i, c, d] * (y_free[i * p + d] - r[i, d])
        if Q_diag and p == 3:
            # Diagonal Q and three outputs (REMUS: u, q, r): the weighted rows are formed on the fly, no Q̄Γ.
            r0 = i * p
            w0, w1, w2 = Q_stage[i, 0, 0], Q_stage[i, 1, 1], Q_stage[i, 2, 2]
            e0, e1, e2 = y_free[r0] - r[i, 0], y_free[r0 + 1] - r[i, 1], y_free[r0 + 2] - r[i, 2]
            for q1 in range(width):
                g0, g1, g2 = w0 * Gamma[r0, q1], w1 * Gamma[r0 + 1, q1], w2 * Gamma[r0 + 2, q1]
                f[q1] += g0 * e0 + g1 * e1 + g2 * e2
                for q2 in range(q1, width):
                    H[q1, q2] += g0 * Gamma[r0, q2] + g1 * Gamma[r0 + 1, q2] + g2 * Gamma[r0 + 2, q2]
            continue
        for c in range(p):
            row = i * p + c
            QG[row, :width] = 0.0
            for d in range(p):
                w = Q_stage[i, c, d]
                for q in range(width):
                    QG[row, q] += w * Gamma[i * p + d, q]
        for c in range(p):
            row = i * p + c
            ec = y_free[row] - r[i, c]
            for q1 in range(width):
                f[q1] += QG[row, q1] * ec
        # Three output rows per pass over H's upper triangle (a third of its loads and stores).
        for c in range(0, p - 2, 3):
            r0 = i * p + c
            for q1 in range(width):
                g0, g1, g2 = Gamma[r0, q1], Gamma[r0 + 1, q1], Gamma[r0 + 2, q1]
                for q2 in range(q1, width):
                    H[q1, q2] += g0 * QG[r0, q2] + g1 * QG[r0 + 1, q2] + g2 * QG[r0 + 2, q2]
        for c in range(p - p % 3, p):
            r0 = i * p + c
            for q1 in range(width):
                g0 = Gamma[r0, q1]
                for q2 in range(q1, width):
                    H[q1, q2] += g0 * QG[r0, q2]
    for q1 in range(m):
        for q2 in range(q1):
            H[q1, q2] = H[q2, q1]
    for j in range(N):
        for a in range(nu):
            for b in range(nu):
                H[j * nu + a, j * nu + b] += R[a, b]
    return c0


class CondensedQp:
    """Preallocated buffers Γ, H, f and the free response of eq. 30, filled each tick by the compiled kernel
    (no allocation)."""

    def __init__(self, horizon: int, nx: int, nu: int, tracked: Sequence[int], Q: Array, S: Array, R: Array) -> None:
        N, p = horizon, len(tracked)
        self.Gamma = np.zeros((N * p, N * nu))
        self.H = np.zeros((N * nu, N * nu))
        self.f = np.zeros(N * nu)
        self.y_free = np.zeros(N * p)
        """Φ x̃_k: the tracked outputs y_{k+1..k+N} with ΔU = 0 (stacked)."""
        Q_stage = np.array([Q] * (N - 1) + [S], dtype=np.float64)
        self.weights: tuple[Any, ...] = (
            np.array(tracked, dtype=np.int64),
            Q_stage,
            bool(np.all(Q_stage == Q_stage * np.eye(p))),
            np.array(R, dtype=np.float64),
        )
        """condense_kernel's constant arguments: tracked, Q_stage (Q, …, Q, S), Q_diag, R."""
        scratch = (np.zeros((2, nx, N * nu)), np.zeros((N * p, N * nu)), np.zeros((2, nx)))
        self.buffers: tuple[Array, ...] = (self.Gamma, self.H, self.f, self.y_free, *scratch)
        """condense_kernel's output and scratch arguments: Γ, H, f, y_free, Z, QG, xf."""

    def build(self, Ad: Array, Bd: Array, Ed: Array, x_aug: Array, r: Array) -> float:
        """Fill Γ, H, f, y_free for stages Ad (N,nx,nx), Bd (N,nx,m), affine terms Ed (N,nx), x̃_k and r (N,p);
        return c0 (see Condensed)."""
        kernel: Any = condense_kernel  # its argument groups are star-unpacked
        return float(kernel(Ad, Bd, Ed, *self.weights, x_aug, r, *self.buffers))
