// Shared pieces of the traversal kernels: arguments, loaders and the kernel registry.
#pragma once
#include <cuda_runtime.h>

#include <string>
#include <vector>

#include "grove/cuda.hpp"
#include "src/core/traverse.hpp"
#include "src/cuda/common.cuh"

namespace grove::cuda {

struct TraceArgs {
    BvhView bvh;  // device pointers
    const Ray* rays;
    Hit* hits;
    int64_t n;
    bool any_hit;
    cudaStream_t stream;
    int* counter;                     // zeroed device int for persistent kernels (reset by the launcher)
    cudaTextureObject_t node_tex;     // float4 views of bvh.nodes and bvh.tris (for the T / TE variants)
    cudaTextureObject_t tri_tex;
    int sm_count;
    int max_threads_per_sm;
};

using TraceLauncher = TraceLaunch (*)(const TraceArgs&);

struct KernelEntry {
    const char* name;
    TraceLauncher launch;
    bool needs_stack;    // bounded by traversal_stack_size
    bool uses_textures;  // needs node_tex / tri_tex
    bool needs_cwbvh = false;  // traverses bvh.wide (attach_cwbvh)
    bool needs_keys = false;   // backtracks through bvh.keys (attach_backtrack_keys)
    bool needs_bvh4 = false;   // traverses bvh.quad (attach_bvh4)
    bool needs_mtbvh = false;  // walks bvh.mt (attach_mtbvh)
};

// The parameters of the binary-tree kernels that read no textures (Aila, Áfra, Binder), and the
// chunk maker warp::launch_chunked takes for them.
struct BinaryParams {
    BvhView bvh;
    const Ray* rays;
    Hit* hits;
    int n;
    int* counter;
};
inline auto binary_params(const TraceArgs& a) {
    return [&a](int64_t off, int n, int* counter) {
        return BinaryParams{a.bvh, a.rays + off, a.hits + off, n, counter};
    };
}

// Each kernel file has one function adding its kernels; trace.cu calls them all (explicit, so
// a static link cannot drop a file). The first kernel added overall is the default.
using KernelList = std::vector<KernelEntry>;
const KernelList& kernel_registry();
void register_core_kernels(KernelList& out);
void register_aila_kernels(KernelList& out);    // trace_aila.cu
void register_hapala_kernels(KernelList& out);  // trace_hapala.cu
void register_ylitie_kernels(KernelList& out);  // trace_ylitie.cu
void register_afra_kernels(KernelList& out);    // trace_afra.cu
void register_binder_kernels(KernelList& out);  // trace_binder.cu
void register_packet_kernels(KernelList& out);  // trace_packet.cu
void register_bvh4_kernels(KernelList& out);    // trace_bvh4.cu
void register_hachisuka_kernels(KernelList& out);  // trace_hachisuka.cu

// Read-only loads through the non-coherent path, as four / three 16-byte loads.
struct LdgNodeLoader {
    const BvhNode* nodes;
    __device__ __forceinline__ BvhNode operator()(int32_t i) const {
        const float4* p = reinterpret_cast<const float4*>(nodes + i);
        const float4 a = __ldg(p), b = __ldg(p + 1), c = __ldg(p + 2);
        const int4 d = __ldg(reinterpret_cast<const int4*>(p + 3));
        BvhNode n;
        n.c0_lo_x = a.x; n.c0_hi_x = a.y; n.c0_lo_y = a.z; n.c0_hi_y = a.w;
        n.c1_lo_x = b.x; n.c1_hi_x = b.y; n.c1_lo_y = b.z; n.c1_hi_y = b.w;
        n.c0_lo_z = c.x; n.c0_hi_z = c.y; n.c1_lo_z = c.z; n.c1_hi_z = c.w;
        n.child[0] = d.x; n.child[1] = d.y; n.parent = d.z; n.axis_info = d.w;
        return n;
    }
};
struct LdgTriLoader {
    const PackedTri* tris;
    __device__ __forceinline__ void operator()(int32_t i, Vec3& v0, Vec3& v1, Vec3& v2, int32_t& prim) const {
        const float4* p = reinterpret_cast<const float4*>(tris + i);
        const float4 a = __ldg(p), b = __ldg(p + 1), c = __ldg(p + 2);
        v0 = {a.x, a.y, a.z};
        prim = __float_as_int(a.w);
        v1 = {b.x, b.y, b.z};
        v2 = {c.x, c.y, c.z};
    }
};
// Texture-object loads (float4 texels: 4 per node, 3 per triangle).
struct TexNodeLoader {
    cudaTextureObject_t tex;
    __device__ __forceinline__ BvhNode operator()(int32_t i) const {
        const float4 a = tex1Dfetch<float4>(tex, 4 * i), b = tex1Dfetch<float4>(tex, 4 * i + 1);
        const float4 c = tex1Dfetch<float4>(tex, 4 * i + 2), d = tex1Dfetch<float4>(tex, 4 * i + 3);
        BvhNode n;
        n.c0_lo_x = a.x; n.c0_hi_x = a.y; n.c0_lo_y = a.z; n.c0_hi_y = a.w;
        n.c1_lo_x = b.x; n.c1_hi_x = b.y; n.c1_lo_y = b.z; n.c1_hi_y = b.w;
        n.c0_lo_z = c.x; n.c0_hi_z = c.y; n.c1_lo_z = c.z; n.c1_hi_z = c.w;
        n.child[0] = __float_as_int(d.x); n.child[1] = __float_as_int(d.y);
        n.parent = __float_as_int(d.z); n.axis_info = __float_as_int(d.w);
        return n;
    }
};
struct TexTriLoader {
    cudaTextureObject_t tex;
    __device__ __forceinline__ void operator()(int32_t i, Vec3& v0, Vec3& v1, Vec3& v2, int32_t& prim) const {
        const float4 a = tex1Dfetch<float4>(tex, 3 * i), b = tex1Dfetch<float4>(tex, 3 * i + 1);
        const float4 c = tex1Dfetch<float4>(tex, 3 * i + 2);
        v0 = {a.x, a.y, a.z};
        prim = __float_as_int(a.w);
        v1 = {b.x, b.y, b.z};
        v2 = {c.x, c.y, c.z};
    }
};

__device__ __forceinline__ Ray load_ray(const Ray* rays, int64_t i) {
    const float4* p = reinterpret_cast<const float4*>(rays + i);
    const float4 a = __ldg(p), b = __ldg(p + 1);
    Ray r;
    r.org = {a.x, a.y, a.z};
    r.tmin = a.w;
    r.dir = {b.x, b.y, b.z};
    r.tmax = b.w;
    return r;
}
__device__ __forceinline__ void store_hit(Hit* hits, int64_t i, const Hit& h) {
    reinterpret_cast<float4*>(hits)[i] = make_float4(h.t, __int_as_float(h.prim), h.u, h.v);
}

}  // namespace grove::cuda
