"""The package's API on the CPU: zero-copy inputs and outputs, scenes, BVH properties, per-ray
ranges, and the ray generators against their definition (../shared/scenes/README.md)."""
import gc
import math

import numpy as np
import pytest

import grove


@pytest.fixture(scope="module")
def scene():
    return grove.load_scene("terrain:5000:2")


@pytest.fixture(scope="module")
def bvh(scene):
    return grove.build(scene, device="cpu")


@pytest.fixture(scope="module")
def rays(scene):
    return grove.primary_rays(scene, 0, 40, 30)


def address(a):
    return a.__array_interface__["data"][0]


# --- zero copy ---

def test_packed_rays_are_read_in_place(bvh, rays):
    bvh.intersect_rays(rays)
    assert grove._grove._last_input_pointers()[0] == address(rays)
    ro = rays.copy()
    ro.flags.writeable = False  # read-only arrays are fine: grove only reads them
    bvh.occluded_rays(ro)
    assert grove._grove._last_input_pointers()[0] == address(ro)


def test_split_rays_are_read_in_place(bvh, rays):
    o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7])
    bvh.intersect(o, d)
    assert grove._grove._last_input_pointers() == (address(o), address(d))


def test_outputs_are_views_of_one_new_buffer(bvh, rays):
    t, prim, u, v = bvh.intersect_rays(rays)
    n = len(rays)
    assert [x.dtype for x in (t, prim, u, v)] == [np.float32, np.int32, np.float32, np.float32]
    assert all(x.shape == (n,) and x.flags.c_contiguous and x.flags.writeable for x in (t, prim, u, v))
    base = address(t)
    assert [address(x) - base for x in (prim, u, v)] == [4 * n, 8 * n, 12 * n]
    assert not np.shares_memory(t, rays)
    t[0] = 123.0  # the caller owns them


def test_outputs_outlive_the_bvh(scene, rays):
    b = grove.build(scene, device="cpu")
    t, prim, _, _ = b.intersect_rays(rays)
    expect = prim.copy()
    del b
    gc.collect()
    np.testing.assert_array_equal(prim, expect)


class DlpackOnly:
    """An array that offers nothing but the DLPack protocol."""

    def __init__(self, a):
        self._a = a

    def __dlpack__(self, **kwargs):
        return self._a.__dlpack__(**kwargs)

    def __dlpack_device__(self):
        return self._a.__dlpack_device__()


def test_any_dlpack_producer(bvh, rays):
    wrapped = DlpackOnly(rays)
    hits = bvh.intersect_rays(wrapped)
    assert grove._grove._last_input_pointers()[0] == address(rays)  # still no copy
    assert isinstance(hits.t, np.ndarray)  # host results of unknown frameworks: numpy
    np.testing.assert_array_equal(hits.prim, bvh.intersect_rays(rays).prim)


def test_torch_cpu_tensors(bvh, rays):
    torch = pytest.importorskip("torch")
    r = torch.from_numpy(rays)
    hits = bvh.intersect_rays(r)
    assert isinstance(hits.t, torch.Tensor) and hits.t.device.type == "cpu"
    assert grove._grove._last_input_pointers()[0] == r.data_ptr()
    np.testing.assert_array_equal(hits.prim.numpy(), bvh.intersect_rays(rays).prim)
    r.requires_grad_(False)
    o = torch.from_numpy(np.ascontiguousarray(rays[:, :3])).requires_grad_(True)
    d = torch.from_numpy(np.ascontiguousarray(rays[:, 4:7]))
    assert isinstance(bvh.occluded(o, d), torch.Tensor)


# --- scenes, meshes, BVHs ---

def test_scene_properties(scene):
    assert scene.name == "terrain:5000:2" and len(scene.views) == 4
    assert scene.mesh.triangle_count > 4000
    lo, hi = scene.bounds
    assert math.isclose(scene.diagonal, math.dist(lo, hi), rel_tol=1e-5)
    assert 0 < scene.near < scene.far and scene.ao_radius == pytest.approx(0.1 * scene.diagonal, rel=1e-5)
    v = scene.views[0]
    assert len(v.eye) == 3 and len(v.at) == 3 and v.fov_deg > 0
    assert (scene.width, scene.height) == (1024, 768)
    m = scene.mesh
    assert m.vertices.shape == (m.vertex_count, 3) and m.indices.shape == (m.triangle_count, 3)
    np.testing.assert_allclose(m.vertices.min(axis=0), lo)
    assert "terrain" in repr(scene) and "triangles" in repr(m)


