"""The compiled kernels of the ``splat`` integrator's ``numba`` backend (numba, CPU).

The maths of :mod:`methods.integrators.splat` (its module docstring), each step and its
backward as one kernel over plain arrays; :mod:`methods.integrators.splat_numba` wraps them as
autograd Functions. Every kernel is generic over float32 / float64 (constants are float32, so a
float32 kernel stays float32 and a float64 one promotes them).

* :func:`project_forward` / :func:`project_backward`: EWA projection per Gaussian (a loop over
  Gaussians), the backward by hand in the same operation order as the torch route.
* :func:`bin_tiles`: the depth sort (a stable argsort) and a counting sort by tile, which keeps
  the depth order within a tile; also the (tile, Gaussian) pairs of each Gaussian, in tile
  order, for the reduction of the backward.
* :func:`pack_gaussians`: what compositing reads of a Gaussian, one row each.
* :func:`composite_forward`: per tile (in parallel), per pixel, the tile's list front to back;
  per pixel only the final transmittance and the number of list entries up to the last one
  composited are kept.
* :func:`composite_backward`: the paper's backward: per pixel, back to front from its last
  Gaussian, recomputing α and dividing T back; every (tile, Gaussian) pair has its own
  gradient row, written by its tile's thread only, and :func:`reduce_pairs` sums each
  Gaussian's rows in tile order. No atomics: the result does not depend on the thread count.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# The rules' thresholds, in the arrays' float type (rules(dtype), an argument of the kernels
# that use them): α clamp, smallest α composited, the stop, α / o at the 3σ ellipse.
RULES = (0.99, 1.0 / 255.0, 1e-4, math.exp(-0.5 * 3.0**2))
ALPHA_MAX, ALPHA_MIN, T_MIN, EXP_FOOTPRINT = range(4)  # their indices
FOOTPRINT_SIGMAS = np.float32(3.0)
ZERO = np.float32(0.0)
HALF = np.float32(0.5)
ONE = np.float32(1.0)
TWO = np.float32(2.0)
# A pair's gradient row: d means2d (x, y), d conic (a, b, c), d opacity, d colour (r, g, b),
# d depth.
ROW = 10
# A list entry's row (gather_pairs): the Gaussian's mean x, y, conic a, b, c, opacity, colour
# r, g, b, depth, and the q beyond which it cannot be composited (a cheap test before the exp).
ENTRY = 11
Q_MARGIN = np.float32(0.01)  # exp(-0.01) ≈ 0.99: far beyond float rounding of the exact test
FOOTPRINT_Q = np.float32(4.5)
INV_ALPHA_MIN = np.float32(255.0)

JIT = {"cache": True, "fastmath": False}


def rules(dtype) -> np.ndarray:
    """:data:`RULES` as an array of ``dtype`` (float32 kernels compare in float32, float64
    ones in float64, as the torch route does)."""
    return np.array(RULES, dtype=dtype)


@njit(parallel=True, **JIT)
def project_forward(means, covs, opac, rot, trans, f, cx, cy, width, height, near, dil, lim, cst):
    """``(means2d [n, 2], conics [n, 3], depths [n], radii [n], reach [n])`` (the torch route's
    :func:`~methods.integrators.splat.project_gaussians`; ``lim`` = the clamps on x/z, y/z;
    ``cst`` = :func:`rules`)."""
    n = means.shape[0]
    dt = means.dtype
    m2 = np.empty((n, 2), dt)
    con = np.empty((n, 3), dt)
    dep = np.empty(n, dt)
    radii = np.empty(n, dt)
    reach = np.empty(n, dt)
    for i in prange(n):
        x, y, z, zs, visible, _, _, a, b, c, det, ok, _ = _view(
            means, covs, i, rot, trans, f, near, dil, lim
        )
        m2[i, 0] = f * x / zs + cx
        m2[i, 1] = f * y / zs + cy
        dep[i] = z
        det_s = det if ok else ONE
        con[i, 0] = c / det_s
        con[i, 1] = -b / det_s
        con[i, 2] = a / det_s
        mid = HALF * (a + c)
        lam = mid + math.sqrt(max(mid * mid - det, ZERO))
        root = math.sqrt(max(lam, ZERO))
        rad = FOOTPRINT_SIGMAS * root if ok else ZERO
        mx, my = m2[i, 0], m2[i, 1]
        if mx + rad < ZERO or mx - rad > width or my + rad < ZERO or my - rad > height:
            rad = ZERO
        radii[i] = rad
        sig = TWO * math.log(max(opac[i] / cst[ALPHA_MIN], ONE))
        reach[i] = min(rad, math.sqrt(sig) * root)
    return m2, con, dep, radii, reach


@njit(**JIT)
def _view(means, covs, i, rot, trans, f, near, dil, lim):
    """Gaussian ``i`` in view space, the steps both projection kernels share: ``(x, y, z, zs,
    visible, tx, ty, a, b, c, det, ok, t)``: ``zs`` the depth divided by (1 when culled),
    ``tx, ty`` the clamped x/z, y/z, ``(a, b, c)`` the dilated 2D covariance, ``t = J W``
    [2, 3] (the projection's Jacobian at the centre times the world → view rotation)."""
    x = rot[0, 0] * means[i, 0] + rot[0, 1] * means[i, 1] + rot[0, 2] * means[i, 2] + trans[0]
    y = rot[1, 0] * means[i, 0] + rot[1, 1] * means[i, 1] + rot[1, 2] * means[i, 2] + trans[1]
    z = rot[2, 0] * means[i, 0] + rot[2, 1] * means[i, 1] + rot[2, 2] * means[i, 2] + trans[2]
    visible = z > near
    zs = z if visible else ONE
    tx = min(max(x / zs, -lim[0]), lim[0])
    ty = min(max(y / zs, -lim[1]), lim[1])
    j00, j02 = f / zs, -f * tx / zs
    j11, j12 = f / zs, -f * ty / zs
    t = np.empty((2, 3), means.dtype)
    for k in range(3):
        t[0, k] = j00 * rot[0, k] + j02 * rot[2, k]
        t[1, k] = j11 * rot[1, k] + j12 * rot[2, k]
    a = b = c = ZERO
    for k in range(3):
        s0 = t[0, 0] * covs[i, 0, k] + t[0, 1] * covs[i, 1, k] + t[0, 2] * covs[i, 2, k]
        s1 = t[1, 0] * covs[i, 0, k] + t[1, 1] * covs[i, 1, k] + t[1, 2] * covs[i, 2, k]
        a += s0 * t[0, k]
        b += s0 * t[1, k]
        c += s1 * t[1, k]
    a += dil
    c += dil
    det = a * c - b * b
    ok = visible and det > ZERO
    return x, y, z, zs, visible, tx, ty, a, b, c, det, ok, t


@njit(parallel=True, **JIT)
def project_backward(means, covs, rot, trans, f, near, dil, lim, g_m2, g_con, g_dep):
    """``(d means [n, 3], d covariances [n, 3, 3])`` from the gradients of means2d, conics and
    depths (autograd's of the torch route: the clamps pass gradient inside their range, only
    the ``01`` entry of the 2D covariance is read, culled Gaussians see ``z`` as 1)."""
    n = means.shape[0]
    dt = means.dtype
    d_means = np.empty((n, 3), dt)
    d_covs = np.empty((n, 3, 3), dt)
    for i in prange(n):
        x, y, z, zs, visible, tx, ty, a, b, c, det, ok, t = _view(
            means, covs, i, rot, trans, f, near, dil, lim
        )
        ux, uy = x / zs, y / zs
        gA, gB, gC = g_con[i, 0], g_con[i, 1], g_con[i, 2]
        if ok:
            s = (gA * c - gB * b + gC * a) / (det * det)
            da = gC / det - s * c
            db = -gB / det + TWO * b * s
            dc = gA / det - s * a
        else:
            da, db, dc = gC, -gB, gA
        # G = [[da, db], [0, dc]]: dΣ = tᵀ G t, dt = G t Σᵀ + Gᵀ t Σ
        g = np.zeros((2, 2), dt)
        g[0, 0], g[0, 1], g[1, 1] = da, db, dc
        for k in range(3):
            for m in range(3):
                acc = ZERO
                for r in range(2):
                    for q in range(2):
                        acc += t[r, k] * g[r, q] * t[q, m]
                d_covs[i, k, m] = acc
        dtm = np.zeros((2, 3), dt)
        for r in range(2):
            for k in range(3):
                acc = ZERO
                for q in range(2):
                    for m in range(3):
                        acc += g[r, q] * t[q, m] * covs[i, k, m]
                        acc += g[q, r] * t[q, m] * covs[i, m, k]
                dtm[r, k] = acc
        # t = J W → dJ = dt Wᵀ (only J's entries 00, 02, 11, 12 vary)
        dj00 = dtm[0, 0] * rot[0, 0] + dtm[0, 1] * rot[0, 1] + dtm[0, 2] * rot[0, 2]
        dj02 = dtm[0, 0] * rot[2, 0] + dtm[0, 1] * rot[2, 1] + dtm[0, 2] * rot[2, 2]
        dj11 = dtm[1, 0] * rot[1, 0] + dtm[1, 1] * rot[1, 1] + dtm[1, 2] * rot[1, 2]
        dj12 = dtm[1, 0] * rot[2, 0] + dtm[1, 1] * rot[2, 1] + dtm[1, 2] * rot[2, 2]
        zs2 = zs * zs
        d_zs = -f / zs2 * (dj00 + dj11) + f * tx / zs2 * dj02 + f * ty / zs2 * dj12
        d_tx, d_ty = -f / zs * dj02, -f / zs * dj12
        gx, gy = g_m2[i, 0], g_m2[i, 1]
        dx = f / zs * gx
        dy = f / zs * gy
        d_zs += -f * x / zs2 * gx - f * y / zs2 * gy
        if -lim[0] <= ux <= lim[0]:
            dx += d_tx / zs
            d_zs += -x / zs2 * d_tx
        if -lim[1] <= uy <= lim[1]:
            dy += d_ty / zs
            d_zs += -y / zs2 * d_ty
        dz = g_dep[i] + (d_zs if visible else ZERO)
        for k in range(3):
            d_means[i, k] = rot[0, k] * dx + rot[1, k] * dy + rot[2, k] * dz
    return d_means, d_covs


@njit(**JIT)
def bin_tiles(means2d, reach, depths, tile_f, tiles_x, tiles_y):
    """``(tile_off [n_tiles + 1], ids [pairs], pair_off [n + 1], pair_of [pairs])``: tile
    ``t``'s Gaussians, front to back, are ``ids[tile_off[t]:tile_off[t + 1]]`` (every Gaussian
    whose square ``centre ± reach`` touches the tile; ``tile_f`` the tile side in the arrays'
    float type); Gaussian ``g``'s pairs, in tile order,
    are the slots ``pair_of[pair_off[g]:pair_off[g + 1]]``."""
    n = means2d.shape[0]
    n_tiles = tiles_x * tiles_y
    order = np.argsort(depths, kind="mergesort")  # stable: ties keep the index order
    rect = np.zeros((n, 4), np.int64)  # x0, x1, y0, y1 (x1 < x0: not drawn)
    rect[:, 1] = -1
    counts = np.zeros(n_tiles + 1, np.int64)
    per = np.zeros(n + 1, np.int64)
    for g in range(n):
        r = reach[g]
        if not r > ZERO:
            continue
        x0 = math.floor((means2d[g, 0] - r) / tile_f)
        x1 = math.floor((means2d[g, 0] + r) / tile_f)
        y0 = math.floor((means2d[g, 1] - r) / tile_f)
        y1 = math.floor((means2d[g, 1] + r) / tile_f)
        if x1 < 0 or x0 >= tiles_x or y1 < 0 or y0 >= tiles_y:
            continue
        x0, x1 = max(int(x0), 0), min(int(x1), tiles_x - 1)
        y0, y1 = max(int(y0), 0), min(int(y1), tiles_y - 1)
        rect[g, 0], rect[g, 1], rect[g, 2], rect[g, 3] = x0, x1, y0, y1
        per[g + 1] = (x1 - x0 + 1) * (y1 - y0 + 1)
        for ty in range(y0, y1 + 1):
            for tx in range(x0, x1 + 1):
                counts[ty * tiles_x + tx + 1] += 1
    tile_off = np.cumsum(counts)
    pair_off = np.cumsum(per)
    pairs = tile_off[n_tiles]
    ids = np.empty(pairs, np.int64)
    pair_of = np.empty(pairs, np.int64)
    cursor = tile_off[:n_tiles].copy()
    for j in range(n):
        g = order[j]
        x0, x1, y0, y1 = rect[g, 0], rect[g, 1], rect[g, 2], rect[g, 3]
        k = pair_off[g]
        for ty in range(y0, y1 + 1):
            for tx in range(x0, x1 + 1):
                t = ty * tiles_x + tx
                s = cursor[t]
                cursor[t] += 1
                ids[s] = g
                pair_of[k] = s
                k += 1
    return tile_off, ids, pair_off, pair_of


@njit(parallel=True, **JIT)
def pack_gaussians(means2d, conics, opac, colors, depths):
    """``[n, ENTRY]``: what compositing reads of each Gaussian (:data:`ENTRY`'s layout) in one
    row."""
    n = opac.shape[0]
    out = np.empty((n, ENTRY), means2d.dtype)
    for g in prange(n):
        out[g, 0], out[g, 1] = means2d[g, 0], means2d[g, 1]
        out[g, 2], out[g, 3], out[g, 4] = conics[g, 0], conics[g, 1], conics[g, 2]
        out[g, 5] = opac[g]
        out[g, 6], out[g, 7], out[g, 8] = colors[g, 0], colors[g, 1], colors[g, 2]
        out[g, 9] = depths[g]
        # raw ≥ floor ⇔ q ≤ min(4.5, ln(255 o)); past it by Q_MARGIN, surely not composited
        o255 = opac[g] * INV_ALPHA_MIN
        out[g, 10] = min(FOOTPRINT_Q, math.log(o255)) + Q_MARGIN if o255 > ZERO else -ONE
    return out


@njit(**JIT)
def _alpha(px, py, pg, s, cst):
    """``(raw, floor, q, dx, dy)`` of Gaussian ``s`` (a row of ``pg``, :func:`pack_gaussians`)
    at pixel centre ``(px, py)``:
    ``raw = o · exp(-q)``, composited when ``raw >= floor`` (inside the 3σ ellipse and
    ``α ≥ 1/255``); ``raw = -1`` where ``q`` is surely past that (no exp)."""
    dx = px - pg[s, 0]
    dy = py - pg[s, 1]
    q = dx * (pg[s, 2] * HALF * dx + pg[s, 3] * dy) + pg[s, 4] * HALF * dy * dy
    if q > pg[s, 10]:
        return -ONE, ZERO, q, dx, dy
    o = pg[s, 5]
    raw = o * math.exp(-q)
    floor = max(o * cst[EXP_FOOTPRINT], cst[ALPHA_MIN])
    return raw, floor, q, dx, dy


@njit(**JIT)
def _rect_q_min(pg, e, x0, x1, y0, y1):
    """The least ``q`` of Gaussian ``e`` over the rectangle ``[x0, x1] × [y0, y1]`` (a tile's
    pixel centres): 0 with the centre inside, else the least over its four edges."""
    mx, my = pg[e, 0], pg[e, 1]
    a, b, c = pg[e, 2], pg[e, 3], pg[e, 4]
    if (x0 <= mx <= x1 and y0 <= my <= y1) or not (a > ZERO and c > ZERO):
        return ZERO
    best = np.inf
    for dx in (x0 - mx, x1 - mx):
        dy = min(max(-b * dx / c, y0 - my), y1 - my)
        best = min(best, HALF * (a * dx * dx + TWO * b * dx * dy + c * dy * dy))
    for dy in (y0 - my, y1 - my):
        dx = min(max(-b * dy / a, x0 - mx), x1 - mx)
        best = min(best, HALF * (a * dx * dx + TWO * b * dx * dy + c * dy * dy))
    return best


@njit(**JIT)
def _tile_entries(pg, ids, tile_off, t, xs, ys, tile, tiles_x, width, height):
    """The slots of tile ``t``'s list whose Gaussian can be composited at one of its pixels
    (its least ``q`` over the tile within the Gaussian's limit, row 10 of ``pg``), in list
    order: the others fail every pixel's test, so both passes skip them per tile."""
    ty = t // tiles_x
    tx = t - ty * tiles_x
    x0, x1 = xs[tx * tile], xs[min(tx * tile + tile, width) - 1]
    y0, y1 = ys[ty * tile], ys[min(ty * tile + tile, height) - 1]
    s0, s1 = tile_off[t], tile_off[t + 1]
    loc = np.empty(s1 - s0, np.int64)
    m = 0
    for s in range(s0, s1):
        e = ids[s]
        if _rect_q_min(pg, e, x0, x1, y0, y1) <= pg[e, 10]:
            loc[m] = s
            m += 1
    return loc[:m]


@njit(parallel=True, **JIT)
def composite_forward(pg, ids, tile_off, xs, ys, tile, tiles_x, width, height, cst):
    """``(rgb [H*W, 3], opacity [H*W], depth [H*W], t_end [H*W], last [H*W], pairs [H*W])``:
    front to back over each pixel's tile list (``pg`` from :func:`pack_gaussians`; ``xs``,
    ``ys`` the pixel-centre coordinates); ``last`` = entries of the tile's
    :func:`_tile_entries` up to the last composited one, ``t_end`` the transmittance after
    it."""
    n_pix = width * height
    dt = pg.dtype
    rgb = np.zeros((n_pix, 3), dt)
    opacity = np.zeros(n_pix, dt)
    depth = np.zeros(n_pix, dt)
    t_end = np.ones(n_pix, dt)
    last = np.zeros(n_pix, np.int64)
    pairs = np.zeros(n_pix, np.int64)
    n_tiles = tile_off.shape[0] - 1
    for t in prange(n_tiles):
        ty = t // tiles_x
        tx = t - ty * tiles_x
        loc = _tile_entries(pg, ids, tile_off, t, xs, ys, tile, tiles_x, width, height)
        for j in range(ty * tile, min(ty * tile + tile, height)):
            for i in range(tx * tile, min(tx * tile + tile, width)):
                px, py = xs[i], ys[j]
                T = ONE
                cr = cg = cb = cz = co = ZERO
                end = 0
                cnt = 0
                for k in range(loc.shape[0]):
                    e = ids[loc[k]]
                    raw, floor, _, _, _ = _alpha(px, py, pg, e, cst)
                    if raw < floor:
                        continue
                    alpha = min(raw, cst[ALPHA_MAX])
                    tn = T * (ONE - alpha)
                    if tn < cst[T_MIN]:
                        break
                    w = alpha * T
                    cr += w * pg[e, 6]
                    cg += w * pg[e, 7]
                    cb += w * pg[e, 8]
                    cz += w * pg[e, 9]
                    co += w
                    T = tn
                    end = k + 1
                    cnt += 1
                p = j * width + i
                rgb[p, 0], rgb[p, 1], rgb[p, 2] = cr, cg, cb
                opacity[p], depth[p], t_end[p], last[p], pairs[p] = co, cz, T, end, cnt
    return rgb, opacity, depth, t_end, last, pairs


@njit(parallel=True, **JIT)
def composite_backward(pg, ids, tile_off, xs, ys, tile, tiles_x, width, height, cst, t_end,
                       last, g_rgb, g_opa, g_dep, rows):  # fmt: skip
    """Into ``rows [pairs, ROW]`` (any contents; each tile zeroes its own): one gradient row
    (:data:`ROW`'s layout) per list entry, from the gradients of the image's colour, opacity
    and depth: per pixel back to front from its last composited entry, ``T`` recovered by
    dividing out ``1 − α`` (module docstring)."""
    n_tiles = tile_off.shape[0] - 1
    for t in prange(n_tiles):
        ty = t // tiles_x
        tx = t - ty * tiles_x
        rows[tile_off[t] : tile_off[t + 1], :] = ZERO
        loc = _tile_entries(pg, ids, tile_off, t, xs, ys, tile, tiles_x, width, height)
        for j in range(ty * tile, min(ty * tile + tile, height)):
            for i in range(tx * tile, min(tx * tile + tile, width)):
                p = j * width + i
                px, py = xs[i], ys[j]
                T = t_end[p]
                gr, gg, gb = g_rgb[p, 0], g_rgb[p, 1], g_rgb[p, 2]
                go, gz = g_opa[p], g_dep[p]
                sr = sg = sb = sz = so = ZERO  # Σ w f of the entries behind
                for k in range(last[p] - 1, -1, -1):
                    s = loc[k]
                    e = ids[s]
                    raw, floor, q, dx, dy = _alpha(px, py, pg, e, cst)
                    if raw < floor:
                        continue
                    alpha = min(raw, cst[ALPHA_MAX])
                    keep = ONE - alpha
                    T = T / keep  # the transmittance in front of this entry
                    w = alpha * T
                    r, g, b, z = pg[e, 6], pg[e, 7], pg[e, 8], pg[e, 9]
                    rows[s, 6] += w * gr
                    rows[s, 7] += w * gg
                    rows[s, 8] += w * gb
                    rows[s, 9] += w * gz
                    d_alpha = gr * (T * r - sr / keep) + gg * (T * g - sg / keep)
                    d_alpha += gb * (T * b - sb / keep) + gz * (T * z - sz / keep)
                    d_alpha += go * (T - so / keep)
                    sr += w * r
                    sg += w * g
                    sb += w * b
                    sz += w * z
                    so += w
                    if raw > cst[ALPHA_MAX]:  # the clamp: no gradient
                        continue
                    rows[s, 5] += d_alpha * math.exp(-q)
                    d_q = -d_alpha * raw
                    ca, cb_, cc = pg[e, 2], pg[e, 3], pg[e, 4]
                    rows[s, 0] -= d_q * (ca * dx + cb_ * dy)
                    rows[s, 1] -= d_q * (cb_ * dx + cc * dy)
                    rows[s, 2] += d_q * HALF * dx * dx
                    rows[s, 3] += d_q * dx * dy
                    rows[s, 4] += d_q * HALF * dy * dy
    return rows


@njit(parallel=True, **JIT)
def reduce_pairs(rows, pair_off, pair_of):
    """``[n, 10]``: each Gaussian's gradient, its pair rows summed in tile order."""
    n = pair_off.shape[0] - 1
    out = np.zeros((n, ROW), rows.dtype)
    for g in prange(n):
        for k in range(pair_off[g], pair_off[g + 1]):
            s = pair_of[k]
            for c in range(ROW):
                out[g, c] += rows[s, c]
    return out
