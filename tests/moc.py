"""Method of characteristics for the stiff Perzyna von Mises bar: an
independent reference, written from the equations, not from tsph.

Uniaxial stress, no hardening, N = 1: with ``S(sigma) = E gamma <|sigma| /
sigma_y - 1> sign(sigma)`` (the viscoplastic source, E times the
viscoplastic strain rate),

    v_t = sigma_x / rho,    sigma_t = E v_x - S(sigma).

The Riemann invariants obey ``d(sigma - rho c v)/dt = -S`` along ``dx/dt =
+c`` and ``d(sigma + rho c v)/dt = -S`` along ``dx/dt = -c``.  On the
characteristic grid ``dx = c dt`` each invariant is carried exactly from
the neighbouring node, the source by the trapezoidal rule, and the
implicit end value of ``S`` is solved in closed form (``S`` is piecewise
linear).  The bar starts at rest and unstressed; at t = 0 its left end
takes the velocity V.  The front ``x = c t`` is a discontinuity across
which ``sigma + rho c v`` is continuous (zero); the front nodes hold the
values behind it, whose amplitude obeys ``d sigma / dt = -S(sigma) / 2``,
so ``|sigma| = sigma_y + (rho c V - sigma_y) exp(-E gamma t / (2
sigma_y))`` there.  Second order in dt (measured in tests/test_stiff_bar.py).
"""
from __future__ import annotations

import numpy as np


def _solve(m, h, E, gamma, sy):
    """sigma with ``sigma + h S(sigma) = m`` (elementwise)."""
    kappa = h * E * gamma / sy
    over = np.abs(m) > sy
    return np.where(over, np.sign(m) * (np.abs(m) + kappa * sy) / (1.0 + kappa), m)


def source(sigma, E, gamma, sy):
    return E * gamma * np.maximum(np.abs(sigma) / sy - 1.0, 0.0) * np.sign(sigma)


def velocity_step(length, cells, t_end, E, rho, gamma, sy, V):
    """``(x, v, sigma)`` at ``t_end`` on ``cells + 1`` nodes over ``[0, length]``.

    ``t_end`` must be a whole number of steps ``dt = length / (cells c)`` and
    the front must not have reached the right end."""
    c = np.sqrt(E / rho)
    dx = length / cells
    dt = dx / c
    steps = int(round(t_end / dt))
    if abs(steps * dt - t_end) > 1e-9 * t_end:
        raise ValueError("t_end is not a whole number of characteristic steps")
    if steps >= cells:
        raise ValueError("the front reaches the right end")
    z = rho * c
    sig = np.zeros(cells + 1)
    vel = np.zeros(cells + 1)
    sig[0], vel[0] = -z * V, V  # behind the front at t = 0+: the elastic jump
    for n in range(1, steps + 1):
        s = source(sig, E, gamma, sy)
        A = sig[:n] - z * vel[:n] - 0.5 * dt * s[:n]            # from i - 1, for i = 1..n
        B = sig[1:n + 1] + z * vel[1:n + 1] - 0.5 * dt * s[1:n + 1]  # from i + 1, for i = 0..n-1
        new_sig = np.zeros(n + 1)
        new_vel = np.zeros(n + 1)
        # the driven end: sigma + rho c V = B - dt/2 S(sigma)
        new_sig[0] = _solve(B[0] - z * V, 0.5 * dt, E, gamma, sy)
        new_vel[0] = V
        # interior nodes behind the front
        if n > 1:
            a, b = A[:n - 1], B[1:n]
            new_sig[1:n] = _solve(0.5 * (a + b), 0.5 * dt, E, gamma, sy)
            new_vel[1:n] = (b - a) / (2.0 * z)
        # the front node: sigma + rho c v = 0, sigma - rho c v = A - dt/2 S(sigma)
        new_sig[n] = _solve(0.5 * A[n - 1], 0.25 * dt, E, gamma, sy)
        new_vel[n] = -new_sig[n] / z
        sig[:n + 1], vel[:n + 1] = new_sig, new_vel
    return np.linspace(0.0, length, cells + 1), vel, sig


def front_amplitude(t, E, rho, gamma, sy, V):
    """|sigma| just behind the front at time t (closed form)."""
    z = rho * np.sqrt(E / rho)
    return sy + (z * V - sy) * np.exp(-E * gamma * t / (2.0 * sy))