def test_load_returns_the_mesh():
    m = grove.load("soup:100:4")
    assert isinstance(m, grove.Mesh) and m.triangle_count == 100
    np.testing.assert_array_equal(m.vertices, grove.load_scene("soup:100:4").mesh.vertices)


def test_mesh_round_trip():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(30, 3)).astype(np.float32)
    ix = rng.integers(0, 30, (20, 3)).astype(np.uint32)
    m = grove.Mesh(v, ix, name="mine")
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.indices, ix)
    assert m.name == "mine" and not np.shares_memory(m.vertices, v)  # a copy: later edits don't matter


@pytest.mark.parametrize("kwargs", [dict(), dict(builder="sah"), dict(builder="sbvh"), dict(builder="ploc"), dict(builder="hploc"),
                                    dict(variant="fused", morton_bits=63), dict(variant="shared", leaf_size=1)])
def test_bvh_properties(scene, kwargs):
    b = grove.build(scene.mesh, device="cpu", **kwargs)
    b.validate()
    s = b.stats
    assert set(s) >= {"sah_cost", "depth", "inner_nodes", "leaves", "stages_ms", "total_ms", "leaf_size_histogram"}
    assert s["sah_cost"] > 0 and s["depth"] == b.depth and s["total_ms"] > 0
    assert isinstance(s["stages_ms"], dict) and s["stages_ms"]
    assert b.device == "cpu" and b.triangle_count == scene.mesh.triangle_count
    assert b.reference_count >= b.triangle_count
    if kwargs.get("builder") != "sbvh":
        assert b.reference_count == b.triangle_count
    assert b.config["builder"] == kwargs.get("builder", "lbvh")
    assert b.config["morton_bits"] == kwargs.get("morton_bits", 30)
    assert b.mesh.triangle_count == scene.mesh.triangle_count
    assert "Bvh(" in repr(b)


def test_kernel_names():
    assert grove.kernel_names("cpu")[0] == "stack_bvh4"
    assert "stackless_hapala" in grove.kernel_names()
    if grove.built_with_cuda():
        assert grove.kernel_names("cuda")


# --- ranges ---

def test_per_ray_ranges(bvh, rays):
    o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7])
    full = bvh.intersect(o, d)
    hit = full.prim >= 0
    assert hit.mean() > 0.2
    # tmax just before each hit: that hit is gone; tmin just after it: the ray goes on.
    tmax = np.where(hit, full.t * np.float32(0.999), np.float32(np.inf)).astype(np.float32)
    before = bvh.intersect(o, d, 0.0, tmax)
    assert ((before.prim[hit] == -1) | (before.t[hit] < full.t[hit])).all()
    assert (before.prim[~hit] == -1).all()
    np.testing.assert_array_equal(before.t[before.prim < 0], tmax[before.prim < 0])
    tmin = np.where(hit, full.t * np.float32(1.001), 0).astype(np.float32)
    after = bvh.intersect(o, d, tmin)
    assert (after.t[after.prim >= 0] >= tmin[after.prim >= 0]).all()
    # Scalars, numpy scalars and 0-d arrays are the same as full arrays.
    a = bvh.occluded(o, d, np.float32(0.0), np.array(50.0, np.float32))
    b = bvh.occluded(o, d, np.zeros(len(o), np.float32), np.full(len(o), 50.0, np.float32))
    np.testing.assert_array_equal(a, b)


def test_occluded_agrees_with_closest_hit(bvh, rays):
    o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7])
    t, prim, _, _ = bvh.intersect(o, d)
    np.testing.assert_array_equal(bvh.occluded(o, d), prim >= 0)
    np.testing.assert_array_equal(bvh.occluded(o, d, tmax=30.0), (prim >= 0) & (t <= 30.0))


# --- ray generators ---

def camera_directions(view, width, height):
    eye, at, up = (np.array(x, np.float64) for x in (view.eye, view.at, view.up))
    z = -(at - eye) / np.linalg.norm(at - eye)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    tan = math.tan(math.radians(view.fov_deg) / 2)
    j, i = np.mgrid[0:height, 0:width]
    sx = (2 * (i + 0.5) / width - 1) * tan * width / height
    sy = (1 - 2 * (j + 0.5) / height) * tan
    d = sx[..., None] * x + sy[..., None] * y - z
    return (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)


