#!/usr/bin/env python3
"""grove's Python path against embreex (Intel Embree's Python binding) on the CPU.

    python bench/python_vs_embree.py [SCENES...] [--width 1024 --height 768] [--spp 4]
                                     [--repeat 5] [--threads 0] [--json out.json]

Both trace the same mesh and the same rays in one run: a view's primary rays (closest hit) and
ambient-occlusion rays from their hits (any hit, tmax = ao_radius). For each the table gives
the median wall time over --repeat runs after a warm-up, Mrays/s, and the CPU time per wall
second (the threads actually used). grove is timed through its Python API as a user calls it
(numpy in, numpy out, packed (N, 8) rays and split origin/direction arrays), on all cores and
on one. embreex's scene.run takes origin and direction arrays; output=1 also returns t, u, v
and the normal, which is what grove returns. The answers are compared too.

grove must be importable: pip install ., or PYTHONPATH=<build>/python:python with a CMake build
made with -DGROVE_PYTHON_MODULE=ON (make test's build/ is one). embreex is installed with pip
(pip install embreex); without it only grove is timed. Not a test: nothing here asserts.
"""
import argparse
import json
import os
import statistics
import time

import numpy as np

import grove
from provenance import header

try:
    from embreex import rtcore_scene as embree_scene
    from embreex.mesh_construction import TriangleMesh
    try:
        from importlib.metadata import version
        EMBREEX_VERSION = version("embreex")
    except Exception:  # pragma: no cover
        EMBREEX_VERSION = None
except ImportError as e:  # pragma: no cover - depends on the machine
    embree_scene = None
    EMBREE_ERROR = str(e)
    EMBREEX_VERSION = None


def timed(fn, repeat):
    fn()  # warm-up
    walls, cpus = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    wall = statistics.median(walls)
    return out, wall, statistics.median(cpus) / wall


