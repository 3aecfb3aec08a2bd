"""grove: BVH construction and ray traversal on the CPU and on CUDA GPUs.

Build a BVH over a triangle mesh and trace rays through it from numpy arrays, or from PyTorch,
CuPy or any other DLPack array, without copies::

    import numpy as np
    import grove

    mesh = grove.Mesh(vertices, indices)            # (V, 3) float32, (T, 3) int32/uint32
    bvh = grove.build(mesh, builder="lbvh", device="auto")
    t, prim, u, v = bvh.intersect(origins, directions)   # prim == -1 on a miss, t == tmax
    blocked = bvh.occluded(origins, directions, tmax=10.0)

Results come back as arrays of the input's framework on the input's device: numpy in, numpy
out; a CUDA torch tensor in, CUDA torch tensors out. Device work runs on the input framework's
current stream unless ``stream=`` names another.
"""
from __future__ import annotations

import importlib.util
import math
import os
import sys
from collections import namedtuple

if importlib.util.find_spec(__name__ + "._grove") is not None:
    from . import _grove
else:  # a CMake build tree on PYTHONPATH (-DGROVE_PYTHON_MODULE=ON, see python/CMakeLists.txt)
    try:
        import _grove  # type: ignore[no-redef]
    except ModuleNotFoundError as _error:
        raise ImportError(
            "grove's native module _grove was not found: install the package (pip install .) or "
            "put the python/ folder of a CMake build with -DGROVE_PYTHON_MODULE=ON on PYTHONPATH"
        ) from _error

__all__ = [
    "Bvh", "GroveError", "Hits", "Mesh", "Scene", "View", "build", "built_with_cuda",
    "cuda_available", "find_standard_scenes", "kernel_names", "load", "load_scene", "num_threads",
    "primary_rays", "read_hits", "read_rays", "render", "render_ao", "secondary_rays",
    "set_num_threads", "sort_rays", "standard_scene_names", "tile_order", "write_hits", "write_png", "write_rays",
]

GroveError = _grove.GroveError
Mesh = _grove.Mesh
Scene = _grove.Scene
View = _grove.View
cuda_available = _grove.cuda_available
built_with_cuda = _grove.built_with_cuda
kernel_names = _grove.kernel_names
num_threads = _grove.num_threads
set_num_threads = _grove.set_num_threads
standard_scene_names = _grove.standard_scene_names
__version__ = _grove.version()

#: Closest-hit results: t (float32), prim (int32, -1 on a miss), u, v (float32, the
#: barycentrics of the triangle's second and third vertex). A miss has t = tmax.
Hits = namedtuple("Hits", "t prim u v")

# nanobind's framework codes (nanobind/ndarray.h).
_FRAMEWORKS = {"numpy": 1, "torch": 2, "jax": 4, "jaxlib": 4, "cupy": 5}


def _framework(x):
    return _FRAMEWORKS.get((type(x).__module__ or "").split(".")[0], 0)


def _prepare(x):
    """The array as the native module should see it (a torch tensor without autograd)."""
    if _framework(x) == 2 and getattr(x, "requires_grad", False):
        return x.detach()
    return x


def _stream(x, stream):
    """The CUDA stream handle for work on x: stream= if given, else the framework's current one."""
    if stream is not None:
        if isinstance(stream, int):
            return stream
        for attr in ("cuda_stream", "ptr"):  # torch.cuda.Stream, cupy.cuda.Stream
            if hasattr(stream, attr):
                return int(getattr(stream, attr))
        raise TypeError(f"stream must be an int handle, a torch.cuda.Stream or a cupy Stream, "
                        f"got {type(stream).__name__}")
    fw = _framework(x)
    if fw == 2 and getattr(x, "is_cuda", False):
        import torch
        return torch.cuda.current_stream(x.device).cuda_stream
    if fw == 5:
        import cupy
        return cupy.cuda.get_current_stream().ptr
    return 0


def _is_scalar(x):
    if isinstance(x, (int, float)):
        return True
    shape = getattr(x, "shape", None)
    return shape is not None and tuple(shape) == ()