@pytest.mark.parametrize("view", [0, 3])
def test_primary_rays_follow_the_camera(scene, view):
    r = grove.primary_rays(scene, view, 33, 17)
    assert r.shape == (33 * 17, 8) and r.dtype == np.float32 and r.flags.c_contiguous
    v = scene.views[view]
    np.testing.assert_array_equal(r[:, :3], np.broadcast_to(np.float32(v.eye), (len(r), 3)))
    assert (r[:, 3] == np.float32(scene.near)).all() and (r[:, 7] == np.float32(scene.far)).all()
    np.testing.assert_allclose(r[:, 4:7], camera_directions(v, 33, 17), atol=2e-6)
    assert grove.primary_rays(scene, view).shape == (1024 * 768, 8)


@pytest.mark.parametrize("kind", ["ao", "diffuse"])
def test_secondary_rays(scene, bvh, rays, kind):
    hits = bvh.intersect_rays(rays)
    samples = 16
    sec = grove.secondary_rays(scene, rays, hits, kind, samples, view=2)
    hit_pixels = np.flatnonzero(hits.prim >= 0)
    assert sec.shape == (len(hit_pixels) * samples, 8) and sec.dtype == np.float32
    # Origins: the hit points, offset along the facing normal by 1e-4 of the diagonal.
    p = rays[hit_pixels, :3].astype(np.float64) + rays[hit_pixels, 4:7] * hits.t[hit_pixels, None]
    o = sec[:, :3].reshape(len(hit_pixels), samples, 3)
    dist = np.linalg.norm(o - p[:, None, :], axis=2)
    np.testing.assert_allclose(dist, 1e-4 * scene.diagonal, rtol=0.05, atol=1e-3 * scene.diagonal)
    assert (sec[:, 3] == 0).all()
    assert (sec[:, 7] == (np.float32(scene.ao_radius) if kind == "ao" else np.inf)).all()
    # Directions: unit, cosine-weighted around the facing normal (E[cos] = 2/3).
    v, ix = scene.mesh.vertices.astype(np.float64), scene.mesh.indices
    tri = v[ix[hits.prim[hit_pixels]]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= -np.sign(np.einsum("ij,ij->i", n, rays[hit_pixels, 4:7]))[:, None]
    d = sec[:, 4:7].reshape(len(hit_pixels), samples, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=2), 1, atol=1e-4)
    cos = np.einsum("ksc,kc->ks", d, n)
    assert (cos > -1e-4).all()
    assert abs(cos.mean() - 2 / 3) < 0.02
    # Deterministic, and seeded by the view.
    np.testing.assert_array_equal(sec, grove.secondary_rays(scene, rays, hits, kind, samples, view=2))
    assert not np.array_equal(sec, grove.secondary_rays(scene, rays, hits, kind, samples, view=1))


def test_sort_rays(scene, bvh, rays):
    hits = bvh.intersect_rays(rays)
    sec = grove.secondary_rays(scene, rays, hits, "diffuse", 8)
    s, order = grove.sort_rays(sec, scene)
    assert s.shape == sec.shape and s.dtype == np.float32 and order.dtype == np.int32
    np.testing.assert_array_equal(np.sort(order), np.arange(len(sec)))  # a permutation
    np.testing.assert_array_equal(s, sec[order])
    # Neighbours alike: directions change less from one ray to the next.
    step = lambda r: np.linalg.norm(np.diff(r[:, 4:7], axis=0), axis=1).mean()  # noqa: E731
    assert step(s) < 0.5 * step(sec)
    # Hits of the sorted batch, put back with out[order] = result, equal the unsorted ones.
    hs = bvh.intersect_rays(s)
    t = np.empty_like(hs.t)
    t[order] = hs.t
    prim = np.empty_like(hs.prim)
    prim[order] = hs.prim
    direct = bvh.intersect_rays(sec)
    np.testing.assert_array_equal(prim, direct.prim)
    np.testing.assert_array_equal(t, direct.t)
    # The same order from (lo, hi) bounds, and an empty batch.
    _, order2 = grove.sort_rays(sec, scene.bounds)
    np.testing.assert_array_equal(order, order2)
    e, eo = grove.sort_rays(sec[:0], scene)
    assert e.shape == (0, 8) and eo.shape == (0,)
    with pytest.raises(ValueError, match="shape"):
        grove.sort_rays(sec[:, :7].copy(), scene)
    for bad in (5, ((0, 0), (1, 1)), "box"):
        with pytest.raises(TypeError, match="bounds must be"):
            grove.sort_rays(sec, bad)