def bench_scene(spec, args):
    scene = grove.load_scene(spec)
    mesh = scene.mesh
    v, ix = np.asarray(mesh.vertices), np.asarray(mesh.indices).astype(np.int32)
    rows = []

    def row(engine, what, n, wall, cpu):
        rows.append(dict(scene=scene.name, engine=engine, rays=what, n=n, ms=wall * 1e3,
                         mrays=n / wall / 1e6, cpu_per_wall=cpu))

    # Builds.
    t0 = time.perf_counter()
    bvh = grove.build(mesh, builder=args.builder, device="cpu")
    grove_build = time.perf_counter() - t0
    primary = grove.primary_rays(scene, 0, args.width, args.height)
    hits = bvh.intersect_rays(primary)
    ao = grove.secondary_rays(scene, primary, hits, "ao", args.spp)
    o_p, d_p = np.ascontiguousarray(primary[:, :3]), np.ascontiguousarray(primary[:, 4:7])
    o_a, d_a = np.ascontiguousarray(ao[:, :3]), np.ascontiguousarray(ao[:, 4:7])
    tmax_p = np.ascontiguousarray(primary[:, 7])
    tmax_a = np.ascontiguousarray(ao[:, 7])
    tmin_p, tmin_a = float(primary[0, 3]), 0.0
    info = dict(scene=scene.name, triangles=mesh.triangle_count, primary=len(primary), ao=len(ao), builder=args.builder,
                grove_build_ms=grove_build * 1e3, grove_build_stages_ms=bvh.stats["stages_ms"])

    for threads in ([args.threads] if args.threads else [0, 1]):
        grove.set_num_threads(threads)
        label = f"grove ({grove.num_threads()} thr)"
        res, wall, cpu = timed(lambda: bvh.intersect_rays(primary), args.repeat)
        row(label + " packed", "primary", len(primary), wall, cpu)
        res_split, wall, cpu = timed(lambda: bvh.intersect(o_p, d_p, tmin_p, tmax_p), args.repeat)
        row(label + " split", "primary", len(primary), wall, cpu)
        occ, wall, cpu = timed(lambda: bvh.occluded_rays(ao), args.repeat)
        row(label + " packed", "ao", len(ao), wall, cpu)
        occ_split, wall, cpu = timed(lambda: bvh.occluded(o_a, d_a, tmin_a, tmax_a), args.repeat)
        row(label + " split", "ao", len(ao), wall, cpu)
    grove.set_num_threads(0)

    if embree_scene is not None:
        t0 = time.perf_counter()
        es = embree_scene.EmbreeScene()
        TriangleMesh(scene=es, vertices=v, indices=ix)
        es.run(o_p[:1], d_p[:1])  # Embree builds on the first query
        info["embree_build_ms"] = (time.perf_counter() - t0) * 1e3
        # embreex starts every ray at tnear = 0: primary rays start at the eye anyway, and
        # nothing lies between the eye and near.
        e_full, wall, cpu = timed(lambda: es.run(o_p, d_p, dists=tmax_p.copy(), output=1), args.repeat)
        row("embreex output=1", "primary", len(primary), wall, cpu)
        e_prim, wall, cpu = timed(lambda: es.run(o_p, d_p, dists=tmax_p.copy()), args.repeat)
        row("embreex output=0", "primary", len(primary), wall, cpu)
        e_occ, wall, cpu = timed(lambda: es.run(o_a, d_a, dists=tmax_a.copy(), query="OCCLUDED"), args.repeat)
        row("embreex", "ao", len(ao), wall, cpu)
        # Agreement (ties and edge hits may differ).
        g_hit, e_hit = res.prim >= 0, e_full["primID"] >= 0
        both = g_hit & e_hit
        info["agree_hit_miss"] = float(np.mean(g_hit == e_hit))
        info["agree_prim"] = float(np.mean(res.prim[both] == e_full["primID"][both])) if both.any() else 1.0
        info["max_rel_t_diff"] = float(np.max(np.abs(res.t[both] - e_full["tfar"][both]) /
                                              np.maximum(np.abs(res.t[both]), 1e-30))) if both.any() else 0.0
        info["agree_occluded"] = float(np.mean(occ == (e_occ >= 0)))
    return info, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help="scenes (default: the embedded terrain, and bunny when present)")
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--spp", type=int, default=4, help="AO rays per primary hit")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--builder", default="lbvh", choices=["lbvh", "sah"], help="grove's tree (default lbvh)")
    ap.add_argument("--threads", type=int, default=0, help="grove's thread count (0: all, then 1)")
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args()

    scenes = args.scenes or [grove._grove.default_scene_spec()] + (
        ["bunny"] if "bunny" in grove.standard_scene_names() else [])
    print(f"grove {grove.__version__}, {os.cpu_count()} CPUs, CUDA available: {grove.cuda_available()}")
    if embree_scene is None:
        print(f"embreex not available ({EMBREE_ERROR}): pip install embreex; timing grove only")
    results = []
    for spec in scenes:
        info, rows = bench_scene(spec, args)
        results.append(dict(info=info, rows=rows))
        print(f"\n{info['scene']}: {info['triangles']} triangles, {info['primary']} primary rays, "
              f"{info['ao']} AO rays ({args.spp} per hit)")
        print(f"  build: grove {info['builder']} {info['grove_build_ms']:.1f} ms"
              + (f", Embree {info['embree_build_ms']:.1f} ms" if "embree_build_ms" in info else ""))
        print(f"  {'engine':<28} {'rays':<8} {'ms':>9} {'Mrays/s':>9} {'cpu/wall':>9}")
        for r in rows:
            print(f"  {r['engine']:<28} {r['rays']:<8} {r['ms']:9.1f} {r['mrays']:9.2f} {r['cpu_per_wall']:9.2f}")
        emb = {r["rays"]: r for r in rows if r["engine"].startswith("embreex") and "output=0" not in r["engine"]}
        for r in rows:
            if r["engine"].startswith("grove") and r["rays"] in emb:
                print(f"  ratio {r['engine']} / embreex, {r['rays']}: {r['mrays'] / emb[r['rays']]['mrays']:.2f}x")
        if "agree_hit_miss" in info:
            print(f"  agreement: hit/miss {info['agree_hit_miss']:.4%}, prim {info['agree_prim']:.4%}, "
                  f"max rel t diff {info['max_rel_t_diff']:.2e}, occluded {info['agree_occluded']:.4%}")
    if args.json:
        with open(args.json, "w") as f:
            doc = header("bench/python_vs_embree.py", "cpu",
                         dict(repeat=args.repeat, warmup=1, timing="wall clock per call (median)"))
            doc.update(grove=grove.__version__, embreex=EMBREEX_VERSION,
                       scenes=[dict(r["info"], rows=r["rows"]) for r in results])
            json.dump(doc, f, indent=1)
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