def _range(x, name):
    """(array, None) for per-ray values, (None, value) for one value for all rays."""
    if x is None:
        raise TypeError(f"{name} must be a number or an (N,) float32 array, not None")
    if _is_scalar(x):
        try:
            return None, float(x)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a number or an (N,) float32 array") from None
    return _prepare(x), None


def _kernel(kernel):
    if kernel is None:
        return ""
    if not isinstance(kernel, str):
        raise TypeError(f"kernel must be a str or None, got {type(kernel).__name__}")
    return kernel


def _output_framework(framework, device):
    """Framework code for arrays that grove creates itself (ray generators)."""
    if framework is None:
        if not device.startswith(("cuda", "gpu")):
            return _FRAMEWORKS["numpy"]
        for name in ("torch", "cupy"):  # whichever the caller has loaded
            if name in sys.modules:
                return _FRAMEWORKS[name]
        return 0  # a DLPack array (nanobind.nb_ndarray): torch/cupy/numpy.from_dlpack take it
    if framework not in ("numpy", "torch", "cupy", "jax", "dlpack"):
        raise ValueError(f"framework must be numpy, torch, cupy, jax or dlpack, got {framework!r}")
    return _FRAMEWORKS.get(framework, 0)


class Bvh:
    """A BVH over a mesh, on the CPU or a CUDA device. Make one with :func:`build`."""

    __slots__ = ("_native",)

    def __init__(self, native):
        self._native = native

    @property
    def device(self):
        """'cpu' or 'cuda:N'."""
        return self._native.device

    @property
    def stats(self):
        """sah_cost, depth, inner_nodes, leaves, leaf_size_histogram, stages_ms, total_ms."""
        return self._native.stats

    @property
    def config(self):
        return self._native.config

    @property
    def mesh(self):
        return self._native.mesh

    @property
    def node_count(self):
        return self._native.node_count

    @property
    def depth(self):
        return self._native.depth

    @property
    def triangle_count(self):
        """The mesh's triangles."""
        return self._native.triangle_count

    @property
    def reference_count(self):
        """Triangle references in the leaves: triangle_count, or more for builder="sbvh", whose
        spatial splits put a triangle in several leaves."""
        return self._native.reference_count

    def validate(self):
        """Runs grove's structural validator; raises GroveError if the tree is broken."""
        self._native.validate()

    def intersect(self, origins, directions, tmin=0.0, tmax=math.inf, *, kernel=None,
                  stream=None, check=True):
        """Closest hits of rays given as (N, 3) float32 origins and directions.

        tmin and tmax are numbers or (N,) float32 arrays on the rays' device. Returns
        Hits(t, prim, u, v); a miss has prim = -1 and t = tmax. On a CUDA device the work is
        queued on `stream` (default: the input framework's current stream); check=False skips
        the wait for the check of the rays (invalid rays then come back as misses).
        """
        return Hits(*self._trace(origins, directions, tmin, tmax, False, kernel, stream, check))

    def occluded(self, origins, directions, tmin=0.0, tmax=math.inf, *, kernel=None,
                 stream=None, check=True):
        """Any-hit query: a bool array, True where some triangle lies in [tmin, tmax]."""
        return self._trace(origins, directions, tmin, tmax, True, kernel, stream, check)

    def intersect_rays(self, rays, *, kernel=None, stream=None, check=True):
        """Closest hits of packed rays: (N, 8) float32 [ox, oy, oz, tmin, dx, dy, dz, tmax].

        The array is read in place (zero copy) on the CPU and on the GPU. With check=False on
        a GPU the rays are not checked at all: they must be finite with non-zero directions.
        """
        rays = _prepare(rays)
        return Hits(*self._native._trace_packed(rays, False, _kernel(kernel), _stream(rays, stream),
                                                _framework(rays), check))

    def occluded_rays(self, rays, *, kernel=None, stream=None, check=True):
        """Any-hit query on packed (N, 8) rays: a bool array."""
        rays = _prepare(rays)
        return self._native._trace_packed(rays, True, _kernel(kernel), _stream(rays, stream),
                                          _framework(rays), check)

    def _trace(self, origins, directions, tmin, tmax, any_hit, kernel, stream, check):
        origins, directions = _prepare(origins), _prepare(directions)
        tmin_array, tmin_value = _range(tmin, "tmin")
        tmax_array, tmax_value = _range(tmax, "tmax")
        return self._native._trace_split(origins, directions, tmin_array, tmin_value, tmax_array,
                                         tmax_value, any_hit, _kernel(kernel),
                                         _stream(origins, stream), _framework(origins), check)

    def __repr__(self):
        c = self.config
        return (f"Bvh({c['builder']}, {self.triangle_count} triangles, {self.node_count} nodes, "
                f"depth {self.depth}, device={self.device!r})")


