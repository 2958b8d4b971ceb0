"""Smoothing kernel: the cubic B-spline of Monaghan and Lattanzio (1985).

Support radius is ``2 h``.  The normalisation constant makes the kernel
integrate to one in ``dim`` dimensions; after the linear-consistency
correction of :mod:`tsph_core.operators` only its shape matters, but keeping
it normalised makes uncorrected sums meaningful in tests.
"""
from __future__ import annotations

import numpy as np

SUPPORT = 2.0  # support radius in units of h

_NORM = {1: 2.0 / 3.0, 2: 10.0 / (7.0 * np.pi), 3: 1.0 / np.pi}


def cubic_spline(q: np.ndarray, h: float, dim: int) -> np.ndarray:
    r"""Cubic spline kernel W(q), q = |x_J - x| / h.

    .. math::
        W = \frac{\sigma_d}{h^d}\begin{cases}
            1 - \tfrac32 q^2 + \tfrac34 q^3, & 0 \le q < 1\\
            \tfrac14 (2 - q)^3, & 1 \le q < 2\\
            0, & q \ge 2
        \end{cases}

    with :math:`\sigma_1 = 2/3`, :math:`\sigma_2 = 10/(7\pi)`,
    :math:`\sigma_3 = 1/\pi` (Monaghan & Lattanzio 1985; Liu & Liu 2003,
    eq. 3.27).
    """
    q = np.asarray(q, dtype=float)
    w = np.where(
        q < 1.0,
        1.0 - 1.5 * q**2 + 0.75 * q**3,
        np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0),
    )
    return _NORM[dim] / h**dim * w
