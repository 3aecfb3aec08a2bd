"""CUDA: torch and cupy arrays in and out without copies, on the caller's stream; numpy on a
CUDA BVH; device-side ray generation. Skips without a GPU, torch or cupy."""
import numpy as np
import pytest

import grove

pytestmark = pytest.mark.skipif(not grove.cuda_available(), reason="no CUDA device (or grove built without CUDA)")


class Torch:
    name = "torch"

    def __init__(self):
        self.torch = pytest.importorskip("torch")
        if not self.torch.cuda.is_available():
            pytest.skip("torch has no CUDA device")

    def to_device(self, a):
        return self.torch.from_numpy(np.ascontiguousarray(a)).cuda()

    def to_host(self, x):
        return x.cpu().numpy()

    def ptr(self, x):
        return x.data_ptr()

    def is_device_array(self, x):
        return isinstance(x, self.torch.Tensor) and x.is_cuda

    def new_stream(self):
        return self.torch.cuda.Stream()

    def synchronize(self):
        self.torch.cuda.synchronize()

    def stream_context(self, s):
        return self.torch.cuda.stream(s)


class Cupy:
    name = "cupy"

    def __init__(self):
        self.cp = pytest.importorskip("cupy")

    def to_device(self, a):
        return self.cp.asarray(np.ascontiguousarray(a))

    def to_host(self, x):
        return self.cp.asnumpy(x)

    def ptr(self, x):
        return x.data.ptr

    def is_device_array(self, x):
        return isinstance(x, self.cp.ndarray)

    def new_stream(self):
        return self.cp.cuda.Stream(non_blocking=True)

    def synchronize(self):
        self.cp.cuda.Device().synchronize()

    def stream_context(self, s):
        return s


@pytest.fixture(params=[Torch, Cupy], ids=["torch", "cupy"])
def fw(request):
    return request.param()


@pytest.fixture(scope="module")
def scene():
    return grove.load_scene("terrain:50000:9")


@pytest.fixture(scope="module")
def cpu_bvh(scene):
    return grove.build(scene, device="cpu")


@pytest.fixture(scope="module")
def gpu_bvh(scene):
    return grove.build(scene, device="cuda")


@pytest.fixture(scope="module")
def rays(scene):
    return grove.primary_rays(scene, 0, 128, 96)


