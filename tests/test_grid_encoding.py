"""Dense-grid encoding: trilinear values, fast paths == reference, upsampling, masks, TV."""

import pytest
import torch

from nvsbench.methods.encodings.dense_grid import DenseGrid
from nvsbench.methods.encodings.total_variation import total_variation
from nvsbench.methods.encodings.vertex_mask import (
    lookup_voxels,
    vertex_mask_from_voxels,
    voxel_mask_from_vertices,
)
from nvsbench.methods.numerics.activations import inverse_softplus
from nvsbench.methods.numerics.interpolation import (
    is_nested,
    trilinear,
    trilinear_reference,
    upsample_grid,
)


def test_trilinear_hand_computed():
    # One voxel with corner values v[i, j, k]; at (0.25, 0.5, 0.75):
    # Σ v_ijk * wx_i * wy_j * wz_k with wx = (0.75, 0.25), wy = (0.5, 0.5), wz = (0.25, 0.75).
    v = torch.tensor([[[1.0, 2.0], [3.0, 5.0]], [[7.0, 11.0], [13.0, 17.0]]], dtype=torch.float64)
    wx, wy, wz = (0.75, 0.25), (0.5, 0.5), (0.25, 0.75)
    expected = sum(
        v[i, j, k].item() * wx[i] * wy[j] * wz[k] for i in (0, 1) for j in (0, 1) for k in (0, 1)
    )
    # = 0.375*(0.25+1.5) + 0.375*(0.75+3.75) + 0.125*(1.75+8.25) + 0.125*(3.25+12.75) = 5.59375
    assert expected == pytest.approx(5.59375)
    u = torch.tensor([[0.25, 0.5, 0.75]], dtype=torch.float64)
    for impl in ("grid_sample", "gather"):
        assert trilinear(v[None], u, impl).item() == pytest.approx(5.59375, abs=1e-12)
    assert trilinear_reference(v[None], u).item() == pytest.approx(5.59375, abs=1e-12)


def test_trilinear_vertices_and_linear_functions_exact():
    # A grid sampled from an affine function interpolates it exactly; vertices read back.
    res = (4, 5, 6)
    axes = [torch.linspace(0, 1, r, dtype=torch.float64) for r in res]
    gx, gy, gz = torch.meshgrid(*axes, indexing="ij")
    grid = (1.0 + 2.0 * gx - 3.0 * gy + 0.5 * gz)[None]
    u = torch.rand(100, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for impl in ("grid_sample", "gather"):
        out = trilinear(grid, u, impl)[:, 0]
        assert torch.allclose(out, 1.0 + 2.0 * u[:, 0] - 3.0 * u[:, 1] + 0.5 * u[:, 2], atol=1e-12)
    vert = torch.tensor([[1 / 3, 0.5, 0.2]], dtype=torch.float64)  # vertex (1, 2, 1)
    assert trilinear(grid, vert, "gather").item() == pytest.approx(grid[0, 1, 2, 1].item())


@pytest.mark.parametrize("channels", [1, 3, 12])
def test_fast_equals_reference_values_and_grads(channels):
    g = torch.Generator().manual_seed(channels)
    grid = torch.randn(channels, 3, 4, 5, dtype=torch.float64, generator=g)
    # include points on faces, edges and the far corner
    u = torch.cat(
        [
            torch.rand(40, 3, dtype=torch.float64, generator=g),
            torch.tensor([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.5, 0.0]], dtype=torch.float64),
        ]
    )
    ref = trilinear_reference(grid, u)
    grads = []
    for impl in ("grid_sample", "gather"):
        gr = grid.clone().requires_grad_(True)
        out = trilinear(gr, u, impl)
        assert torch.allclose(out, ref, atol=1e-12), impl
        (out * torch.arange(channels, dtype=torch.float64)).sum().backward()
        grads.append(gr.grad)
    assert torch.allclose(grads[0], grads[1], atol=1e-12)


def test_trilinear_gradcheck_both_impls():
    g = torch.Generator().manual_seed(1)
    grid = torch.randn(2, 3, 3, 4, dtype=torch.float64, generator=g, requires_grad=True)
    u = (0.05 + 0.9 * torch.rand(6, 3, dtype=torch.float64, generator=g)).requires_grad_(True)
    for impl in ("grid_sample", "gather"):
        assert torch.autograd.gradcheck(lambda a, b, i=impl: trilinear(a, b, i), (grid, u))


def test_trilinear_shape_errors():
    with pytest.raises(ValueError, match="u must be"):
        trilinear(torch.zeros(1, 2, 2, 2), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="grid must be"):
        trilinear(torch.zeros(2, 2, 2), torch.zeros(4, 3))


