"""Energy accounting and diagnostics on the real particles.

Quadrature is by the real-particle volumes (trapezoidal weights).  In 1D the
energies are per unit cross-section area (J/m^2), in plane stress per unit
thickness (J/m).
"""
from __future__ import annotations

import numpy as np


def kinetic(volume: np.ndarray, density: float, velocity: np.ndarray) -> float:
    """K = 1/2 sum_i V_i rho |v_i|^2."""
    # einsum, without the temporaries of the plain form: 3 times faster on
    # the main job's 3,321 particles, and it is taken for every history row
    return 0.5 * density * float(np.einsum("i,ij,ij->", volume, velocity, velocity))


def strain(volume: np.ndarray, compliance: np.ndarray, stress: np.ndarray) -> float:
    """U = 1/2 sum_i V_i sigma_i . D^-1 sigma_i (elastic strain energy)."""
    return 0.5 * float(np.einsum("i,ij,ij->", volume, stress @ compliance, stress))


def checkerboard(nx: int, ny: int) -> np.ndarray:
    """The lattice mode (-1)^(i+j) on an nx x ny real lattice (x-fastest numbering).

    It has zero corrected interpolation and gradient at every interior
    centroid virtual particle (the zero-energy mode of docs/numerics.md).
    """
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    return ((-1.0) ** (i + j)).ravel()


def spurious_shares(hourglass, rv, virtual_volume: np.ndarray, density: float,
                    elastic: np.ndarray, compliance: np.ndarray, velocity: np.ndarray,
                    stress: np.ndarray, displacement: np.ndarray,
                    total_strain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Energy in the patterns the virtual particles cannot see [J/m in 2D],
    particle by particle: ``(real, virtual)``, each particle's share, whose
    sum is :func:`spurious`.

    Two parts.  With ``H = I - N_vr N_rv`` (:mod:`tsph_core.hourglass`), the
    identity on the checkerboard and on the odd-even patterns along lattice
    lines and ``O(d^2)`` on smooth fields, the kinetic and strain energy of
    those patterns, ``1/2 sum_r V_r [rho |H v|^2 + (H sigma) . D^-1 (H sigma)]``.
    And the energy of the *hourglass strain*

        e = sym(G_rv u) - N_rv eps,

    at the virtual particles: the compact gradient of the displacement
    ``u`` minus the interpolated total strain ``eps`` that the real particles
    carry (``total_strain``, the time integral of the step-2 strain rate,
    plastic part included).  Both are the total strain of the same motion, so ``e`` is
    ``O(d^2)`` for any smooth field, in a shear band as well as outside it;
    an odd-even displacement pattern along a line, which produces no stress
    and so appears in no other energy, has ``e`` of its full gradient.  Its
    energy is ``1/2 sum_v V_v e . D e``.  Like the hourglass energy of
    LS-DYNA it should be a small fraction of the strain energy.  The
    checkerboard displacement has ``G_rv u = 0`` and is measured through its
    velocity and stress only.
    """
    vol = hourglass.volume
    hv, hs = hourglass.modes(velocity), hourglass.modes(stress)
    patterns = 0.5 * vol * (density * np.einsum("ij,ij->i", hv, hv)
                            + np.einsum("ij,ij->i", hs @ compliance, hs))
    grad = rv.gradient(displacement)  # (n_virtual, dim, dim): du_c / dx_d
    if grad.shape[1] == 1:
        compact = grad[:, 0, :1]
        if total_strain.shape[1] == 2:  # uniaxial strain: the lateral strain is 0
            compact = np.column_stack([compact[:, 0], np.zeros(grad.shape[0])])
    else:
        cols = [grad[:, 0, 0], grad[:, 1, 1], grad[:, 0, 1] + grad[:, 1, 0]]
        if total_strain.shape[1] == 4:  # plane strain: eps_zz = 0 in both
            cols.append(np.zeros(grad.shape[0]))
        compact = np.column_stack(cols)
    e = compact - rv.interpolate(total_strain)
    # 1/2 V_v e . D e: the strain-energy quadrature with D for D^-1
    return patterns, 0.5 * virtual_volume * np.einsum("ij,ij->i", e @ elastic, e)


def spurious(hourglass, rv, virtual_volume: np.ndarray, density: float, elastic: np.ndarray,
             compliance: np.ndarray, velocity: np.ndarray, stress: np.ndarray,
             displacement: np.ndarray, total_strain: np.ndarray) -> float:
    """The spurious-mode energy [J/m in 2D]: the sum of :func:`spurious_shares`
    (its formula)."""
    real, virtual = spurious_shares(hourglass, rv, virtual_volume, density, elastic, compliance,
                                    velocity, stress, displacement, total_strain)
    return float(real.sum() + virtual.sum())
