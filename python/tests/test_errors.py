"""Bad input gives a clear Python exception, never a crash."""
import math

import numpy as np
import pytest

import grove


@pytest.fixture(scope="module")
def scene():
    return grove.load_scene("terrain:2000")


@pytest.fixture(scope="module")
def bvh(scene):
    return grove.build(scene, device="cpu")


@pytest.fixture(scope="module")
def rays(scene):
    return grove.primary_rays(scene, 0, 32, 24)


def split(rays):
    return np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7])


TRI_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TRI_I = np.array([[0, 1, 2]], np.int32)


# --- meshes ---

def test_mesh_accepts_int32_uint32_int64():
    for dt in (np.int32, np.uint32, np.int64):
        m = grove.Mesh(TRI_V, TRI_I.astype(dt))
        assert m.triangle_count == 1 and m.vertex_count == 3
        np.testing.assert_array_equal(m.indices, TRI_I)
        assert m.indices.dtype == np.uint32


@pytest.mark.parametrize("vertices,indices,exc,match", [
    (TRI_V.astype(np.float64), TRI_I, TypeError, "vertices must be float32, got float64"),
    (TRI_V, TRI_I.astype(np.float32), TypeError, "indices must be int32 or uint32"),
    (TRI_V, TRI_I.astype(np.int16), TypeError, "indices must be int32 or uint32"),
    (TRI_V[:, :2].copy(), TRI_I, ValueError, r"vertices must have shape \(V, 3\), got \(3, 2\)"),
    (TRI_V.ravel(), TRI_I, ValueError, r"vertices must have shape \(V, 3\), got \(9,\)"),
    (TRI_V, TRI_I.ravel(), ValueError, r"indices must have shape \(T, 3\)"),
    (np.asfortranarray(np.tile(TRI_V, (2, 1))), TRI_I, ValueError, "C-contiguous"),
    (TRI_V, np.array([[0, 1, 3]], np.int32), ValueError, "triangle 0 has vertex index 3, out of range for 3"),
    (TRI_V, np.array([[0, -1, 2]], np.int32), ValueError, "triangle 0 has vertex index -1"),
    (TRI_V, np.zeros((0, 3), np.int32), ValueError, "no triangles"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], TRI_I, TypeError, "vertices must be an array"),
])
def test_bad_meshes(vertices, indices, exc, match):
    with pytest.raises(exc, match=match):
        grove.Mesh(vertices, indices)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_vertices(value):
    v = TRI_V.copy()
    v[2, 1] = value
    with pytest.raises(ValueError, match="vertex 2 is not finite"):
        grove.Mesh(v, TRI_I)


def test_mesh_views_are_read_only():
    m = grove.Mesh(TRI_V, TRI_I)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5
    del m  # the views keep the mesh alive
    v = grove.Mesh(TRI_V, TRI_I).vertices
    np.testing.assert_array_equal(v, TRI_V)


def test_bad_scene_specs():
    with pytest.raises(grove.GroveError, match="no such file"):
        grove.load_scene("/no/such/file.ply")
    with pytest.raises(RuntimeError):  # GroveError is a RuntimeError
        grove.load("no-such-scene")


def test_bad_build_options(scene):
    with pytest.raises(ValueError, match="builder"):
        grove.build(scene, builder="bvh2")
    with pytest.raises(ValueError, match="variant"):
        grove.build(scene, variant="nope")
    with pytest.raises(ValueError, match="morton_bits must be 30 or 63"):
        grove.build(scene, morton_bits=31)
    with pytest.raises(ValueError, match="max_leaf_size"):
        grove.build(scene, leaf_size=16)
    with pytest.raises(ValueError, match="ploc_radius must be in 1..256"):
        grove.build(scene, builder="hploc", ploc_radius=0)
    with pytest.raises(ValueError, match="sbvh_alpha"):
        grove.build(scene, builder="sbvh", sbvh_alpha=float("nan"))
    with pytest.raises(ValueError, match="sbvh_budget"):
        grove.build(scene, builder="sbvh", sbvh_budget=-1)
    with pytest.raises(ValueError, match="unknown device"):
        grove.build(scene, device="tpu")
    with pytest.raises(TypeError, match="grove.Mesh"):
        grove.build(np.zeros((3, 3), np.float32))


@pytest.mark.skipif(grove.cuda_available(), reason="needs a machine without a CUDA device")
def test_cuda_build_without_a_device(scene):
    with pytest.raises(grove.GroveError, match="CUDA"):
        grove.build(scene, device="cuda")
    assert grove.build(scene, device="auto").device == "cpu"


# --- rays ---

def test_bad_packed_rays(bvh, rays):
    with pytest.raises(TypeError, match="rays must be float32, got float64"):
        bvh.intersect_rays(rays.astype(np.float64))
    with pytest.raises(ValueError, match=r"rays must have shape \(N, 8\)"):
        bvh.intersect_rays(np.ascontiguousarray(rays[:, :7]))
    with pytest.raises(ValueError, match=r"got \(768,\)"):
        bvh.intersect_rays(np.ascontiguousarray(rays[:, 0]))
    with pytest.raises(ValueError, match="C-contiguous"):
        bvh.intersect_rays(rays[::2])
    with pytest.raises(ValueError, match="C-contiguous"):
        bvh.occluded_rays(np.asfortranarray(rays))
    with pytest.raises(TypeError, match="rays must be an array"):
        bvh.intersect_rays(rays.tolist())
    with pytest.raises(TypeError, match="rays must be an array"):
        bvh.intersect_rays(None)


