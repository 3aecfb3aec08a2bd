#!/usr/bin/env python3
"""grove's Python path against NVIDIA Warp's mesh ray queries on the GPU.

    python bench/python_vs_warp.py [SCENES...] [--device cuda|cpu] [--width 1024 --height 768]
                                   [--spp 8] [--repeat 20] [--json out.json]

Both get the same mesh and the same rays in one run, as torch CUDA tensors on the GPU (Warp
takes them through wp.from_torch, zero-copy) or numpy arrays on the CPU (wp.from_numpy, Warp's
CPU backend): a view's primary rays (closest hit) and ambient-occlusion
rays from their hits (tmax = ao_radius; any hit where the Warp version has
mesh_query_ray_anyhit, else its closest-hit query, which says so in the table). Times are wall
clock around one call with the device synchronised before and after, the median of --repeat
after two warm-ups: what a Python user waits for. The build times are Warp's wp.Mesh(...)
constructor and grove.build(device="cuda"), each synchronised. The answers are compared too.

Needs warp-lang and grove importable, and on the GPU torch with CUDA and grove built with
CUDA. Not a test.
"""
import argparse
import json
import statistics
import time

import numpy as np
import warp as wp

try:
    import torch
except ImportError:  # the CPU comparison needs no torch
    torch = None

import grove
from provenance import header


def sync():
    if torch is not None and torch.cuda.is_available():
        torch.cuda.synchronize()
    wp.synchronize()


def timed(fn, repeat, warmup=2):
    for _ in range(warmup):
        fn()
    sync()
    walls = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        sync()
        walls.append(time.perf_counter() - t0)
    return out, statistics.median(walls)


def host(x):
    return x.cpu().numpy() if hasattr(x, "cpu") else np.asarray(x)


@wp.kernel
def warp_closest(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3),
                 tmax: wp.array(dtype=float), t_out: wp.array(dtype=float), prim_out: wp.array(dtype=int)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, o[i], d[i], tmax[i])
    if q.result:
        t_out[i] = q.t
        prim_out[i] = q.face
    else:
        t_out[i] = tmax[i]
        prim_out[i] = -1


HAVE_ANYHIT = hasattr(wp, "mesh_query_ray_anyhit")
if HAVE_ANYHIT:
    @wp.kernel
    def warp_occluded(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3),
                      tmax: wp.array(dtype=float), out: wp.array(dtype=int)):
        i = wp.tid()
        out[i] = wp.where(wp.mesh_query_ray_anyhit(mesh, o[i], d[i], tmax[i]), 1, 0)
else:
    @wp.kernel
    def warp_occluded(mesh: wp.uint64, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3),
                      tmax: wp.array(dtype=float), out: wp.array(dtype=int)):
        i = wp.tid()
        q = wp.mesh_query_ray(mesh, o[i], d[i], tmax[i])
        if q.result:
            out[i] = 1
        else:
            out[i] = 0


