"""The corrected operators reproduce constant and linear fields to round-off."""
import numpy as np
import pytest

from tsph_core import energy, scene
from tsph_core.operators import build_operator


@pytest.fixture(params=["bar", "rectangle"])
def sc(request):
    if request.param == "bar":
        return scene.bar(1.0, 21, 1.0)
    return scene.rectangle(0.5, 1.0, 11, 21, 1.0)


@pytest.mark.parametrize("which", ["rv", "vr"])
def test_linear_consistency(sc, which):
    op = getattr(sc, which)
    src = sc.real if which == "rv" else sc.virtual
    tgt = sc.virtual if which == "rv" else sc.real
    # f = a + b.x with arbitrary coefficients, one component per column
    rng = np.random.default_rng(0)
    coef = rng.normal(size=(sc.dim + 1, 3))
    f = coef[0] + src.x @ coef[1:]
    exact = coef[0] + tgt.x @ coef[1:]
    np.testing.assert_allclose(op.interpolate(f), exact, rtol=0, atol=1e-12)
    grad = op.gradient(f)  # (n, comp, dim)
    np.testing.assert_allclose(grad, np.broadcast_to(coef[1:].T, grad.shape), atol=1e-10)


def test_volumes_integrate_the_body(sc):
    area = 1.0 if sc.dim == 1 else 0.5
    assert sc.real.volume.sum() == pytest.approx(area)
    assert sc.virtual.volume.sum() == pytest.approx(area)


def test_seed_particle_counts():
    sc = scene.rectangle(0.5, 1.0, 21, 41, 1.0)
    assert (sc.real.n, sc.virtual.n) == (861, 800)
    assert {k: v.size for k, v in sc.sides.items()} == {"left": 41, "right": 41, "bottom": 21, "top": 21}


def test_checkerboard_is_invisible_at_interior_virtual_particles():
    """The zero-energy mode of docs/numerics.md: step 1 cannot see (-1)^(i+j)."""
    nx = ny = 9
    sc = scene.rectangle(1.0, 1.0, nx, ny, 1.0)
    cb = energy.checkerboard(nx, ny)[:, None]
    interior = np.all((sc.virtual.x > 2 * sc.h) & (sc.virtual.x < 1 - 2 * sc.h), axis=1)
    assert interior.sum() > 0
    assert np.abs(sc.rv.interpolate(cb)[interior]).max() < 1e-13
    assert np.abs(sc.rv.gradient(cb)[interior]).max() < 1e-11



def test_line_alternating_patterns_reach_no_stored_stress():
    """The corner-mode mechanism of docs/numerics.md ("Boundary odd-even
    modes").  (-1)^i over the lattice, and (-1)^j on the free column alone,
    interpolate to zero at the virtual particles.  So the stored stress,
    updated from G_vr of the interpolated velocity, never sees them: no
    stiffness.  Unlike the checkerboard, the step-1 gradient does see them,
    but that gradient enters only the dt/2 Lax-Wendroff terms."""
    nx, ny = 17, 33
    sc = scene.rectangle(0.5, 1.0, nx, ny, 1.0)
    i, j = np.tile(np.arange(nx), ny), np.repeat(np.arange(ny), nx)
    interior = np.all((sc.virtual.x > 2 * sc.h) & (sc.virtual.x < np.array([0.5, 1.0]) - 2 * sc.h), axis=1)
    rows = np.all((sc.real.x > 4 * sc.h) & (sc.real.x < np.array([0.5, 1.0]) - 4 * sc.h), axis=1)
    f = ((-1.0) ** i)[:, None]
    assert np.abs(sc.rv.interpolate(f)[interior]).max() < 1e-13
    assert np.abs(sc.vr.gradient(sc.rv.interpolate(f))[rows]).max() * sc.spacing < 1e-12
    g = sc.rv.gradient(f)[interior][:, 0, :] * sc.spacing
    # the centred two-point difference would give 2/d; the fit over 2h, 1.37/d
    assert np.abs(g[:, 0]).min() > 1.0
    assert np.abs(g[:, 1]).max() < 1e-12
    # the free column's odd-even pattern, its corners left out
    col = np.where((i == nx - 1) & (j > 0) & (j < ny - 1), (-1.0) ** j, 0.0)[:, None]
    # away from the ends of the column, where the pattern is cut off
    mid_v = (sc.virtual.x[:, 1] > 4 * sc.h) & (sc.virtual.x[:, 1] < 1.0 - 4 * sc.h)
    mid_r = (sc.real.x[:, 1] > 6 * sc.h) & (sc.real.x[:, 1] < 1.0 - 6 * sc.h)
    assert np.abs(sc.rv.interpolate(col)[mid_v]).max() < 1e-13
    assert np.abs(sc.vr.gradient(sc.rv.interpolate(col))[mid_r]).max() * sc.spacing < 1e-12
    g = sc.rv.gradient(col)[mid_v][:, 0, :] * sc.spacing
    assert np.abs(g[:, 0]).max() < 1e-12
    assert np.abs(g[:, 1]).max() > 0.3


def test_singular_support_is_reported():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # collinear sources
    with pytest.raises(ValueError, match="singular at target 0"):
        build_operator(np.array([[1.0, 0.0]]), x, np.ones(3), 1.0)


@pytest.mark.parametrize("which", ["rectangle", "bar", "wide kernel", "scattered"])
def test_neighbour_search_equals_a_kd_tree(which):
    """operators.neighbours (a cell list) finds exactly the neighbours of
    scipy's cKDTree.query_ball_point, rows sorted, real to virtual and back."""
    from scipy.spatial import cKDTree

    from tsph_core import scene as scene_mod
    from tsph_core.operators import neighbours

    if which == "scattered":
        rng = np.random.default_rng(3)
        sets = [(rng.uniform(0, 1, (400, 2)), rng.uniform(-0.1, 1.1, (700, 2)), 0.07)]
    else:
        sc = {"rectangle": lambda: scene_mod.rectangle(1.0, 2.0, 21, 41, 1.0),
              "bar": lambda: scene_mod.bar(1.0, 101, 1.0),
              "wide kernel": lambda: scene_mod.rectangle(0.5, 1.0, 11, 21, 1.5)}[which]()
        r = 2 * sc.h * (1 - 1e-12)
        sets = [(sc.virtual.x, sc.real.x, r), (sc.real.x, sc.virtual.x, r)]
    for targets, sources, r in sets:
        indptr, indices = neighbours(targets, sources, r)
        found = cKDTree(sources).query_ball_point(targets, r=r)
        assert indptr.tolist() == np.cumsum([0] + [len(f) for f in found]).tolist()
        assert indices.tolist() == [j for f in found for j in sorted(f)]
        assert indptr[-1] > 0