def test_bad_split_rays(bvh, rays):
    o, d = split(rays)
    with pytest.raises(TypeError, match="origins must be float32"):
        bvh.intersect(o.astype(np.float16), d)
    with pytest.raises(ValueError, match=r"directions must have shape \(N, 3\) like origins"):
        bvh.intersect(o, d[:-1])
    with pytest.raises(ValueError, match="origins must be C-contiguous"):
        bvh.intersect(rays[:, :3], d)
    with pytest.raises(ValueError, match=r"tmax must have shape \(N,\)"):
        bvh.intersect(o, d, tmax=np.ones(3, np.float32))
    with pytest.raises(TypeError, match="tmin must be float32"):
        bvh.occluded(o, d, tmin=np.zeros(len(o)))
    with pytest.raises(ValueError, match="tmin is NaN"):
        bvh.intersect(o, d, tmin=math.nan)
    with pytest.raises(TypeError, match="tmax must be a number"):
        bvh.intersect(o, d, tmax=None)
    with pytest.raises(TypeError, match="kernel must be a str"):
        bvh.intersect(o, d, kernel=3)
    with pytest.raises(ValueError, match="unknown CPU kernel 'warp'"):
        bvh.intersect(o, d, kernel="warp")


@pytest.mark.parametrize("where,value,match", [
    ((7, 0), np.nan, "ray 7 has a NaN or infinite origin"),
    ((3, 5), np.inf, "ray 3 has a NaN or infinite origin/direction"),
    ((9, 3), np.nan, "ray 9 has a NaN or infinite origin/direction or a NaN range"),
    ((2, 7), np.nan, "ray 2 has a NaN"),
])
def test_nan_rays(bvh, rays, where, value, match):
    bad = rays.copy()
    bad[where] = value
    with pytest.raises(ValueError, match=match):
        bvh.intersect_rays(bad)
    with pytest.raises(ValueError, match=match):
        bvh.occluded_rays(bad)
    with pytest.raises(ValueError, match=match):
        bvh.intersect(np.ascontiguousarray(bad[:, :3]), np.ascontiguousarray(bad[:, 4:7]),
                      np.ascontiguousarray(bad[:, 3]), np.ascontiguousarray(bad[:, 7]))


def test_zero_direction(bvh, rays):
    o, d = split(rays)
    d[4] = 0
    with pytest.raises(ValueError, match="ray 4 has a zero direction"):
        bvh.intersect(o, d)


def test_infinite_ranges_are_fine(bvh, rays):
    o, d = split(rays)
    t, prim, _, _ = bvh.intersect(o, d, -math.inf, math.inf)
    assert (prim >= 0).any()
    t, prim, _, _ = bvh.intersect(o, d, 5.0, 1.0)  # an empty range: all miss, t = tmax
    assert (prim == -1).all() and (t == 1.0).all()


def test_empty_batches(bvh):
    hits = bvh.intersect_rays(np.zeros((0, 8), np.float32))
    assert all(len(x) == 0 for x in hits)
    assert bvh.occluded(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)).shape == (0,)


# --- generators and rendering ---

def test_bad_generator_arguments(scene, bvh, rays):
    with pytest.raises(ValueError, match="view 9 out of range: scene 'terrain:2000' has 4 views"):
        grove.primary_rays(scene, 9)
    with pytest.raises(ValueError, match="image size must be positive"):
        grove.primary_rays(scene, 0, 0, 10)
    hits = bvh.intersect_rays(rays)
    with pytest.raises(ValueError, match="kind must be 'ao' or 'diffuse'"):
        grove.secondary_rays(scene, rays, hits, "primary")
    with pytest.raises(ValueError, match="unknown ray type"):
        grove.secondary_rays(scene, rays, hits, "specular")
    with pytest.raises(ValueError, match="samples"):
        grove.secondary_rays(scene, rays, hits, "ao", 0)
    with pytest.raises(ValueError, match=r"hits.t must have shape \(N,\)"):
        grove.secondary_rays(scene, rays, (hits.t[:5], hits.prim), "ao")
    bad = hits.prim.copy()
    bad[bad >= 0] = 1 << 20
    with pytest.raises(ValueError, match="is not a hit of this scene's 2000-triangle mesh"):
        grove.secondary_rays(scene, rays, (hits.t, bad), "ao")
    with pytest.raises(ValueError, match="unknown render mode"):
        grove.render(scene, bvh, mode="wireframe")
    with pytest.raises(ValueError, match="view -1 out of range"):
        grove.render_ao(scene, bvh, view=-1)
    with pytest.raises(TypeError, match="image must be uint8"):
        grove.write_png("/tmp/never.png", np.zeros((4, 4), np.float32))
    with pytest.raises(grove.GroveError):
        grove.write_png("/no/such/dir/x.png", np.zeros((4, 4), np.uint8))


def test_cuda_arrays_need_cuda_bvh(bvh):
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device for torch")
    rays = torch.zeros((4, 8), device="cuda")
    with pytest.raises(ValueError, match="the rays are on cuda:0 but the BVH is on the CPU"):
        bvh.intersect_rays(rays)