def find_standard_scenes():
    """The standard scene folder ($GROVE_SCENES, else ../shared/scenes), or None."""
    return _grove.find_standard_scenes()


def load_scene(spec=""):
    """A Scene from a mesh file (.ply, .obj, .inst, optionally .xz), a standard scene name
    (from ../shared/scenes or $GROVE_SCENES) or a generator spec (terrain:N[:seed],
    soup:N[:seed], hairball:N[:seed]); "" is the embedded default scene."""
    return _grove._load_scene(os.fspath(spec))


def load(spec=""):
    """The Mesh of load_scene(spec)."""
    return load_scene(spec).mesh


def build(mesh, builder="lbvh", device="auto", leaf_size=4, variant="baseline", morton_bits=30,
          sah_bins=16, *, ploc_radius=16, sbvh_alpha=1e-5, sbvh_budget=3.0):
    """Builds a BVH over a Mesh (or a Scene's mesh).

    builder: "lbvh" (Karras 2012, on the CPU or the GPU), "ploc" (Meister & Bittner 2018's
    clustering) or "hploc" (its hierarchical form, Benthin et al. 2024; both CPU or GPU, the same
    tree on both), "sah" (binned SAH) or "sbvh" (binned SAH with
    spatial splits, Stich et al. 2009; a triangle may lie in several leaves); the last two are
    built on the CPU and uploaded for device="cuda". device: "cpu", "cuda", "cuda:N" or "auto" (CUDA when
    available). variant: "baseline", "shared" or "fused" (LBVH stage 4). morton_bits: 30 or 63.
    sah_bins: bins of the SAH and SBVH object splits (2..256). ploc_radius: PLOC's and H-PLOC's
    nearest-neighbour window, clusters on either side (1..256; H-PLOC uses at most 31).
    sbvh_alpha: spatial splits are tried where the object split's children overlap by more than
    this times the root's area (0..1); sbvh_budget: at most (1 + budget) times the triangles as
    references (0..16).
    """
    if isinstance(mesh, Scene):
        mesh = mesh.mesh
    if not isinstance(mesh, Mesh):
        raise TypeError(f"build() takes a grove.Mesh or grove.Scene, got {type(mesh).__name__}")
    return Bvh(_grove._build(mesh, builder, device, leaf_size, variant, morton_bits, sah_bins, ploc_radius,
                             sbvh_alpha, sbvh_budget))


def primary_rays(scene, view=0, width=None, height=None, *, device="cpu", framework=None,
                 stream=None):
    """The scene's primary rays for a view: (width * height, 8) float32, row by row from the
    top, exactly as grove's CLI generates them. width and height default to the scene's
    resolution (1024 x 768 unless its views.json says otherwise). device="cuda" generates them
    on the GPU (bit-identical) as a torch or cupy array (framework=; by default whichever of
    the two is imported, else a DLPack array)."""
    width = scene.width if width is None else width
    height = scene.height if height is None else height
    fw = _output_framework(framework, device)
    return _grove._primary_rays(scene, view, width, height, device, _stream(None, stream), fw)


def secondary_rays(scene, rays, hits, kind="ao", samples=32, view=0, *, stream=None):
    """Ambient-occlusion ("ao": tmax = scene.ao_radius, for occluded) or diffuse (closest hit,
    unbounded) rays from the primary rays' hits: `samples` rays per hit, in the order of the
    primary rays that hit, i.e. rays[k * samples:(k + 1) * samples] start at the k-th hit
    (np.flatnonzero(hits.prim >= 0)[k]). view seeds the sample hash as the CLI does."""
    rays = _prepare(rays)
    t, prim = _prepare(hits[0]), _prepare(hits[1])
    return _grove._secondary_rays(scene, rays, t, prim, kind, samples, view, _stream(rays, stream),
                                  _framework(rays))


