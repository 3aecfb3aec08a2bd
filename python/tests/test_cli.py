"""The package and the grove CLI (GROVE_CLI) give the same answers on the same scene and rays:
grove trace reads RAYS.bin and writes HITS.bin, written and read here with plain numpy."""
import os
import re
import subprocess

import numpy as np
import pytest

import grove
from pngread import read_png

HIT_DTYPE = np.dtype([("t", "<f4"), ("prim", "<i4"), ("u", "<f4"), ("v", "<f4")])

CPU_AND_CUDA = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not grove.cuda_available(), reason="no CUDA device"))]


def run(cli, *args):
    r = subprocess.run([cli, *map(str, args)], capture_output=True, text=True, timeout=900, cwd=os.getcwd())
    assert r.returncode == 0, f"grove {' '.join(map(str, args))} failed ({r.returncode}):\n{r.stderr}"
    return r


def cli_trace(cli, tmp_path, spec, rays, *opts):
    rays_path, hits_path = tmp_path / "RAYS.bin", tmp_path / "HITS.bin"
    np.ascontiguousarray(rays, dtype="<f4").tofile(rays_path)
    run(cli, "trace", spec, "--rays", rays_path, "--hits", hits_path, *opts)
    raw = np.fromfile(hits_path, dtype=HIT_DTYPE)
    assert len(raw) == len(rays)
    return raw


def test_ray_and_hit_files_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    rays = rng.normal(size=(50, 8)).astype(np.float32)
    grove.write_rays(tmp_path / "r.bin", rays)
    assert (tmp_path / "r.bin").stat().st_size == 50 * 32
    np.testing.assert_array_equal(grove.read_rays(tmp_path / "r.bin"), rays)
    hits = grove.Hits(rays[:, 0], np.arange(50, dtype=np.int32) - 1, rays[:, 1], rays[:, 2])
    grove.write_hits(tmp_path / "h.bin", hits)
    raw = np.fromfile(tmp_path / "h.bin", dtype=HIT_DTYPE)
    np.testing.assert_array_equal(raw["prim"], hits.prim)
    for a, b in zip(grove.read_hits(tmp_path / "h.bin"), hits):
        np.testing.assert_array_equal(a, b)


def scene_rays(scene, width=64, height=48, samples=4):
    """Primary rays of view 0, AO and diffuse rays from their hits, and some random rays."""
    bvh = grove.build(scene, device="cpu")
    primary = grove.primary_rays(scene, 0, width, height)
    hits = bvh.intersect_rays(primary)
    ao = grove.secondary_rays(scene, primary, hits, "ao", samples)
    diffuse = grove.secondary_rays(scene, primary, hits, "diffuse", samples, view=0)
    rng = np.random.default_rng(3)
    lo, hi = (np.array(b, np.float32) for b in scene.bounds)
    org = rng.uniform(lo, hi, (500, 3)).astype(np.float32)
    d = rng.normal(size=(500, 3)).astype(np.float32)
    rand = np.concatenate([org, np.zeros((500, 1), np.float32), d, np.full((500, 1), np.inf, np.float32)], axis=1)
    return np.concatenate([primary, ao, diffuse, rand]).astype(np.float32)


def assert_same(raw, hits):
    np.testing.assert_array_equal(hits.prim, raw["prim"])
    np.testing.assert_array_equal(hits.t, raw["t"])
    np.testing.assert_array_equal(hits.u, raw["u"])
    np.testing.assert_array_equal(hits.v, raw["v"])


OPTIONS = [
    ([], {}),
    (["--builder", "sah"], dict(builder="sah")),
    (["--variant", "fused", "--bits", "63", "--leaf-size", "2"], dict(variant="fused", morton_bits=63, leaf_size=2)),
    (["--kernel", "stackless_hapala"], dict(kernel="stackless_hapala")),
]


@pytest.mark.parametrize("device", CPU_AND_CUDA)
@pytest.mark.parametrize("cli_opts,opts", OPTIONS, ids=["default", "sah", "fused63", "stackless"])
def test_trace_matches_cli_on_generated_scene(cli, tmp_path, device, cli_opts, opts):
    spec = "terrain:20000:3"
    scene = grove.load_scene(spec)
    rays = scene_rays(scene)
    opts = dict(opts)
    kernel = opts.pop("kernel", None)
    if device == "cuda" and kernel:
        kernel = "core_stackless"
        cli_opts = ["--kernel", kernel]
    bvh = grove.build(scene, device=device, **opts)
    raw = cli_trace(cli, tmp_path, spec, rays, "--device", device, *cli_opts)
    assert_same(raw, bvh.intersect_rays(rays, kernel=kernel))
    # The split-array path gives the same records.
    hits = bvh.intersect(np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7]),
                         np.ascontiguousarray(rays[:, 3]), np.ascontiguousarray(rays[:, 7]), kernel=kernel)
    assert_same(raw, hits)
    raw_any = cli_trace(cli, tmp_path, spec, rays, "--device", device, "--any-hit", *cli_opts)
    np.testing.assert_array_equal(bvh.occluded_rays(rays, kernel=kernel), raw_any["prim"] >= 0)


