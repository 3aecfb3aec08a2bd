// Binder & Keller 2016 ("Efficient Stackless Hierarchy Traversal on GPUs with Backtracking in
// Constant Time"), binary tree: src/core/stackless_binder.hpp on the GPU. The state is the
// 64-bit bitstack, the node's path key, a node index and a 4-entry register flag cache; a
// backtrack past the cache costs one probe of the key table (bvh.keys) instead of Áfra's
// chain of dependent parent loads.
//
//   stackless_binder_ww     one thread per ray, in Aila & Laine's while-while shape.
//   stackless_binder_ww_df  the same with dynamic fetch: one round per lane, then the warp
//                           votes on a refill (as stackless_afra_ww_df).
//   stackless_binder_sp_df  speculative while-while with dynamic fetch, the body of
//                           aila_dynamic_fetch on this state: a lane whose visit hands back
//                           leaves postpones them and keeps traversing (with the hit distance it
//                           had) while any lane still looks for its first leaves; a second pair
//                           of leaves makes it wait. Then each lane tests what it postponed.
//                           On the stack kernels speculation plus dynamic fetch is worth 1.2x
//                           (AO) to 1.45x (diffuse) over the plain while-while shape.
//   stackless_binder_aila   one thread per ray, leaves as nodes of the path in Aila & Laine's
//                           step (trace_stackless_binder_aila): one bit, one key slot and at
//                           most one flag per step, no leaf pairs handed back.
//   stackless_binder_aila_df  the same with dynamic fetch between passes.
//
// Under ITS: every vote is over the full warp from warp-uniform control flow with an explicit
// predicate ("holds a ray"), as in trace_afra.cu; no shared memory.
#include <string>

#include "grove/error.hpp"
#include "src/core/stackless_binder.hpp"
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

constexpr unsigned kFull = warp::full_mask;
constexpr int kFetchThreshold = warp::fetch_threshold;
constexpr int kCached = 4;

using KParams = BinaryParams;

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_binder_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride)
        store_hit(p.hits, i, trace_stackless_binder_ww<AnyHit, kCached>(p.bvh.keys, ln, lt, load_ray(p.rays, i)));
}

// Binder's state in Aila & Laine's while-while step, leaves as path nodes (the core's
// trace_stackless_binder_aila), one thread per ray.
// Explicit bounds instead of GROVE_TRACE_BOUNDS: under ptxas's own choice (CUDA 13.0, sm_90)
// the any-hit kernel and the closest-hit dynamic-fetch kernel settle at 64 registers and
// reload two or three of the ray's reciprocals from local memory every step; these bounds
// give 64 registers (closest hit, 2 or 3 flags) and 72 (the others), none spilled. GROVE_TRACE_MIN_BLOCKS (the
// occupancy sweep) does not apply to these two.
// GROVE_BINDER_AILA_MIN_BLOCKS=9 (the device variant bam9): the closest-hit kernel at 56
// registers, the while-while stack kernel's 9 blocks per SM (44-64 bytes spilled).
#ifndef GROVE_BINDER_AILA_MIN_BLOCKS
#define GROVE_BINDER_AILA_MIN_BLOCKS 8
#endif
template <bool AnyHit>
__global__ void __launch_bounds__(warp::max_block, AnyHit || binder_aila_cached > 3 ? 7 : GROVE_BINDER_AILA_MIN_BLOCKS)
    stackless_binder_aila_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride)
        store_hit(p.hits, i,
                  trace_stackless_binder_aila<AnyHit, binder_aila_cached>(p.bvh.keys, ln, lt, load_ray(p.rays, i)));
}

// The same with dynamic fetch (as aila_dynamic_fetch_ww): one while-while pass per lane per
// round, then the warp votes on a refill at the loop head (warp-uniform), once fewer than
// GROVE_BINDER_FETCH_THRESHOLD lanes hold a ray (default: Aila's 20, as the stack kernels).
#ifndef GROVE_BINDER_FETCH_THRESHOLD
#define GROVE_BINDER_FETCH_THRESHOLD kFetchThreshold
#endif
template <bool AnyHit>
__global__ void __launch_bounds__(warp::max_block, 7) stackless_binder_aila_df_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    RayState r{};
    BinderRefCursor<binder_aila_cached> c;
    c.node = done_ref;
    int ray_index = -1;      // the lane's ray, -1 = none
    bool exhausted = false;  // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, GROVE_BINDER_FETCH_THRESHOLD, ray_index, exhausted)) {
            init_ray(r, load_ray(p.rays, ray_index));
            c = BinderRefCursor<binder_aila_cached>{};
        }
        if (!__any_sync(kFull, ray_index >= 0)) break;
        if (ray_index >= 0) binder_aila_pass<AnyHit>(c, p.bvh.keys, ln, lt, r.ray, r.bpre, r.tpre, r.hit);
        if (ray_index >= 0 && c.node == done_ref) {
            store_hit(p.hits, ray_index, r.hit);
            ray_index = -1;
        }
    }
}