def bench_scene(spec, args):
    scene = grove.load_scene(spec)
    mesh = scene.mesh
    v = np.ascontiguousarray(np.asarray(mesh.vertices), dtype=np.float32)
    ix = np.ascontiguousarray(np.asarray(mesh.indices).astype(np.int32)).reshape(-1)
    rows = []

    def row(engine, what, n, wall):
        rows.append(dict(scene=scene.name, engine=engine, rays=what, n=n, ms=wall * 1e3, mrays=n / wall / 1e6))

    cuda = args.device == "cuda"
    sync()
    t0 = time.perf_counter()
    bvh = grove.build(mesh, device=args.device)
    sync()
    grove_build = time.perf_counter() - t0

    if cuda:
        primary = grove.primary_rays(scene, args.view, args.width, args.height, device="cuda", framework="torch")
        contiguous = lambda x: x.contiguous()  # noqa: E731
        to_warp = wp.from_torch
    else:
        primary = grove.primary_rays(scene, args.view, args.width, args.height)
        contiguous = np.ascontiguousarray
        to_warp = lambda x, dtype=wp.float32: wp.from_numpy(x, dtype=dtype, device="cpu")  # noqa: E731
    hits = bvh.intersect_rays(primary)
    ao = grove.secondary_rays(scene, primary, hits, "ao", args.spp, args.view)
    o_p, d_p = contiguous(primary[:, :3]), contiguous(primary[:, 4:7])
    tmax_p = contiguous(primary[:, 7])
    o_a, d_a = contiguous(ao[:, :3]), contiguous(ao[:, 4:7])
    tmax_a = contiguous(ao[:, 7])
    tmin_p = float(primary[0, 3])
    n_p, n_a = len(primary), len(ao)

    res, wall = timed(lambda: bvh.intersect_rays(primary, check=False), args.repeat)
    row("grove packed", "primary", n_p, wall)
    _, wall = timed(lambda: bvh.intersect(o_p, d_p, tmin_p, tmax_p, check=False), args.repeat)
    row("grove split", "primary", n_p, wall)
    occ, wall = timed(lambda: bvh.occluded_rays(ao, check=False), args.repeat)
    row("grove packed", "ao", n_a, wall)
    _, wall = timed(lambda: bvh.occluded(o_a, d_a, 0.0, tmax_a, check=False), args.repeat)
    row("grove split", "ao", n_a, wall)

    if not cuda:  # Warp's CPU backend runs a launch on one thread: grove on one thread too
        grove.set_num_threads(1)
        _, wall = timed(lambda: bvh.intersect_rays(primary, check=False), args.repeat)
        row("grove packed (1 thread)", "primary", n_p, wall)
        _, wall = timed(lambda: bvh.occluded_rays(ao, check=False), args.repeat)
        row("grove packed (1 thread)", "ao", n_a, wall)
        grove.set_num_threads(0)

    dev = "cuda:0" if cuda else "cpu"
    points = wp.array(v, dtype=wp.vec3, device=dev)
    windices = wp.array(ix, dtype=int, device=dev)
    sync()
    t0 = time.perf_counter()
    wmesh = wp.Mesh(points=points, indices=windices)
    sync()
    warp_build = time.perf_counter() - t0
    wo_p, wd_p = (to_warp(x, dtype=wp.vec3) for x in (o_p, d_p))
    wt_p = to_warp(tmax_p)
    wo_a, wd_a = (to_warp(x, dtype=wp.vec3) for x in (o_a, d_a))
    wt_a = to_warp(tmax_a)
    t_out = wp.empty(n_p, dtype=float, device=dev)
    prim_out = wp.empty(n_p, dtype=int, device=dev)
    occ_out = wp.empty(n_a, dtype=int, device=dev)

    def w_primary():
        wp.launch(warp_closest, dim=n_p, inputs=[wmesh.id, wo_p, wd_p, wt_p, t_out, prim_out], device=dev)

    def w_ao():
        wp.launch(warp_occluded, dim=n_a, inputs=[wmesh.id, wo_a, wd_a, wt_a, occ_out], device=dev)

    _, wall = timed(w_primary, args.repeat)
    row("warp mesh_query_ray", "primary", n_p, wall)
    _, wall = timed(w_ao, args.repeat)
    row("warp " + ("mesh_query_ray_anyhit" if HAVE_ANYHIT else "mesh_query_ray (closest)"), "ao", n_a, wall)

    g_prim = host(res.prim)
    g_t = host(res.t)
    w_prim = prim_out.numpy()
    w_t = t_out.numpy()
    both = (g_prim >= 0) & (w_prim >= 0)
    info = dict(scene=scene.name, triangles=int(mesh.triangle_count), primary=n_p, ao=n_a,
                grove_build_ms=grove_build * 1e3, grove_build_stages_ms=bvh.stats["stages_ms"],
                warp_build_ms=warp_build * 1e3, warp_version=wp.config.version, warp_anyhit=HAVE_ANYHIT,
                agree_hit_miss=float(np.mean((g_prim >= 0) == (w_prim >= 0))),
                agree_prim=float(np.mean(g_prim[both] == w_prim[both])) if both.any() else 1.0,
                max_rel_t_diff=float(np.max(np.abs(g_t[both] - w_t[both]) / np.maximum(np.abs(g_t[both]), 1e-30)))
                if both.any() else 0.0,
                agree_occluded=float(np.mean(host(occ) == (occ_out.numpy() != 0))))
    return info, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["conference"], help="scenes (default: conference)")
    ap.add_argument("--device", default="cuda", choices=["cuda", "cpu"])
    ap.add_argument("--view", type=int, default=0)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--spp", type=int, default=8, help="AO rays per primary hit")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args()
    wp.init()
    out = header("bench/python_vs_warp.py", torch.cuda.get_device_name() if args.device == "cuda" else "cpu",
                 dict(repeat=args.repeat, warmup=2, timing="wall clock per call, device synchronised before and after"))
    out.update(torch=getattr(torch, "__version__", None), warp=wp.config.version,
               grove=getattr(grove, "__version__", "?"), scenes=[])
    print(f"{'scene':<16} {'engine':<36} {'rays':<8} {'n':>10} {'ms':>9} {'Mrays/s':>9}")
    cuda = args.device == "cuda"
    for spec in args.scenes:
        info, rows = bench_scene(spec, args)
        for r in rows:
            print(f"{r['scene']:<16} {r['engine']:<36} {r['rays']:<8} {r['n']:>10} {r['ms']:>9.3f} {r['mrays']:>9.1f}")
        for what in ("primary", "ao"):
            g = max(r["mrays"] for r in rows if r["rays"] == what and r["engine"].startswith("grove")
                    and (cuda or "1 thread" in r["engine"]))
            w = max(r["mrays"] for r in rows if r["rays"] == what and r["engine"].startswith("warp"))
            info[f"ratio_{what}"] = g / w
            print(f"{info['scene']:<16} grove / warp, {what}{'' if cuda else ' (one thread each)'}: {g / w:.2f}x")
        print(f"{info['scene']:<16} build ms: grove {info['grove_build_ms']:.2f}, warp {info['warp_build_ms']:.2f};"
              f" agreement hit/miss {info['agree_hit_miss']:.5f}, prim {info['agree_prim']:.5f},"
              f" occluded {info['agree_occluded']:.5f}")
        out["scenes"].append(dict(info, rows=rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
