"""A brute-force numpy reference for ray/triangle queries, with tolerances.

Möller–Trumbore in float64 over every (ray, triangle) pair. grove's watertight float32 test
and this one can disagree on rays that graze an edge or a vertex, on triangles seen edge-on and
on hits at the ends of [tmin, tmax], so each pair is classified as

- a strict hit: inside the triangle and the range with a margin (grove must see it); the
  margins are in world units and grow for grazing rays and thin triangles, where float32
  rounding moves the crossing point more; triangles seen edge-on and slivers are never
  strict hits,
- a loose hit: inside within the margin (grove may or may not see it),
- a miss: outside even with the margin (grove must not report it).

A closest-hit answer is accepted when its t lies between the nearest loose hit and the nearest
strict hit (within tolerance) and its prim is a loose hit at that t: ties at equal t go to any
of the tied triangles. An any-hit answer must be True with a strict hit and False without a
loose one.
"""
import numpy as np

EDGE_MARGIN = 1e-5  # inside or outside the edges by this, times (scale + distance)
EDGE_ON = 1e-3   # |cos| between the ray and the triangle's normal below this: seen edge-on
SLIVER = 1e-3    # twice the area over the longest edge squared below this: a sliver


def t_tolerance(t, scale, cos=1.0, quality=1.0):
    """float32 rounding moves a hit along a ray by about ulp / (cos * quality): grazing rays and
    thin triangles get more room."""
    cond = 1.0 / (np.maximum(cos, EDGE_ON) * np.maximum(quality, SLIVER))
    return (1e-4 + 1e-5 * cond) * (np.abs(t) + scale)


