"""grove's answers against the brute-force numpy reference (reference.py), on random meshes and
rays drawn by hypothesis, and on fixed seeded larger cases."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import grove
from conftest import aimed_rays, random_rays
from reference import check_any, check_closest

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not grove.cuda_available(), reason="no CUDA device"))]

CONFIGS = [
    dict(builder="lbvh"),
    dict(builder="lbvh", leaf_size=1),
    dict(builder="lbvh", leaf_size=15, morton_bits=63),
    dict(builder="lbvh", variant="fused"),
    dict(builder="lbvh", variant="shared"),
    dict(builder="sah", leaf_size=2),
    dict(builder="sbvh", leaf_size=2),
    dict(builder="ploc"),
    dict(builder="ploc", leaf_size=1),
    dict(builder="hploc"),
]


@st.composite
def meshes(draw):
    """Small meshes: float, integer-grid (exact ties, edge and vertex hits) or flat ones,
    with duplicated triangles now and then."""
    tris = draw(st.integers(1, 40))
    verts = draw(st.integers(3, 3 * tris + 3))
    kind = draw(st.sampled_from(["float", "grid", "flat"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "grid":
        v = rng.integers(-3, 4, (verts, 3)).astype(np.float32)
    else:
        v = rng.uniform(-2, 2, (verts, 3)).astype(np.float32)
        if kind == "flat":
            v[:, 1] = np.float32(0.5)
    ix = rng.integers(0, verts, (tris, 3))
    if draw(st.booleans()):
        ix = np.concatenate([ix, ix[: max(1, tris // 3)]])  # duplicates: equal-t ties
    dtype = draw(st.sampled_from([np.int32, np.uint32]))
    return v, ix.astype(dtype)


@st.composite
def ray_sets(draw, v, ix):
    n = draw(st.integers(1, 64))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    aimed = aimed_rays(rng, v, ix, n)
    rand = random_rays(rng, n)
    pick = rng.random(n) < 0.7
    org = np.where(pick[:, None], aimed[0], rand[0]).astype(np.float32)
    d = np.where(pick[:, None], aimed[1], rand[1]).astype(np.float32)
    if draw(st.booleans()):  # axis-aligned directions: zero components, infinite inverses
        d[:, rng.integers(0, 3)] = 0
        d[np.all(d == 0, axis=1)] = [1, 0, 0]
    ranges = draw(st.sampled_from(["default", "scalar", "arrays"]))
    if ranges == "default":
        tmin, tmax = 0.0, math.inf
    elif ranges == "scalar":
        tmin, tmax = float(rng.uniform(0, 0.5)), float(rng.uniform(0.5, 3))
    else:
        tmin = rng.uniform(0, 0.5, n).astype(np.float32)
        tmax = np.where(rng.random(n) < 0.3, np.float32(np.inf), rng.uniform(0.5, 3, n)).astype(np.float32)
    return org, d, tmin, tmax


def as_arrays(tmin, tmax, n):
    return (np.broadcast_to(np.float32(tmin), (n,)).astype(np.float32),
            np.broadcast_to(np.float32(tmax), (n,)).astype(np.float32))


@st.composite
def cases(draw):
    v, ix = draw(meshes())
    return v, ix, draw(ray_sets(v, ix)), draw(st.sampled_from(CONFIGS))


@pytest.mark.parametrize("device", DEVICES)
@given(case=cases())
def test_closest_hit_matches_reference(device, case):
    v, ix, (org, d, tmin, tmax), cfg = case
    bvh = grove.build(grove.Mesh(v, ix), device=device, **cfg)
    hits = bvh.intersect(org, d, tmin, tmax)
    lo, hi = as_arrays(tmin, tmax, len(org))
    check_closest(v, ix, org, d, lo, hi, hits)


@pytest.mark.parametrize("device", DEVICES)
@given(case=cases())
def test_any_hit_matches_reference(device, case):
    v, ix, (org, d, tmin, tmax), cfg = case
    bvh = grove.build(grove.Mesh(v, ix), device=device, **cfg)
    occ = bvh.occluded(org, d, tmin, tmax)
    lo, hi = as_arrays(tmin, tmax, len(org))
    check_any(v, ix, org, d, lo, hi, occ)


CPU_KERNELS = ["stack", "stackless_hapala", "stack_bvh4", "ylitie_cwbvh", "ylitie_cwbvh_nearest", "stackless_afra",
               "stackless_binder", "gunther_packet", "stackless_binder_packet", "stackless_binder_aila", "stackless_hachisuka",
               "brute_force"]


@given(case=cases(), kernel=st.sampled_from(CPU_KERNELS))
def test_cpu_kernels_match_reference(case, kernel):
    v, ix, (org, d, tmin, tmax), cfg = case
    bvh = grove.build(grove.Mesh(v, ix), device="cpu", **cfg)
    lo, hi = as_arrays(tmin, tmax, len(org))
    check_closest(v, ix, org, d, lo, hi, bvh.intersect(org, d, tmin, tmax, kernel=kernel))
    check_any(v, ix, org, d, lo, hi, bvh.occluded(org, d, tmin, tmax, kernel=kernel))


@given(case=cases())
def test_packed_and_split_rays_agree(case):
    v, ix, (org, d, tmin, tmax), cfg = case
    bvh = grove.build(grove.Mesh(v, ix), device="cpu", **cfg)
    lo, hi = as_arrays(tmin, tmax, len(org))
    rays = np.concatenate([org, lo[:, None], d, hi[:, None]], axis=1).astype(np.float32)
    a = bvh.intersect(org, d, tmin, tmax)
    b = bvh.intersect_rays(rays)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(bvh.occluded(org, d, tmin, tmax), bvh.occluded_rays(rays))


@given(mesh=meshes(), cfg=st.sampled_from(CONFIGS))
def test_random_trees_are_valid(mesh, cfg):
    bvh = grove.build(grove.Mesh(*mesh), device="cpu", **cfg)
    bvh.validate()
    st_ = bvh.stats
    assert st_["leaves"] >= 1 and st_["depth"] >= 1
    refs = sum(k * c for k, c in enumerate(st_["leaf_size_histogram"]))
    assert refs == bvh.reference_count
    if cfg["builder"] == "sbvh":  # spatial splits: a triangle may be in several leaves
        assert len(mesh[1]) <= refs <= (1 + bvh.config["sbvh_budget"]) * len(mesh[1])  # the cap
    else:
        assert refs == len(mesh[1])


def seeded_mesh(seed, tris):
    rng = np.random.default_rng(seed)
    # Small triangles around random centres: a soup with some depth complexity.
    centres = rng.uniform(-5, 5, (tris, 3))
    v = (centres[:, None, :] + rng.normal(scale=0.4, size=(tris, 3, 3))).reshape(-1, 3).astype(np.float32)
    ix = np.arange(3 * tris, dtype=np.int32).reshape(tris, 3)
    return v, ix


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cfg", [dict(builder="lbvh"), dict(builder="sah"), dict(builder="sbvh"),
                                 dict(builder="ploc"), dict(builder="hploc")],
                         ids=["lbvh", "sah", "sbvh", "ploc", "hploc"])
def test_seeded_soup(device, cfg):
    v, ix = seeded_mesh(12345, 3000)
    rng = np.random.default_rng(7)
    org, d = aimed_rays(rng, v, ix, 3000, spread=6.0)
    bvh = grove.build(grove.Mesh(v, ix), device=device, **cfg)
    n = len(org)
    tmin, tmax = np.zeros(n, np.float32), np.full(n, np.inf, np.float32)
    hits = bvh.intersect(org, d)
    assert (hits.prim >= 0).mean() > 0.9
    check_closest(v, ix, org, d, tmin, tmax, hits)
    tmax_short = rng.uniform(0.1, 8, n).astype(np.float32)
    check_any(v, ix, org, d, tmin, tmax_short, bvh.occluded(org, d, tmax=tmax_short))


@pytest.mark.parametrize("device", DEVICES)
def test_seeded_generated_scene(device):
    scene = grove.load_scene("soup:2000:3")
    v, ix = scene.mesh.vertices, scene.mesh.indices
    rays = grove.primary_rays(scene, 1, 48, 36)
    bvh = grove.build(scene, device=device)
    hits = bvh.intersect_rays(rays)
    assert (hits.prim >= 0).any()
    scale = 1e-3 * scene.diagonal
    check_closest(v, ix, rays[:, :3], rays[:, 4:7], rays[:, 3], rays[:, 7], hits, scale=scale)


def test_every_cpu_kernel_is_checked():
    # A CPU kernel added to the library must join CPU_KERNELS (and so the check above).
    assert set(grove.kernel_names("cpu")) <= set(CPU_KERNELS)
