"""Multiresolution hash encoding: indexing, hashing, interpolation, gradients."""

from __future__ import annotations

import math

import torch

from nvsbench.methods.encodings.hashgrid import (
    HASH_PRIMES,
    INIT_SCALE,
    HashGrid,
    growth_factor,
    hash_encode_reference,
    level_resolutions,
    spatial_hash,
)


def _all_vertices(res: int) -> torch.Tensor:
    ax = torch.arange(res + 1)
    return torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), dim=-1).reshape(-1, 3)


def _rows_of_vertices(grid: HashGrid, level: int, verts: torch.Tensor) -> torch.Tensor:
    """Rows the fast path assigns to lattice vertices of ``level``: encode points just inside
    each vertex's cell so the vertex is that cell's corner 0 (vertices on the upper faces are
    corner 7 of the last cell)."""
    res = grid.resolutions[level]
    cell = verts.clamp(max=res - 1)
    corner = verts - cell  # 0 or 1 per axis
    corner_id = corner[:, 0] + 2 * corner[:, 1] + 4 * corner[:, 2]
    x = (cell.double() + 0.5) / res
    rows, _ = grid.corner_indices(x)
    return rows[torch.arange(len(verts)), level, corner_id]


def test_resolutions_follow_the_paper():
    b = growth_factor(16, 16, 2048)
    assert math.isclose(b, math.exp(math.log(2048 / 16) / 15))
    res = level_resolutions(16, 16, b)
    assert res[0] == 16 and res == [math.floor(16 * b**level) for level in range(16)]
    assert abs(res[-1] - 2048) <= 1  # floor of a float power


def test_indices_in_range_and_dense_levels_bijective():
    grid = HashGrid(
        n_levels=6, n_features=2, log2_table_size=12, base_resolution=4, max_resolution=64
    ).double()
    table = 1 << 12
    dense = [level for level, r in enumerate(grid.resolutions) if (r + 1) ** 3 <= table]
    hashed = [level for level in range(6) if level not in dense]
    assert dense and hashed, grid.resolutions
    x = torch.rand(4000, 3, dtype=torch.float64)
    rows, w = grid.corner_indices(x)
    offsets = torch.tensor([sum(grid.sizes[:level]) for level in range(6)])
    local = rows - offsets[None, :, None]
    sizes = torch.tensor(grid.sizes)[None, :, None]
    assert bool((local >= 0).all()) and bool((local < sizes).all())
    assert torch.allclose(w.sum(-1), torch.ones_like(w[..., 0]))
    for level in dense:
        verts = _all_vertices(grid.resolutions[level])
        r = _rows_of_vertices(grid, level, verts) - offsets[level]
        # one row per vertex, every row used: a bijection onto the level's table
        assert grid.sizes[level] == (grid.resolutions[level] + 1) ** 3
        assert torch.equal(r.sort().values, torch.arange(grid.sizes[level]))
    for level in hashed:
        verts = _all_vertices(grid.resolutions[level])
        r = _rows_of_vertices(grid, level, verts) - offsets[level]
        assert grid.sizes[level] == table
        assert r.unique().numel() < len(verts)  # more vertices than rows: collisions
        # and the rows are the paper's hash of the vertex coordinates
        assert torch.equal(r, spatial_hash(verts, 12))


def test_spatial_hash_matches_uint32_arithmetic():
    coords = torch.randint(0, 5000, (500, 3))
    fast = spatial_hash(coords, 19)
    for c, h in zip(coords.tolist(), fast.tolist(), strict=True):
        ref = 0
        for k in range(3):
            ref ^= (c[k] * HASH_PRIMES[k]) & 0xFFFFFFFF
        assert h == ref % (1 << 19)


def test_encoding_matches_slow_reference():
    torch.manual_seed(0)
    grid = HashGrid(
        n_levels=5, n_features=3, log2_table_size=10, base_resolution=3, max_resolution=40
    ).double()
    with torch.no_grad():
        grid.table.normal_()
    x = torch.rand(60, 3, dtype=torch.float64)
    x[0] = 1.0  # upper faces
    x[1] = 0.0
    ref = hash_encode_reference(grid, x)
    assert torch.allclose(grid(x), ref, atol=1e-12)


def test_per_level_trilinear_is_exact_on_linear_tables():
    """A dense level whose table holds a linear function of the vertex positions interpolates
    it exactly."""
    grid = HashGrid(
        n_levels=1, n_features=1, log2_table_size=12, base_resolution=8, max_resolution=8
    ).double()
    verts = _all_vertices(8).double() / 8
    a = torch.tensor([0.3, -1.2, 2.0], dtype=torch.float64)
    with torch.no_grad():
        rows = _rows_of_vertices(grid, 0, _all_vertices(8))
        grid.table[rows, 0] = verts @ a + 0.5
    x = torch.rand(200, 3, dtype=torch.float64)
    assert torch.allclose(grid(x)[:, 0], x @ a + 0.5, atol=1e-12)


def test_init_range_and_gradients_reach_the_table():
    grid = HashGrid(
        n_levels=4, n_features=2, log2_table_size=10, base_resolution=4, max_resolution=32
    )
    assert float(grid.table.detach().abs().max()) <= INIT_SCALE
    x = torch.rand(300, 3)
    grid(x).pow(2).sum().backward()
    g = grid.table.grad
    assert g is not None and bool(torch.isfinite(g).all())
    rows, _ = grid.corner_indices(x)
    touched = torch.zeros(grid.table.shape[0], dtype=torch.bool)
    touched[rows.reshape(-1)] = True
    assert bool((g[~touched] == 0).all()) and bool((g[touched].abs().sum(-1) > 0).any())


def test_gradient_matches_reference_in_float64():
    torch.manual_seed(1)
    grid = HashGrid(
        n_levels=3, n_features=2, log2_table_size=8, base_resolution=3, max_resolution=20
    ).double()
    with torch.no_grad():
        grid.table.normal_()
    x = torch.rand(7, 3, dtype=torch.float64)
    target = torch.randn(7, grid.out_dim, dtype=torch.float64)
    (grid(x) * target).sum().backward()
    # The encoding is linear in the table: d/dT Σ target·enc = Σ_points w · target at rows.
    rows, w = grid.corner_indices(x)
    expected = torch.zeros_like(grid.table)
    tgt = target.reshape(7, 3, 1, 2)
    expected.index_put_((rows.reshape(-1),), (w[..., None] * tgt).reshape(-1, 2), accumulate=True)
    assert torch.allclose(grid.table.grad, expected, atol=1e-12)


def test_bad_input_shape_fails_loudly():
    grid = HashGrid(
        n_levels=2, n_features=2, log2_table_size=8, base_resolution=2, max_resolution=4
    )
    try:
        grid(torch.rand(5, 2))
    except ValueError as e:
        assert "[n, 3]" in str(e)
    else:
        raise AssertionError("expected a ValueError for [n, 2] input")