def tile_order(width, height, tile=(8, 4)):
    """The pixel order of primary rays in tiles of tile = (w, h) pixels (tiles left to right, then
    top to bottom, pixels likewise inside each; partial tiles at the edges), as an int32 numpy
    array: order[k] is the row-major index of the k-th pixel. rays[order] traces each warp of
    32 rays as an 8 x 4 block of pixels rather than a row; put results back with
    out[order] = result."""
    tw, th = tile
    return _grove._tile_order(int(width), int(height), int(tw), int(th))


def sort_rays(rays, bounds, *, stream=None):
    """Reorders (N, 8) rays for coherence by a 6-D Morton key of direction and origin (Aila &
    Laine's ray sorting), origins taken within bounds (a Scene or Mesh, or (lo, hi)). Returns
    (sorted_rays, order), on the rays' device: sorted_rays[k] = rays[order[k]], and results of
    the sorted batch go back with out[order] = result. The order is the same on CPU and GPU."""
    try:
        lo, hi = bounds.bounds if hasattr(bounds, "bounds") else bounds
        lo, hi = tuple(float(x) for x in lo), tuple(float(x) for x in hi)
        if len(lo) != 3 or len(hi) != 3:
            raise ValueError
    except (TypeError, ValueError):
        raise TypeError(f"bounds must be a Scene, a Mesh or (lo, hi) with 3 numbers each, got {bounds!r}") from None
    rays = _prepare(rays)
    return _grove._sort_rays(rays, lo, hi, _stream(rays, stream), _framework(rays))


def render(scene, bvh, view=0, width=None, height=None, mode="ao", samples=32, kernel=None):
    """Renders a view as grove's CLI does: an (H, W) uint8 numpy image, "ao" (ambient
    occlusion with `samples` rays per pixel) or "primary" (grey by facing ratio)."""
    width = scene.width if width is None else width
    height = scene.height if height is None else height
    native = bvh._native if isinstance(bvh, Bvh) else bvh
    return _grove._render(scene, native, view, width, height, mode, samples, _kernel(kernel))


def render_ao(scene, bvh, view=0, width=None, height=None, samples=32, kernel=None):
    """render(..., mode="ao")."""
    return render(scene, bvh, view, width, height, "ao", samples, kernel)


def write_png(path, image):
    """Writes an 8-bit PNG: image is an (H, W) or (H, W, 3) uint8 array, rows top to bottom."""
    _grove.write_png(os.fspath(path), image)


# RAYS.bin / HITS.bin, the CLI's files (little-endian records).

_HIT_DTYPE = [("t", "<f4"), ("prim", "<i4"), ("u", "<f4"), ("v", "<f4")]


def write_rays(path, rays):
    """Writes (N, 8) float32 rays as RAYS.bin for `grove trace --rays`."""
    import numpy as np
    rays = np.asarray(rays)
    if rays.dtype != np.float32 or rays.ndim != 2 or rays.shape[1] != 8:
        raise ValueError("rays must be an (N, 8) float32 array")
    rays.astype("<f4", copy=False).tofile(os.fspath(path))


def read_rays(path):
    """Reads RAYS.bin as an (N, 8) float32 array."""
    import numpy as np
    data = np.fromfile(os.fspath(path), dtype="<f4")
    if data.size % 8:
        raise ValueError(f"{path}: size is not a multiple of 32 bytes")
    return data.reshape(-1, 8).astype(np.float32, copy=False)


def read_hits(path):
    """Reads HITS.bin (`grove trace --hits`) as Hits of numpy arrays."""
    import numpy as np
    raw = np.fromfile(os.fspath(path), dtype=np.dtype(_HIT_DTYPE))
    return Hits(*(np.ascontiguousarray(raw[k]).astype(dt[1:], copy=False) for k, dt in _HIT_DTYPE))


def write_hits(path, hits):
    """Writes Hits (numpy arrays) as HITS.bin."""
    import numpy as np
    raw = np.empty(len(hits[0]), dtype=np.dtype(_HIT_DTYPE))
    for (k, _), a in zip(_HIT_DTYPE, hits):
        raw[k] = np.asarray(a)
    raw.tofile(os.fspath(path))