def write_ply(path, v, ix):
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(ix)}\n"
              f"property list uchar int vertex_indices\nend_header\n").encode()
    faces = np.zeros(len(ix), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"] = 3
    faces["i"] = ix
    with open(path, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(v, "<f4").tobytes())
        f.write(faces.tobytes())


def test_mesh_from_arrays_matches_cli_on_the_same_file(cli, tmp_path):
    rng = np.random.default_rng(11)
    centres = rng.uniform(-4, 4, (3000, 3))
    v = (centres[:, None, :] + rng.normal(scale=0.3, size=(3000, 3, 3))).reshape(-1, 3).astype(np.float32)
    ix = rng.permutation(len(v)).reshape(-1, 3).astype(np.int32)
    path = tmp_path / "soup.ply"
    write_ply(path, v, ix)
    loaded = grove.load(str(path))
    np.testing.assert_array_equal(loaded.vertices, v)
    np.testing.assert_array_equal(loaded.indices, ix)
    org = rng.uniform(-6, 6, (2000, 3)).astype(np.float32)
    d = (rng.uniform(-3, 3, (2000, 3)) - org).astype(np.float32)
    rays = np.concatenate([org, np.zeros((2000, 1), np.float32), d, np.full((2000, 1), 5.0, np.float32)], axis=1)
    raw = cli_trace(cli, tmp_path, path, rays, "--device", "cpu")
    bvh = grove.build(grove.Mesh(v, ix), device="cpu")
    assert (raw["prim"] >= 0).mean() > 0.2
    assert_same(raw, bvh.intersect(org, d, tmax=5.0))


def test_trace_matches_cli_on_standard_scene(cli, tmp_path, standard_scenes):
    name = "bunny" if "bunny" in standard_scenes else sorted(standard_scenes)[0]
    scene = grove.load_scene(name)
    rays = scene_rays(scene, 48, 36, 2)
    bvh = grove.build(scene, device="cpu")
    assert_same(cli_trace(cli, tmp_path, name, rays, "--device", "cpu"), bvh.intersect_rays(rays))
    raw_any = cli_trace(cli, tmp_path, name, rays, "--device", "cpu", "--any-hit")
    np.testing.assert_array_equal(bvh.occluded_rays(rays), raw_any["prim"] >= 0)


@pytest.mark.parametrize("device", CPU_AND_CUDA)
@pytest.mark.parametrize("mode", ["ao", "primary"])
def test_render_matches_cli(cli, tmp_path, device, mode):
    spec = "terrain:20000:5"
    scene = grove.load_scene(spec)
    out = tmp_path / "cli.png"
    run(cli, "render", spec, "--view", 1, "--mode", mode, "--width", 96, "--height", 72, "--spp", 8,
        "--device", device, "-o", out)
    img = grove.render(scene, grove.build(scene, device=device), 1, 96, 72, mode=mode, samples=8)
    assert img.shape == (72, 96) and img.dtype == np.uint8
    np.testing.assert_array_equal(img, read_png(out))
    grove.write_png(tmp_path / "py.png", img)
    np.testing.assert_array_equal(read_png(tmp_path / "py.png"), img)


@pytest.mark.parametrize("cli_opts,opts", [
    (["--builder", "hploc", "--ploc-radius", "1"], dict(builder="hploc", ploc_radius=1)),
    (["--builder", "ploc", "--ploc-radius", "40"], dict(builder="ploc", ploc_radius=40)),
    (["--builder", "sbvh", "--sah-bins", "8", "--sbvh-budget", "0.25", "--sbvh-alpha", "0"],
     dict(builder="sbvh", sah_bins=8, sbvh_budget=0.25, sbvh_alpha=0.0)),
], ids=["hploc-r1", "ploc-r40", "sbvh-opts"])
def test_build_options_match_python(cli, cli_opts, opts):
    # The CLI's build options reach the builder as Python's do: the same tree, so the same cost.
    spec = "terrain:5000:2"
    out = subprocess.run([cli, "build", spec, "--device", "cpu", *cli_opts], capture_output=True, text=True,
                         check=True).stdout
    cost = float(re.search(r"^sah_cost\s+([0-9.]+)", out, re.M).group(1))
    b = grove.build(grove.load_scene(spec), device="cpu", **opts)
    assert cost == pytest.approx(b.stats["sah_cost"], abs=1e-3)
    default = grove.build(grove.load_scene(spec), device="cpu", builder=opts["builder"])
    assert b.stats["sah_cost"] != default.stats["sah_cost"]  # the options changed the tree