def test_render_ao_image(scene, bvh, tmp_path):
    img = grove.render_ao(scene, bvh, 0, 64, 48, samples=8)
    assert img.shape == (48, 64) and img.dtype == np.uint8
    primary = grove.render(scene, bvh, 0, 64, 48, mode="primary")
    hit = bvh.intersect_rays(grove.primary_rays(scene, 0, 64, 48)).prim.reshape(48, 64) >= 0
    # Background (a vertical gradient of 40..80) where nothing was hit, in both modes.
    np.testing.assert_array_equal(img[~hit], primary[~hit])
    assert ((img[~hit] >= 40) & (img[~hit] <= 80)).all()
    assert img[hit].std() > 5
    grove.write_png(tmp_path / "ao.png", img)
    assert (tmp_path / "ao.png").read_bytes()[:4] == b"\x89PNG"


def test_large_batches(scene, bvh):
    """Batches larger than the CPU path's slices (65536 rays) give the same answers as small ones."""
    rays = grove.primary_rays(scene, 2, 320, 240)  # 76800 rays
    whole = bvh.intersect_rays(rays)
    k = 50000
    parts = [bvh.intersect_rays(rays[:k]), bvh.intersect_rays(rays[k:])]
    for i, name in enumerate(whole._fields):
        np.testing.assert_array_equal(whole[i], np.concatenate([p[i] for p in parts]), err_msg=name)
    occ = bvh.occluded_rays(rays)
    np.testing.assert_array_equal(occ, np.concatenate([bvh.occluded_rays(rays[:k]), bvh.occluded_rays(rays[k:])]))
    np.testing.assert_array_equal(occ, whole.prim >= 0)


def test_tile_order(scene, bvh):
    rays = grove.primary_rays(scene, 0, 64, 48)
    order = grove.tile_order(64, 48)
    assert order.dtype == np.int32 and order.shape == (64 * 48,)
    np.testing.assert_array_equal(np.sort(order), np.arange(64 * 48))
    # The first warp is the top-left 8 x 4 block of pixels.
    np.testing.assert_array_equal(order[:32], (np.arange(4)[:, None] * 64 + np.arange(8)).ravel())
    # Traced in tile order and put back: the row-order hits.
    hs = bvh.intersect_rays(rays[order])
    prim = np.empty_like(hs.prim)
    prim[order] = hs.prim
    np.testing.assert_array_equal(prim, bvh.intersect_rays(rays).prim)
    # Partial tiles at the edges, other tile sizes, bad sizes.
    np.testing.assert_array_equal(np.sort(grove.tile_order(10, 6, (4, 4))), np.arange(60))
    assert grove.tile_order(0, 3).shape == (0,)
    with pytest.raises(grove.GroveError, match="tile_order"):
        grove.tile_order(4, 4, (0, 4))


@pytest.mark.parametrize("builder", ["ploc", "hploc"])
def test_ploc_radius(scene, builder):
    # A wider window finds better neighbours: the tree's SAH cost drops.
    narrow = grove.build(scene.mesh, builder=builder, device="cpu", ploc_radius=1)
    wide = grove.build(scene.mesh, builder=builder, device="cpu", ploc_radius=16)
    narrow.validate()
    wide.validate()
    assert narrow.config["ploc_radius"] == 1 and wide.config["ploc_radius"] == 16
    assert wide.stats["sah_cost"] < narrow.stats["sah_cost"]


def test_sbvh_options(scene):
    # No spatial splits without budget: exactly one reference per triangle.
    b = grove.build(scene.mesh, builder="sbvh", device="cpu", sbvh_budget=0.0)
    b.validate()
    assert b.reference_count == b.triangle_count
    assert b.config["sbvh_budget"] == 0.0 and b.config["sbvh_alpha"] == pytest.approx(1e-5)