def pair_tests(vertices, indices, org, dirs, tmin, tmax, scale):
    """(t, u, v, strict, loose, ill, tol) arrays of shape (N, T) in float64."""
    v = vertices.astype(np.float64)[indices.astype(np.int64)]  # (T, 3, 3)
    a, b, c = v[:, 0], v[:, 1], v[:, 2]
    e1, e2 = b - a, c - a
    o = org.astype(np.float64)[:, None, :]
    d = dirs.astype(np.float64)[:, None, :]
    p = np.cross(d, e2[None])
    det = np.einsum("ntk,tk->nt", p, e1)
    norm = np.linalg.norm(d, axis=2) * np.linalg.norm(np.cross(e1, e2), axis=1)[None]
    cos = np.abs(det) / np.maximum(norm, 1e-300)
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)[None]
    longest = np.max([np.sum(x * x, axis=1) for x in (e1, e2, c - b)], axis=0)[None]
    quality = area2 / np.maximum(longest, 1e-300)
    # Edge-on triangles and slivers (degenerate ones too): t and the sides are ill-conditioned,
    # so the ray may or may not be counted as touching them.
    ill = (cos < EDGE_ON) | (quality < SLIVER)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(ill, 1.0, det)
        s = o - a[None]
        u = np.einsum("ntk,ntk->nt", s, p) * inv
        q = np.cross(s, e1[None])
        w = np.einsum("ntk,ntk->nt", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("ntk,tk->nt", q, e2) * inv
    lo = tmin.astype(np.float64)[:, None]
    hi = tmax.astype(np.float64)[:, None]
    tol = t_tolerance(t, scale, cos, quality)
    # Distances of the hit point inside each edge (barycentric times height), against a margin
    # in world units: slivers get no more room than fat triangles.
    heights = [area2 / np.maximum(np.linalg.norm(x, axis=1)[None], 1e-300) for x in (c - b, a - c, b - a)]
    inside = np.minimum(np.minimum((1 - u - w) * heights[0], u * heights[1]), w * heights[2])
    # ... and rounding moves a grazing ray's crossing point in the plane by about 1 / cos.
    margin = EDGE_MARGIN * (scale + np.abs(t) * np.linalg.norm(d, axis=2)) / np.maximum(cos, EDGE_ON)
    strict = ~ill & (inside > margin) & (t > lo + tol) & (t < hi - tol)
    loose = (inside > -margin) & (t >= lo - tol) & (t <= hi + tol)
    loose |= ill
    return t, u, w, strict, loose, ill, tol


def check_closest(vertices, indices, org, dirs, tmin, tmax, hits, scale=1.0, chunk=256):
    """Asserts that hits (t, prim, u, v numpy arrays) are an acceptable closest-hit answer."""
    t_g, prim_g, u_g, v_g = (np.asarray(x) for x in hits)
    n = len(org)
    assert t_g.shape == (n,) and prim_g.shape == (n,)
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(n, s0 + chunk))
        t, u, w, strict, loose, ill, tol_pair = pair_tests(
            vertices, indices, org[sl], dirs[sl], tmin[sl], tmax[sl], scale)
        t_strict = np.where(strict, t, np.inf).min(axis=1)
        t_strict_hi = np.where(strict, t + tol_pair, np.inf).min(axis=1)
        t_loose_lo = np.where(loose & ~ill, t - tol_pair, np.inf).min(axis=1)
        for k, i in enumerate(range(sl.start, sl.stop)):
            p = int(prim_g[i])
            if p < 0:
                first = int(np.argmin(np.where(strict[k], t[k], np.inf)))
                assert not np.isfinite(t_strict[k]), (
                    f"ray {i}: grove misses, the reference hits prim {first} at t {t_strict[k]}")
                assert t_g[i] == np.float32(tmax[i]), f"ray {i}: a miss must have t = tmax"
                continue
            assert 0 <= p < len(indices), f"ray {i}: prim {p} out of range"
            assert loose[k, p], f"ray {i}: grove hits prim {p} at t {t_g[i]}, which the reference misses"
            tol = tol_pair[k, p] if not ill[k, p] else t_tolerance(t_g[i], scale)
            assert t_g[i] <= t_strict_hi[k], (
                f"ray {i}: grove's hit (prim {p}, t {t_g[i]}) is behind the reference's (t {t_strict[k]})")
            if not ill[k, p]:
                assert abs(t_g[i] - t[k, p]) <= tol, f"ray {i}: t {t_g[i]} vs the reference's {t[k, p]}"
                assert t_g[i] >= t_loose_lo[k], f"ray {i}: t {t_g[i]} before every reference hit"
                # (u, v) name the hit point: on the ray at t, within the t tolerance.
                tri = vertices[indices[p]].astype(np.float64)
                on_tri = tri[0] + u_g[i] * (tri[1] - tri[0]) + v_g[i] * (tri[2] - tri[0])
                on_ray = org[i].astype(np.float64) + float(t_g[i]) * dirs[i].astype(np.float64)
                dn = np.linalg.norm(dirs[i].astype(np.float64))
                assert np.linalg.norm(on_tri - on_ray) <= 2 * tol * dn + 1e-5 * np.abs(tri).max(), (
                    f"ray {i}: barycentrics ({u_g[i]}, {v_g[i]}) are not the hit point")
                assert u_g[i] >= -1e-6 and v_g[i] >= -1e-6 and u_g[i] + v_g[i] <= 1 + 1e-5, (
                    f"ray {i}: barycentrics ({u_g[i]}, {v_g[i]}) outside the triangle")
                # Where the ray is not grazing and the triangle not a sliver, they also match the
                # reference's closely (elsewhere (u, v) are ill-conditioned).
                nrm = np.cross(tri[1] - tri[0], tri[2] - tri[0])
                cos = abs(np.dot(nrm, dirs[i])) / (np.linalg.norm(nrm) * dn)
                edges = max(np.sum((tri[1] - tri[0]) ** 2), np.sum((tri[2] - tri[1]) ** 2),
                            np.sum((tri[0] - tri[2]) ** 2))
                if cos > 0.1 and np.linalg.norm(nrm) > 0.1 * edges:
                    assert abs(u_g[i] - u[k, p]) <= 1e-3 and abs(v_g[i] - w[k, p]) <= 1e-3, (
                        f"ray {i}: barycentrics ({u_g[i]}, {v_g[i]}) vs ({u[k, p]}, {w[k, p]})")


def check_any(vertices, indices, org, dirs, tmin, tmax, occluded, scale=1.0, chunk=256):
    """Asserts that occluded (bool numpy array) is an acceptable any-hit answer."""
    occ = np.asarray(occluded)
    n = len(org)
    assert occ.shape == (n,) and occ.dtype == np.bool_
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(n, s0 + chunk))
        _, _, _, strict, loose, _, _ = pair_tests(vertices, indices, org[sl], dirs[sl], tmin[sl], tmax[sl], scale)
        must = strict.any(axis=1)
        may = loose.any(axis=1)
        bad = [i for i in range(sl.stop - sl.start)
               if (must[i] and not occ[sl][i]) or (not may[i] and occ[sl][i])]
        assert not bad, f"rays {[sl.start + i for i in bad[:10]]}: any-hit answer differs from the reference"