def test_upsample_nested_preserves_field_and_non_nested_preserves_vertices():
    g = torch.Generator().manual_seed(2)
    grid = torch.randn(2, 4, 5, 3, dtype=torch.float64, generator=g)
    u = torch.rand(200, 3, dtype=torch.float64, generator=g)
    fine = upsample_grid(grid, (7, 9, 5))  # doubled per axis: nested
    assert is_nested((4, 5, 3), (7, 9, 5))
    assert torch.allclose(trilinear(fine, u), trilinear(grid, u), atol=1e-12)
    odd = upsample_grid(grid, (6, 6, 6))
    assert not is_nested((4, 5, 3), (6, 6, 6))
    axes = [torch.linspace(0, 1, 6, dtype=torch.float64)] * 3
    verts = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    assert torch.allclose(odd.reshape(2, -1).t(), trilinear(grid, verts), atol=1e-12)


def test_dense_grid_softplus_vertex_upsample_preserves_field():
    dg = DenseGrid(1, 8, init=None, init_std=2.0, activation="softplus", activate_vertices=True)
    u = torch.rand(500, 3, generator=torch.Generator().manual_seed(3))
    before = dg(u).detach()
    assert (before >= 0).all()
    dg.upsample(15)
    assert dg.resolution == (15, 15, 15)
    assert torch.allclose(dg(u), before, rtol=1e-5, atol=1e-6)


def test_inverse_softplus_roundtrip():
    x = torch.tensor([-30.0, -5.0, 0.0, 3.0, 50.0], dtype=torch.float64)
    assert torch.allclose(inverse_softplus(torch.nn.functional.softplus(x)), x, atol=1e-9)


def test_masks_and_lookup():
    vm = torch.zeros(4, 4, 4, dtype=torch.bool)
    vm[1, 1, 1] = True
    vox = voxel_mask_from_vertices(vm)
    assert vox.shape == (3, 3, 3) and int(vox.sum()) == 8  # the 8 voxels sharing vertex (1,1,1)
    assert vox[0, 0, 0] and vox[1, 1, 1] and not vox[2, 2, 2]
    back = vertex_mask_from_voxels(vox)
    assert back.shape == (4, 4, 4) and back[0, 0, 0] and back[2, 2, 2] and not back[3, 3, 3]
    u = torch.tensor([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9], [1.5, 0.1, 0.1], [0.5, 0.5, 0.5]])
    assert lookup_voxels(vox, u).tolist() == [True, False, False, True]


def test_voxel_mask_is_any_of_the_8_corners():
    """Against the definition on a random mask with an odd shape: voxel (i, j, k) is on when
    any vertex (i + dx, j + dy, k + dz), dx, dy, dz in {0, 1}, is."""
    g = torch.Generator().manual_seed(0)
    vm = torch.rand(5, 4, 6, generator=g) < 0.08
    ref = torch.zeros(4, 3, 5, dtype=torch.bool)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                ref |= vm[dx : dx + 4, dy : dy + 3, dz : dz + 5]
    assert 0 < int(ref.sum()) < ref.numel()
    assert torch.equal(voxel_mask_from_vertices(vm), ref)


def test_total_variation_hand_computed():
    grid = torch.zeros(1, 2, 2, 2)
    grid[0, 1, 0, 0] = 2.0  # only the x-difference at the single voxel's lower corner: 4
    assert total_variation(grid).item() == pytest.approx(4.0)
    const = torch.full((3, 4, 4, 4), 1.7)
    assert total_variation(const).item() == 0.0


def test_gather_interpolate_gradcheck():
    from nvsbench.methods.numerics.interpolation import corner_indices_weights, gather_interpolate

    g = torch.Generator().manual_seed(4)
    flat = torch.randn(3 * 4 * 3, 2, dtype=torch.float64, generator=g, requires_grad=True)
    u = (0.05 + 0.9 * torch.rand(5, 3, dtype=torch.float64, generator=g)).requires_grad_(True)

    def fn(values, pts):
        idx, w = corner_indices_weights(pts, (3, 4, 3))
        return gather_interpolate(values, idx, w)

    assert torch.autograd.gradcheck(fn, (flat, u))