def assert_mostly_equal(a, b, fraction=1e-3):
    """Hit/miss answers of the two backends: the same but for rare rays at the ends of a range."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and (a != b).mean() <= fraction, f"{(a != b).sum()} of {a.size} differ"


def assert_close_hits(a, b):
    """GPU and CPU traversal agree up to a few ulps in t (FMAs) and on ties."""
    t_a, p_a = (np.asarray(x) for x in a[:2])
    t_b, p_b = (np.asarray(x) for x in b[:2])
    assert_mostly_equal(p_a >= 0, p_b >= 0)
    both = (p_a >= 0) & (p_b >= 0)
    np.testing.assert_allclose(t_a[both], t_b[both], rtol=1e-5, atol=1e-6)
    assert (p_a[both] != p_b[both]).mean() < 0.01


def test_device_build(scene, cpu_bvh, gpu_bvh):
    assert gpu_bvh.device.startswith("cuda")
    gpu_bvh.validate()
    assert gpu_bvh.stats["sah_cost"] == pytest.approx(cpu_bvh.stats["sah_cost"], rel=1e-6)
    assert gpu_bvh.node_count == cpu_bvh.node_count
    sah = grove.build(scene, builder="sah", device="cuda")
    sah.validate()


def test_numpy_rays_on_a_cuda_bvh(cpu_bvh, gpu_bvh, rays):
    hits = gpu_bvh.intersect_rays(rays)
    assert isinstance(hits.t, np.ndarray)
    assert_close_hits(hits, cpu_bvh.intersect_rays(rays))
    o, d = np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7])
    assert_mostly_equal(gpu_bvh.occluded(o, d), cpu_bvh.occluded(o, d))


def test_packed_rays_zero_copy(fw, cpu_bvh, gpu_bvh, rays):
    r = fw.to_device(rays)
    hits = gpu_bvh.intersect_rays(r)
    assert grove._grove._last_input_pointers()[0] == fw.ptr(r)  # read in place
    n = len(rays)
    for x in hits:
        assert fw.is_device_array(x) and x.shape == (n,)
    base = fw.ptr(hits.t)  # one new device buffer holds t, prim, u, v
    assert [fw.ptr(x) - base for x in hits[1:]] == [4 * n, 8 * n, 12 * n]
    assert fw.to_host(hits.prim).dtype == np.int32
    assert_close_hits([fw.to_host(x) for x in hits], cpu_bvh.intersect_rays(rays))
    occ = gpu_bvh.occluded_rays(r)
    assert fw.is_device_array(occ) and fw.to_host(occ).dtype == np.bool_
    np.testing.assert_array_equal(fw.to_host(occ), fw.to_host(hits.prim) >= 0)


def test_split_rays_zero_copy(fw, cpu_bvh, gpu_bvh, rays):
    o, d = fw.to_device(rays[:, :3]), fw.to_device(rays[:, 4:7])
    tmax = np.full(len(rays), 200.0, np.float32)
    hits = gpu_bvh.intersect(o, d, 0.0, fw.to_device(tmax))
    assert grove._grove._last_input_pointers() == (fw.ptr(o), fw.ptr(d))
    expect = cpu_bvh.intersect(np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7]), 0.0, tmax)
    assert_close_hits([fw.to_host(x) for x in hits], expect)
    occ = gpu_bvh.occluded(o, d, tmax=50.0, check=False)
    assert_mostly_equal(
        fw.to_host(occ), cpu_bvh.occluded(np.ascontiguousarray(rays[:, :3]), np.ascontiguousarray(rays[:, 4:7]),
                                          tmax=50.0))


def test_streams(fw, cpu_bvh, gpu_bvh, rays):
    expect = cpu_bvh.intersect_rays(rays).prim
    s = fw.new_stream()
    with fw.stream_context(s):  # the framework's current stream
        r = fw.to_device(rays)
        hits = gpu_bvh.intersect_rays(r, check=False)
        prim = fw.to_host(hits.prim)
    s.synchronize()
    assert_mostly_equal(prim >= 0, expect >= 0)
    r = fw.to_device(rays)
    fw.synchronize()  # the copy ran on the default stream
    hits = gpu_bvh.intersect_rays(r, stream=s)  # an explicit stream
    s.synchronize()
    assert_mostly_equal(fw.to_host(hits.prim) >= 0, expect >= 0)


def test_device_nan_rays(fw, gpu_bvh, rays):
    bad = rays.copy()
    bad[17, 5] = np.nan
    with pytest.raises(ValueError, match="ray 17 has a NaN"):
        gpu_bvh.intersect_rays(fw.to_device(bad))
    with pytest.raises(ValueError, match="ray 17 has a NaN"):
        gpu_bvh.intersect(fw.to_device(bad[:, :3]), fw.to_device(bad[:, 4:7]))
    d = rays[:, 4:7].copy()
    d[3] = 0
    with pytest.raises(ValueError, match="ray 3 has a zero direction"):
        gpu_bvh.occluded(fw.to_device(rays[:, :3]), fw.to_device(d))
    # Unchecked, the split path turns bad rays into misses instead of raising.
    hits = gpu_bvh.intersect(fw.to_device(bad[:, :3]), fw.to_device(bad[:, 4:7]), check=False)
    assert fw.to_host(hits.prim)[17] == -1


def test_device_errors(fw, gpu_bvh, rays):
    with pytest.raises(TypeError, match="rays must be float32"):
        gpu_bvh.intersect_rays(fw.to_device(rays.astype(np.float64)))
    with pytest.raises(ValueError, match="C-contiguous"):
        gpu_bvh.intersect_rays(fw.to_device(rays)[::2])
    with pytest.raises(ValueError, match="tmax is on cpu but origins is on cuda"):
        gpu_bvh.intersect(fw.to_device(rays[:, :3]), fw.to_device(rays[:, 4:7]), 0.0,
                          np.ones(len(rays), np.float32))


def test_misaligned_packed_rays(cpu_bvh, gpu_bvh, rays):
    torch = Torch().torch
    flat = torch.zeros(rays.size + 1, device="cuda")
    flat[1:] = torch.from_numpy(rays.ravel()).cuda()
    r = flat[1:].view(-1, 8)  # 4 bytes off a 16-byte boundary
    assert r.data_ptr() % 16 != 0
    assert_close_hits([x.cpu().numpy() for x in gpu_bvh.intersect_rays(r)], cpu_bvh.intersect_rays(rays))


def test_tensors_that_require_grad(gpu_bvh, rays):
    torch = Torch().torch
    o = torch.from_numpy(np.ascontiguousarray(rays[:, :3])).cuda().requires_grad_(True)
    d = torch.from_numpy(np.ascontiguousarray(rays[:, 4:7])).cuda()
    assert gpu_bvh.occluded(o, d).dtype == torch.bool


def test_device_ray_generation(fw, scene, cpu_bvh, rays):
    prim_dev = grove.primary_rays(scene, 0, 128, 96, device="cuda", framework=fw.name)
    assert fw.is_device_array(prim_dev)
    np.testing.assert_array_equal(fw.to_host(prim_dev), rays)  # bit-identical to the CPU generator
    hits = cpu_bvh.intersect_rays(rays)
    cpu_ao = grove.secondary_rays(scene, rays, hits, "ao", 8)
    dev_ao = grove.secondary_rays(scene, prim_dev, (fw.to_device(hits.t), fw.to_device(hits.prim)), "ao", 8)
    assert fw.is_device_array(dev_ao)
    np.testing.assert_array_equal(fw.to_host(dev_ao), cpu_ao)
    bad = hits.prim.copy()
    bad[bad >= 0] = 10**8
    with pytest.raises(ValueError, match="is not a hit"):
        grove.secondary_rays(scene, prim_dev, (fw.to_device(hits.t), fw.to_device(bad)), "ao", 8)


def test_device_sort_rays(fw, scene, cpu_bvh, rays):
    hits = cpu_bvh.intersect_rays(rays)
    sec = grove.secondary_rays(scene, rays, hits, "diffuse", 8)
    cpu_sorted, cpu_order = grove.sort_rays(sec, scene)
    s, order = grove.sort_rays(fw.to_device(sec), scene)
    assert fw.is_device_array(s) and fw.is_device_array(order)
    np.testing.assert_array_equal(fw.to_host(order), cpu_order)  # the same stable order
    np.testing.assert_array_equal(fw.to_host(s), cpu_sorted)


def test_render_on_the_gpu(scene, cpu_bvh, gpu_bvh):
    a = grove.render_ao(scene, cpu_bvh, 0, 96, 72, samples=8).astype(int)
    b = grove.render_ao(scene, gpu_bvh, 0, 96, 72, samples=8).astype(int)
    assert np.abs(a - b).mean() < 1.0 and (a != b).mean() < 0.02
