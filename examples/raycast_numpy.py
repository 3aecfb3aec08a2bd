#!/usr/bin/env python3
"""Ray casting from numpy: a mesh made in numpy, rays as arrays, hits back as arrays.

    python examples/raycast_numpy.py [--device cpu|cuda|auto] [--size 512]

Builds a BVH over a wavy height field, shoots a grid of rays straight down, and prints the
hit fraction, the height range found and the throughput.
"""
import argparse
import time

import numpy as np

import grove


def height_field(n):
    """An (n x n) grid of vertices over [-1, 1]^2, two triangles per cell."""
    x, z = np.meshgrid(np.linspace(-1, 1, n, dtype=np.float32), np.linspace(-1, 1, n, dtype=np.float32))
    y = 0.1 * np.sin(6 * x) * np.cos(4 * z)
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(np.float32)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()  # the lower-left corner of each cell
    quads = np.stack([a, a + 1, a + n, a + 1, a + n + 1, a + n], axis=1).reshape(-1, 3)
    return vertices, quads.astype(np.int32)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--size", type=int, default=512, help="rays per side")
    args = ap.parse_args()

    vertices, indices = height_field(257)
    mesh = grove.Mesh(vertices, indices, name="height field")
    bvh = grove.build(mesh, builder="lbvh", device=args.device)
    print(f"{mesh!r}\n{bvh!r}\nbuild: {bvh.stats['total_ms']:.2f} ms, SAH cost {bvh.stats['sah_cost']:.2f}")

    # A grid of rays from above, straight down, 10% of them outside the mesh.
    s = np.linspace(-1.1, 1.1, args.size, dtype=np.float32)
    x, z = np.meshgrid(s, s)
    origins = np.stack([x, np.full_like(x, 2.0), z], axis=-1).reshape(-1, 3)
    directions = np.broadcast_to(np.float32([0, -1, 0]), origins.shape).copy()

    hits = bvh.intersect(origins, directions, tmax=10.0)  # warm-up
    t0 = time.perf_counter()
    hits = bvh.intersect(origins, directions, tmax=10.0)
    dt = time.perf_counter() - t0
    hit = hits.prim >= 0
    heights = 2.0 - hits.t[hit]
    print(f"{len(origins)} rays, {hit.mean():.1%} hit, heights {heights.min():.3f} .. {heights.max():.3f}, "
          f"{len(origins) / dt / 1e6:.1f} Mrays/s ({bvh.device})")

    # The same rays packed as grove::Ray records (ox, oy, oz, tmin, dx, dy, dz, tmax): read in place.
    rays = np.zeros((len(origins), 8), np.float32)
    rays[:, :3], rays[:, 4:7], rays[:, 7] = origins, directions, 10.0
    packed = bvh.intersect_rays(rays)
    assert np.array_equal(packed.prim, hits.prim)
    # Any-hit: is anything within 1.95 of the origins? (the peaks are)
    print(f"occluded within 1.95: {bvh.occluded(origins, directions, tmax=1.95).mean():.1%}")


if __name__ == "__main__":
    main()
