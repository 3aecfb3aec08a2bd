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
#include <type_traits>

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
// The binder_aila kernels' build options: Cull, flags with their entry distances (BinderRefFlag)
// or without (BinderNodeFlag); Flat, binder_aila_pass's one-loop form. Names: the kernels'
// names, a row of kAilaNames (nvcc's host stubs take no pointer template arguments).
constexpr const char* kAilaNames[][2] = {{"stackless_binder_aila", "stackless_binder_aila_df"},
                                         {"stackless_binder_aila_nc", "stackless_binder_aila_df_nc"},
                                         {"stackless_binder_aila_flat", "stackless_binder_aila_df_flat"}};
template <bool Cull, bool Flat, int Names>
struct AilaOpt {
    using Flag = std::conditional_t<Cull, BinderRefFlag, BinderNodeFlag>;
    static constexpr bool flat = Flat;
    static constexpr const char* name = kAilaNames[Names][0];
    static constexpr const char* df_name = kAilaNames[Names][1];
};
using AilaDefault = AilaOpt<true, false, 0>;
using AilaNc = AilaOpt<false, false, 1>;
using AilaFlat = AilaOpt<true, true, 2>;

template <bool AnyHit, class Opt>
__global__ void __launch_bounds__(warp::max_block, AnyHit || binder_aila_cached > 3 ? 7 : GROVE_BINDER_AILA_MIN_BLOCKS)
    stackless_binder_aila_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride) {
        const Ray ray = load_ray(p.rays, i);
        const RayBoxPre bpre = make_ray_box_pre(ray);
        const RayTriPre tpre = make_ray_tri_pre(ray);
        Hit hit = miss_hit(ray);
        BinderRefCursor<binder_aila_cached, typename Opt::Flag> c;
        while (c.node != done_ref)
            binder_aila_pass<AnyHit>(c, p.bvh.keys, ln, lt, ray, bpre, tpre, hit, std::bool_constant<Opt::flat>{});
        store_hit(p.hits, i, hit);
    }
}

// The same with dynamic fetch (as aila_dynamic_fetch_ww): one while-while pass per lane per
// round, then the warp votes on a refill at the loop head (warp-uniform), once fewer than
// GROVE_BINDER_FETCH_THRESHOLD lanes hold a ray (default: Aila's 20, as the stack kernels).
#ifndef GROVE_BINDER_FETCH_THRESHOLD
#define GROVE_BINDER_FETCH_THRESHOLD kFetchThreshold
#endif
template <bool AnyHit, class Opt>
__global__ void __launch_bounds__(warp::max_block, 7) stackless_binder_aila_df_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    RayState r{};
    BinderRefCursor<binder_aila_cached, typename Opt::Flag> c;
    c.node = done_ref;
    int ray_index = -1;      // the lane's ray, -1 = none
    bool exhausted = false;  // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, GROVE_BINDER_FETCH_THRESHOLD, ray_index, exhausted)) {
            init_ray(r, load_ray(p.rays, ray_index));
            c = BinderRefCursor<binder_aila_cached, typename Opt::Flag>{};
        }
        if (!__any_sync(kFull, ray_index >= 0)) break;
        if (ray_index >= 0)
            binder_aila_pass<AnyHit>(c, p.bvh.keys, ln, lt, r.ray, r.bpre, r.tpre, r.hit,
                                     std::bool_constant<Opt::flat>{});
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

template <bool DynamicFetch, class Opt = AilaDefault>
struct AilaTag {
    static constexpr const char* name = DynamicFetch ? Opt::df_name : Opt::name;
    static constexpr bool persistent = DynamicFetch;
    template <bool A>
    static constexpr KernelFn kernel =
        DynamicFetch ? stackless_binder_aila_df_kernel<A, Opt> : stackless_binder_aila_kernel<A, Opt>;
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
    out.push_back({AilaTag<false, AilaNc>::name, launch<AilaTag<false, AilaNc>>, false, false, false, true});
    out.push_back({AilaTag<true, AilaNc>::name, launch<AilaTag<true, AilaNc>>, false, false, false, true});
    out.push_back({AilaTag<false, AilaFlat>::name, launch<AilaTag<false, AilaFlat>>, false, false, false, true});
    out.push_back({AilaTag<true, AilaFlat>::name, launch<AilaTag<true, AilaFlat>>, false, false, false, true});
}

}  // namespace grove::cuda