@pytest.mark.parametrize("numpy_route", [True, False])
def test_corner_weights_gradient_is_autograds_to_the_bit(numpy_route, monkeypatch):
    """The trilinear weights and their hand-written backward (points that carry a gradient)
    pass gradcheck and give, to the bit, what autograd gives for the broadcast products they
    replace, in float32 and float64, for points inside, on the faces of and outside the
    grid, on numpy views (the CPU's route) and on tensors."""
    from nvsbench.methods.numerics import interpolation
    from nvsbench.methods.numerics.interpolation import corner_indices_weights

    monkeypatch.setattr(interpolation, "on_numpy", lambda x: numpy_route)

    def plain(u, res):  # the broadcast products, differentiated by autograd
        scale = u.new_tensor([r - 1 for r in res])
        p = u.clamp(0.0, 1.0) * scale
        f = p - torch.minimum(p.floor(), scale - 1.0)
        wl = torch.stack([1.0 - f, f], dim=-1)
        w = wl[:, 0, :, None, None] * wl[:, 1, None, :, None] * wl[:, 2, None, None, :]
        return w.reshape(-1, 8)

    g = torch.Generator().manual_seed(12)
    res = (9, 5, 17)
    for dtype in (torch.float32, torch.float64):
        for n in (1, 7, 300, 20000):
            u = (torch.rand(n, 3, generator=g, dtype=torch.float64) * 1.2 - 0.1).to(dtype)
            u[::5, 1] = 0.25  # on a grid plane
            scale = torch.exp(3 * torch.randn(n, 8, generator=g, dtype=torch.float64))
            grad = (torch.randn(n, 8, generator=g, dtype=torch.float64) * scale).to(dtype)
            got, want = (u.clone().requires_grad_(), u.clone().requires_grad_())
            _, w = corner_indices_weights(got, res)
            assert torch.equal(w, plain(want, res))
            (g_got,) = torch.autograd.grad(w, got, grad)
            (g_want,) = torch.autograd.grad(plain(want, res), want, grad)
            assert torch.equal(g_got, g_want), (dtype, n)
    u = (0.05 + 0.9 * torch.rand(6, 3, dtype=torch.float64, generator=g)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: corner_indices_weights(x, res)[1], (u,))


@pytest.mark.parametrize("threads", [1, 2])
def test_one_column_gathers_are_the_row_gathers_to_the_bit(threads):
    """A one-column grid (density) is gathered and scattered as a 1-D tensor; the values and
    the gradients (duplicate indices summed) must equal the [V, 1] row gather's and scatter's
    to the bit, for gather_rows and for gather_interpolate's backward."""
    from nvsbench.methods.numerics.interpolation import gather_interpolate, gather_rows

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(31)
        for dtype in (torch.float32, torch.float64):
            flat = torch.rand(500, 1, generator=g, dtype=torch.float64).to(dtype)
            idx = torch.randint(0, 500, (3000, 8), generator=g)  # many duplicates
            up = torch.randn(3000, 8, 1, generator=g, dtype=torch.float64).to(dtype)
            got, want = flat.clone().requires_grad_(), flat.clone().requires_grad_()
            rows = gather_rows(got, idx)
            ref = want.index_select(0, idx.reshape(-1)).view(3000, 8, 1)
            assert torch.equal(rows, ref)
            (g_got,) = torch.autograd.grad(rows, got, up)
            (g_want,) = torch.autograd.grad(ref, want, up)
            assert torch.equal(g_got, g_want)
            # gather_interpolate: the grid's gradient is the [V, 1] scatter of w · grad rows
            w = torch.rand(3000, 8, generator=g, dtype=torch.float64).to(dtype)
            grad_out = torch.randn(3000, 1, generator=g, dtype=torch.float64).to(dtype)
            v = flat.clone().requires_grad_()
            (g_interp,) = torch.autograd.grad(gather_interpolate(v, idx, w), v, grad_out)
            scatter = (w[..., None] * grad_out[:, None, :]).reshape(-1, 1)
            expect = torch.zeros(500, 1, dtype=dtype).index_add_(0, idx.reshape(-1), scatter)
            assert torch.equal(g_interp, expect)
    finally:
        torch.set_num_threads(old)


def test_vertex_mask_occupied_matches_lookup_and_upsample():
    from nvsbench.methods.encodings.vertex_mask import VertexMask

    m = VertexMask((5, 4, 6))
    g = torch.Generator().manual_seed(5)
    vm = torch.rand(5, 4, 6, generator=g) > 0.8
    m.set(vm)
    u = torch.rand(2000, 3, generator=g) * 1.2 - 0.1
    inside = ((u >= 0) & (u < 1)).all(-1)
    assert torch.equal(m.occupied(u)[inside], lookup_voxels(m.voxel, u)[inside])
    assert not m.occupied(u)[(u < 0).any(-1)].any()
    # masked values, upsampled, are zero wherever the upsampled mask is off
    vals = torch.rand(1, 5, 4, 6, generator=g) * vm
    m.upsample((9, 7, 11))
    up = upsample_grid(vals, (9, 7, 11))[0]
    assert (up[~m.vertex] == 0).all() and (up[m.vertex] > 0).all()


def test_vertex_mask_state_dict_roundtrip_refreshes_caches():
    from nvsbench.methods.encodings.vertex_mask import VertexMask

    a = VertexMask(4)
    vm = torch.zeros(4, 4, 4, dtype=torch.bool)
    vm[0, 0, 0] = True
    a.set(vm)
    b = VertexMask(4)
    b.load_state_dict(a.state_dict())
    assert not b.all_on
    u = torch.tensor([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9]])
    assert b.occupied(u).tolist() == [True, False]
