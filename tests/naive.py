"""Slow, obviously-correct references that the fast code is tested against.

In the spirit of stumpy's ``tests/naive.py``: each function here computes one
thing the direct way, pair by pair or element by element, with no expanded
formulas and no blocking.  Others may append their own references below.
"""
from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------- Kovar distance (DESIGN §4)


def _kovar_cost(P, Q, w, theta, x0, z0):
    """``sum w ||P - T Q||^2`` with ``T q = Ry(theta) q + (x0, 0, z0)``, term by term."""
    c, s = np.cos(theta), np.sin(theta)
    total = 0.0
    for k in range(P.shape[0]):
        for j in range(P.shape[1]):
            qx, qy, qz = Q[k, j]
            tx = c * qx + s * qz + x0
            tz = -s * qx + c * qz + z0
            d = (P[k, j, 0] - tx) ** 2 + (P[k, j, 1] - qy) ** 2 + (P[k, j, 2] - tz) ** 2
            total += w[k, j] * d
    return total


def _best_translation(P, Q, w, theta):
    """For a fixed angle the best ground translation moves Q's weighted centroid onto P's."""
    c, s = np.cos(theta), np.sin(theta)
    W = w.sum()
    px, pz = (w * P[..., 0]).sum() / W, (w * P[..., 2]).sum() / W
    qx, qz = (w * Q[..., 0]).sum() / W, (w * Q[..., 2]).sum() / W
    return px - (c * qx + s * qz), pz - (-s * qx + c * qz)


def kovar_align_slow(P, Q, w):
    """Kovar 2002 §3.1 closed form, written out: returns ``(theta, x0, z0, D)``."""
    P = np.asarray(P, np.float64)
    Q = np.asarray(Q, np.float64)
    w = np.asarray(w, np.float64)
    W = w.sum()
    mpx, mpz = (w * P[..., 0]).sum() / W, (w * P[..., 2]).sum() / W
    mqx, mqz = (w * Q[..., 0]).sum() / W, (w * Q[..., 2]).sum() / W
    num = den = 0.0
    for k in range(P.shape[0]):
        for j in range(P.shape[1]):
            ax, az = P[k, j, 0] - mpx, P[k, j, 2] - mpz
            bx, bz = Q[k, j, 0] - mqx, Q[k, j, 2] - mqz
            num += w[k, j] * (ax * bz - az * bx)
            den += w[k, j] * (ax * bx + az * bz)
    theta = np.arctan2(num, den)
    x0, z0 = _best_translation(P, Q, w, theta)
    return theta, x0, z0, _kovar_cost(P, Q, w, theta, x0, z0)


def kovar_distance_slow(A, B, i, j, K, wj=None, wk=None, check=True):
    """RMS Kovar distance (metres) of window ``i`` of ``A`` and window ``j`` of ``B``.

    Closed form per pair, plus (``check``) a brute-force confirmation that it
    is the minimum: no perturbation of ``theta``, ``x0``, ``z0`` (singly and
    together, three step sizes) and no angle of a 720-step scan (each with its
    best translation) gives a smaller weighted squared distance.
    """
    A = np.asarray(A, np.float64)
    B = np.asarray(B, np.float64)
    J = A.shape[1]
    wj = np.ones(J) if wj is None else np.asarray(wj, np.float64)
    wk = np.ones(K) if wk is None else np.asarray(wk, np.float64)
    w = wk[:, None] * wj[None, :]
    P, Q = A[i:i + K], B[j:j + K]
    assert P.shape == (K, J, 3) and Q.shape == (K, J, 3), "window outside the clip"
    theta, x0, z0, D = kovar_align_slow(P, Q, w)
    if check:
        tol = 1e-9 * (1.0 + D)
        rng = np.random.default_rng(0)
        for h in (1e-4, 1e-2, 0.3):
            steps = [np.eye(3)[a] * sgn for a in range(3) for sgn in (1, -1)]
            steps += list(rng.normal(size=(6, 3)))
            for d in steps:
                Dp = _kovar_cost(P, Q, w, theta + h * d[0], x0 + h * d[1], z0 + h * d[2])
                assert Dp >= D - tol, f"perturbation {h * d} lowers D {D} -> {Dp}"
        for th in np.linspace(-np.pi, np.pi, 720, endpoint=False):
            tx, tz = _best_translation(P, Q, w, th)
            Ds = _kovar_cost(P, Q, w, th, tx, tz)
            assert Ds >= D - tol, f"angle {th} beats the closed form: {Ds} < {D}"
    return float(np.sqrt(max(D, 0.0) / w.sum()))


# ---------------------------------------------------------------- transitions (DESIGN §4)


def local_minima_slow(D, n):
    """``(R, C)`` bool: ``D[i, j] <= D[i', j']`` for all ``|i'-i| <= n, |j'-j| <= n`` in D."""
    R, C = D.shape
    out = np.zeros((R, C), bool)
    for i in range(R):
        for j in range(C):
            win = D[max(0, i - n):i + n + 1, max(0, j - n):j + n + 1]
            out[i, j] = D[i, j] <= win.min()
    return out


def transitions_slow(positions_list, fps, config, backend="numpy"):
    """Brute force of ``find_transitions``: whole matrices, full scan, explicit filters.

    Returns the sorted list of ``(clip_a, i, clip_b, j)``.
    """
    from dodge.graph.distance import frame_distance, taper_weights

    K = max(1, int(round(config.window_s * fps)))  # noqa: RUF046 (numpy 1.x round gives a float)
    n = K if config.neighbourhood is None else config.neighbourhood
    wk = taper_weights(K) if config.window_weights == "taper" else None
    out = []
    for a, A in enumerate(positions_list):
        for b, B in enumerate(positions_list):
            if A.shape[0] < K or B.shape[0] < K:
                continue
            D = frame_distance(A, B, wj=config.joint_weights, wk=wk, K=K, backend=backend)
            mins = local_minima_slow(D, n)
            for i in range(D.shape[0]):
                for j in range(D.shape[1]):
                    if not (mins[i, j] and D[i, j] < config.threshold):
                        continue
                    if a == b and abs(i - j) < K:
                        continue
                    if config.exclude is not None and (config.exclude[a][i:i + K].any()
                                                       or config.exclude[b][j:j + K].any()):
                        continue
                    out.append((a, i, b, j))
    return sorted(out)
