// Ylitie, Karras, Laine 2017 ("Efficient Incoherent Ray Traversal on GPUs Through Compressed
// Wide BVHs"): the 8-wide, 80-byte node traversal of src/core/cwbvh.hpp on the GPU.
//
//   ylitie_cwbvh             one thread per ray.
//   ylitie_cwbvh_persistent  persistent warps fetching batches of 32 rays from a counter.
//   ylitie_cwbvh_nearest     closest hit with each node's children nearest first and stack
//                            entries that keep their distance (culled on pop); beyond the paper.
//   ylitie_cwbvh_ww          one thread per ray in Aila & Laine's while-while shape
//                            (trace_cwbvh_ww): node groups until leaves, then the leaves, so a
//                            warp's triangle tests line up.
//
// The bodies are the ones the CPU backend runs (trace_cwbvh, trace_cwbvh_nearest); here only
// node loads differ (five 16-byte __ldg). The tree comes from the SAH-optimal collapse
// (cuda::attach_cwbvh). The paper's refinements left out so far: the shared-memory top of the
// stack and triangle postponing for SIMT efficiency.
// Under ITS there is nothing to fix: no warp votes, and the persistent fetch is warp-uniform
// (all 32 lanes call fetch_batch together, from the loop head only).
#include <string>
#include <type_traits>

#include "grove/error.hpp"
#include "src/core/cwbvh.hpp"
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

struct LdgCwbvhLoader {
    const CwbvhNode* nodes;
    __device__ __forceinline__ CwbvhWords operator()(int32_t i) const {
        const uint4* p = reinterpret_cast<const uint4*>(nodes + i);
        CwbvhWords w;
#pragma unroll
        for (int k = 0; k < 5; ++k) {
            const uint4 v = __ldg(p + k);
            w.w[4 * k] = v.x;
            w.w[4 * k + 1] = v.y;
            w.w[4 * k + 2] = v.z;
            w.w[4 * k + 3] = v.w;
        }
        return w;
    }
};

struct KParams {
    CwbvhView wide;
    const Ray* rays;
    Hit* hits;
    int n;
    int* counter;
};

template <bool AnyHit>
__device__ __forceinline__ void trace_one(const KParams& p, int i) {
    const Ray r = load_ray(p.rays, i);
    store_hit(p.hits, i, trace_cwbvh<AnyHit>(LdgCwbvhLoader{p.wide.nodes}, LdgTriLoader{p.wide.tris}, r));
}

// Closest hit nearest first (trace_cwbvh_nearest); any hit as ylitie_cwbvh, where the order
// does not pay.
template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS ylitie_cwbvh_nearest_kernel(KParams p) {
    const int i = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
    if (i >= p.n) return;
    if (AnyHit) {
        trace_one<true>(p, i);
        return;
    }
    const Ray r = load_ray(p.rays, i);
    store_hit(p.hits, i, trace_cwbvh_nearest(LdgCwbvhLoader{p.wide.nodes}, LdgTriLoader{p.wide.tris}, r));
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS ylitie_cwbvh_kernel(KParams p) {
    const int i = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
    if (i < p.n) trace_one<AnyHit>(p, i);
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS ylitie_cwbvh_ww_kernel(KParams p) {
    const int i = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
    if (i >= p.n) return;
    const Ray r = load_ray(p.rays, i);
    store_hit(p.hits, i, trace_cwbvh_ww<AnyHit>(LdgCwbvhLoader{p.wide.nodes}, LdgTriLoader{p.wide.tris}, r));
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS ylitie_cwbvh_persistent_kernel(KParams p) {
    for (;;) {
        const int base = warp::fetch_batch(p.counter);  // all 32 lanes, warp-uniform
        if (base >= p.n) return;
        const int i = base + warp::lane_id();
        if (i < p.n) trace_one<AnyHit>(p, i);
    }
}

using KernelFn = void (*)(KParams);

struct OnePerRay {
    static constexpr const char* name = "ylitie_cwbvh";
    static constexpr bool persistent = false;
    template <bool A>
    static constexpr KernelFn kernel = ylitie_cwbvh_kernel<A>;
};
struct Persistent {
    static constexpr const char* name = "ylitie_cwbvh_persistent";
    static constexpr bool persistent = true;
    template <bool A>
    static constexpr KernelFn kernel = ylitie_cwbvh_persistent_kernel<A>;
};

struct WhileWhile {
    static constexpr const char* name = "ylitie_cwbvh_ww";
    static constexpr bool persistent = false;
    template <bool A>
    static constexpr KernelFn kernel = ylitie_cwbvh_ww_kernel<A>;
};

struct Nearest {
    static constexpr const char* name = "ylitie_cwbvh_nearest";
    static constexpr bool persistent = false;
    template <bool A>
    static constexpr KernelFn kernel = ylitie_cwbvh_nearest_kernel<A>;
};

template <class Tag>
TraceLaunch launch(const TraceArgs& a) {
    if (std::is_same_v<Tag, Nearest> && !a.any_hit && a.bvh.wide.depth > cwbvh_nearest_max_depth)
        throw Error("CWBVH depth " + std::to_string(a.bvh.wide.depth) + " exceeds ylitie_cwbvh_nearest's limit of " +
                    std::to_string(cwbvh_nearest_max_depth) + "; use ylitie_cwbvh");
    return warp::launch_chunked<Tag>(a, [&](int64_t off, int n, int* counter) {
        return KParams{a.bvh.wide, a.rays + off, a.hits + off, n, counter};
    });
}

}  // namespace

void register_ylitie_kernels(KernelList& out) {
    out.push_back({OnePerRay::name, launch<OnePerRay>, false, false, true});
    out.push_back({Persistent::name, launch<Persistent>, false, false, true});
    out.push_back({Nearest::name, launch<Nearest>, false, false, true});
    out.push_back({WhileWhile::name, launch<WhileWhile>, false, false, true});
}

}  // namespace grove::cuda
