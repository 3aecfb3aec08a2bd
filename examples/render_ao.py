#!/usr/bin/env python3
"""Ambient occlusion of a scene's view, written as a PNG (no dependencies beyond numpy).

    python examples/render_ao.py [SCENE] [--view 0] [--width 1024 --height 768] [--spp 32]
                                 [--device auto] [-o ao.png]

SCENE is a mesh file, a standard scene name or a generator spec (default: the embedded
terrain). The image is grove.render_ao's, which is the CLI's (grove render --mode ao). With
--by-hand the same image is also composed from the Python API, step by step: primary rays,
closest hits, AO rays, any-hit queries, shading in numpy.
"""
import argparse
import time

import numpy as np

import grove


def ao_by_hand(scene, bvh, view, width, height, samples):
    rays = grove.primary_rays(scene, view, width, height)
    hits = bvh.intersect_rays(rays)
    ao_rays = grove.secondary_rays(scene, rays, hits, "ao", samples, view=view)
    open_ = ~bvh.occluded_rays(ao_rays)  # samples per hit pixel, in pixel order
    hit = hits.prim >= 0
    image = np.empty(width * height, np.float32)
    row = np.arange(width * height) // width
    image[~hit] = (40 + 40 * (row[~hit] / np.float32(height))).astype(np.uint8)  # the sky
    f = open_.reshape(-1, samples).sum(axis=1).astype(np.float32) / np.float32(samples)
    image[hit] = np.clip(255 * f ** np.float32(0.8), 0, 255)
    return image.astype(np.uint8).reshape(height, width)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="")
    ap.add_argument("--view", type=int, default=0)
    ap.add_argument("--width", type=int)
    ap.add_argument("--height", type=int)
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--builder", default="lbvh")
    ap.add_argument("--by-hand", action="store_true", help="also compose the image from the Python API")
    ap.add_argument("-o", "--output", default="ao.png")
    args = ap.parse_args()

    t0 = time.perf_counter()
    scene = grove.load_scene(args.scene)
    bvh = grove.build(scene, builder=args.builder, device=args.device)
    print(f"{scene!r} loaded and built ({bvh.device}) in {time.perf_counter() - t0:.2f} s")
    width, height = args.width or scene.width, args.height or scene.height

    t0 = time.perf_counter()
    image = grove.render_ao(scene, bvh, args.view, width, height, samples=args.spp)
    print(f"rendered {width}x{height}, {args.spp} spp in {time.perf_counter() - t0:.2f} s")
    grove.write_png(args.output, image)
    print(f"wrote {args.output}")

    if args.by_hand:
        t0 = time.perf_counter()
        mine = ao_by_hand(scene, bvh, args.view, width, height, args.spp)
        same = np.mean(np.abs(mine.astype(int) - image.astype(int)) <= 1)
        print(f"by hand in {time.perf_counter() - t0:.2f} s: {same:.2%} of the pixels within 1 of render_ao")


if __name__ == "__main__":
    main()
