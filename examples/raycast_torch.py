#!/usr/bin/env python3
"""Ray casting from PyTorch on the GPU, without copies: rays and hits stay CUDA tensors.

    python examples/raycast_torch.py [SCENE] [--view 0] [-o depth.png]

Generates a view's primary rays on the GPU, traces them on torch's current stream, turns the
hit distances into a depth image with torch, and writes it as a PNG.
"""
import argparse
import time

import torch

import grove


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="terrain:1000000")
    ap.add_argument("--view", type=int, default=0)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("-o", "--output", default="depth.png")
    args = ap.parse_args()
    if not (torch.cuda.is_available() and grove.cuda_available()):
        raise SystemExit("this example needs a CUDA GPU (and grove built with CUDA)")

    scene = grove.load_scene(args.scene)
    bvh = grove.build(scene, device="cuda")
    print(f"{scene!r}: built in {bvh.stats['total_ms']:.2f} ms on {bvh.device}")

    # (N, 8) float32 rays as a CUDA tensor, generated on the device.
    rays = grove.primary_rays(scene, args.view, args.width, args.height, device="cuda", framework="torch")
    hits = bvh.intersect_rays(rays)  # warm-up
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    hits = bvh.intersect_rays(rays, check=False)  # queued on torch's current stream
    torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    print(f"{len(rays)} rays in {dt * 1e3:.2f} ms ({len(rays) / dt / 1e6:.0f} Mrays/s), "
          f"hits are {type(hits.t).__name__} on {hits.t.device}")

    # Separate origins / directions work too, e.g. with per-ray tmax tensors.
    origins, directions = rays[:, :3].contiguous(), rays[:, 4:7].contiguous()
    tmax = torch.full((len(rays),), scene.far, device="cuda")
    shadowed = bvh.occluded(origins, directions, tmax=tmax)
    print(f"occluded: {shadowed.float().mean().item():.1%}")

    # Depth image: near is white, far and misses are black.
    hit = hits.prim >= 0
    t = torch.where(hit, hits.t, torch.nan)
    lo, hi = torch.nanquantile(t[hit], 0.01), torch.nanquantile(t[hit], 0.99)
    depth = ((hi - t) / (hi - lo)).clamp(0, 1).nan_to_num(0.0)
    image = (depth * 255).to(torch.uint8).reshape(args.height, args.width)
    grove.write_png(args.output, image.cpu().numpy())
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