// Dynamic fetch: the empty lanes refill at the loop head (warp-uniform) once fewer than
// kFetchThreshold hold a ray. Speculative (stackless_binder_sp_df): the inner loop runs while
// any lane still searches for its first leaves (the lane's parts are the core's BinderSpecLane,
// binder_sp_step, binder_sp_leaves), then each lane tests what it postponed; else
// (stackless_binder_ww_df) one while-while round per lane, on the same lane state's cursor.
template <bool AnyHit, bool Speculative>
__global__ void GROVE_TRACE_BOUNDS stackless_binder_df_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    RayState r{};
    BinderSpecLane<kCached> s;
    int ray_index = -1;       // the lane's ray, -1 = none
    bool exhausted = false;   // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, kFetchThreshold, ray_index, exhausted)) {
            init_ray(r, load_ray(p.rays, ray_index));
            s = BinderSpecLane<kCached>{};
        }
        if (!__any_sync(kFull, ray_index >= 0)) break;
        bool more;
        if constexpr (Speculative) {
            // Warp-uniform: every lane runs every iteration, those with nothing to do predicated off.
            for (;;) {
                if (ray_index >= 0) binder_sp_step<AnyHit>(s, p.bvh.keys, ln, r.bpre, r.ray.tmin, r.hit.t);
                if (!__any_sync(kFull, ray_index >= 0 && binder_sp_searching(s))) break;
            }
            // The postponed leaves, per lane (no warp operations).
            more = ray_index < 0 || binder_sp_leaves<AnyHit>(s, lt, r.ray, r.tpre, r.hit);
        } else {
            more = ray_index < 0 ||
                   binder_ww_round<AnyHit>(s.c, p.bvh.keys, ln, lt, r.ray, r.bpre, r.tpre, r.hit, s.entered);
        }
        if (!more) {
            store_hit(p.hits, ray_index, r.hit);
            ray_index = -1;
        }
    }
}

using KernelFn = void (*)(KParams);

template <bool DynamicFetch, bool Speculative = false>
struct Tag {
    static constexpr const char* name = Speculative    ? "stackless_binder_sp_df"
                                        : DynamicFetch ? "stackless_binder_ww_df"
                                                       : "stackless_binder_ww";
    static constexpr bool persistent = DynamicFetch;
    template <bool A>
    static constexpr KernelFn kernel =
        DynamicFetch ? stackless_binder_df_kernel<A, Speculative> : stackless_binder_kernel<A>;
    static void check_depth(int32_t depth) { check_binder_depth(depth, name); }
};

template <bool DynamicFetch>
struct AilaTag {
    static constexpr const char* name = DynamicFetch ? "stackless_binder_aila_df" : "stackless_binder_aila";
    static constexpr bool persistent = DynamicFetch;
    template <bool A>
    static constexpr KernelFn kernel =
        DynamicFetch ? stackless_binder_aila_df_kernel<A> : stackless_binder_aila_kernel<A>;
    static void check_depth(int32_t depth) { check_binder_aila_depth(depth, name); }  // one level fewer
};

template <class T>
TraceLaunch launch(const TraceArgs& a) {
    T::check_depth(a.bvh.depth);
    return warp::launch_chunked<T>(a, binary_params(a));
}

}  // namespace

void register_binder_kernels(KernelList& out) {
    out.push_back({Tag<false>::name, launch<Tag<false>>, false, false, false, true});
    out.push_back({Tag<true>::name, launch<Tag<true>>, false, false, false, true});
    out.push_back({Tag<true, true>::name, launch<Tag<true, true>>, false, false, false, true});
    out.push_back({AilaTag<false>::name, launch<AilaTag<false>>, false, false, false, true});
    out.push_back({AilaTag<true>::name, launch<AilaTag<true>>, false, false, false, true});
}

}  // namespace grove::cuda
