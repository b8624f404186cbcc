"""Gradients of the fields' parameter gathers are the same from run to run at 2 threads.

Advanced indexing's backward (``index_put_`` with accumulate) sums duplicate rows in an order
that changes from run to run with more than one thread on this torch, so NSVF, NGP and
Plenoxels cells trained at 2 threads changed in their last digits (up to 0.1 dB after a quick
budget). Their gathers use ``index_select``, whose backward (``index_add_``) accumulates in
index order at any thread count, so these gradients must repeat bit for bit and equal the
1-thread ones.
"""

import torch

from nvsbench.methods.encodings.hashgrid import HashGrid
from nvsbench.methods.encodings.sparse_voxels import SparseVoxels
from nvsbench.methods.fields.plenoxels import sampled_total_variation

REPEATS = 3


def grads(param, loss_fn, threads):
    torch.set_num_threads(threads)
    out = []
    for _ in range(REPEATS):
        param.grad = None
        loss_fn().backward()
        out.append(param.grad.clone())
    return out


def assert_repeats(param, loss_fn):
    before = torch.get_num_threads()
    try:
        two = grads(param, loss_fn, 2)
        one = grads(param, loss_fn, 1)
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(two[0], g) for g in two[1:]), "2 threads: gradient changed"
    assert torch.equal(two[0], one[0]), "2 threads and 1 thread differ"


def test_sparse_voxel_embeddings():
    g = torch.Generator().manual_seed(0)
    sv = SparseVoxels([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]], resolution=8, embed_dim=16)
    n = 60_000  # many points per voxel: every vertex row gathered hundreds of times
    vid = torch.randint(0, sv.voxel_vertices.shape[0], (n,), generator=g)
    frac = torch.rand(n, 3, generator=g)
    up = torch.randn(n, 16, generator=g)
    assert_repeats(sv.embeddings, lambda: (sv.interpolate(vid, frac) * up).sum())


def test_hash_grid_table():
    g = torch.Generator().manual_seed(1)
    grid = HashGrid(
        n_levels=4, n_features=2, log2_table_size=12, base_resolution=8, max_resolution=64
    )
    x = torch.rand(60_000, 3, generator=g)
    up = torch.randn(60_000, grid.out_dim, generator=g)
    assert_repeats(grid.table, lambda: (grid(x) * up).sum())


def test_plenoxels_sampled_tv():
    res = (9, 9, 9)
    flat = torch.randn(9 * 9 * 9, 27, generator=torch.Generator().manual_seed(2))
    flat.requires_grad_(True)
    mask = torch.ones(8, 8, 8, dtype=torch.bool)

    def loss():
        gen = torch.Generator().manual_seed(3)  # the same voxels each time
        return sampled_total_variation(flat, res, mask, 50_000, gen)

    assert_repeats(flat, loss)
