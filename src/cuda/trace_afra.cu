// Áfra & Szirmay-Kalos 2014 ("Stackless Multi-BVH Traversal for CPU, MIC and GPU Ray
// Tracing"), binary tree: the bitstack traversal of src/core/stackless_afra.hpp on the GPU.
//
//   stackless_afra        one thread per ray (grid-stride), the core body.
//   stackless_afra_df     persistent + dynamic fetch: the warp steps node by node while at least
//                         kFetchThreshold lanes hold a ray; below that, the empty lanes take new
//                         rays (Aila & Laine's dynamic fetch on the stackless body).
//   stackless_afra_ww     one thread per ray, the core body in Aila & Laine's while-while shape
//                         (trace_stackless_afra_ww): inner nodes until leaves, then the leaves,
//                         so a warp's leaf tests line up instead of one lane's per node step;
//                         and a 4-entry flag cache (the step kernels keep 2).
//   stackless_afra_ww_df  the same with dynamic fetch: one while-while round per lane, then the
//                         warp votes on a refill (where stackless_afra_df votes at every node).
//
// Why 4 entries for the while-while pair: a SIMT cost model on the CPU (per warp of 32 rays,
// conference, SAH) puts the step loop with 2 entries at 0.69x the stack kernel's while-while,
// the while-while shape at 0.72x with 2 entries, 0.80x with 3 and 0.89x with 4. ptxas: 64
// registers for closest hit (56 with 2), 48 for any hit (unchanged), no spills (64-bit bitstack).
//
// The state is a 64- or 128-bit bitstack (chosen by the tree's depth), a node index and a
// register cache of pending flags (AfraCursor, 2 or 4 entries): no local-memory stack.
// Under ITS: every vote is over the full warp from warp-uniform control flow with an explicit
// predicate ("holds a ray"), as in trace_aila.cu; no shared memory.
#include <string>

#include "grove/error.hpp"
#include "src/core/stackless_afra.hpp"
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

constexpr unsigned kFull = warp::full_mask;
constexpr int kFetchThreshold = warp::fetch_threshold;

using KParams = BinaryParams;

// One thread per ray: the step loop, or the while-while shape.
template <bool AnyHit, class Bits, bool WhileWhile, int Cached>
__global__ void GROVE_TRACE_BOUNDS stackless_afra_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride) {
        const Ray r = load_ray(p.rays, i);
        store_hit(p.hits, i,
                  WhileWhile ? trace_stackless_afra_ww<AnyHit, Bits, Cached>(ln, lt, r)
                             : trace_stackless_afra<AnyHit, Bits, Cached>(ln, lt, r));
    }
}

// Persistent + dynamic fetch. A round is one node step (the warp votes after every node) or,
// WhileWhile, inner nodes until leaves and then the leaves (a vote per such round).
template <bool AnyHit, class Bits, bool WhileWhile, int Cached>
__global__ void GROVE_TRACE_BOUNDS stackless_afra_df_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    RayState r{};
    AfraCursor<Bits, Cached> c;
    int32_t leaf0 = 0, leaf1 = 0, up = 0;  // WhileWhile only
    bool entered = true;                   // WhileWhile: false = backtrack before the next visit
    int ray_index = -1;                    // the lane's ray, -1 = none
    bool exhausted = false;                // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, kFetchThreshold, ray_index, exhausted)) {
            init_ray(r, load_ray(p.rays, ray_index));
            c = AfraCursor<Bits, Cached>{};
            entered = true;
        }
        // Ends once no lane holds a ray; the counter has then passed n (an empty warp that is
        // not exhausted always fetches, and lane 0 gets a ray unless base >= n).
        if (!__any_sync(kFull, ray_index >= 0)) break;
        if constexpr (WhileWhile) {
            if (ray_index >= 0 &&
                !afra_ww_round<AnyHit>(c, ln, lt, r.ray, r.bpre, r.tpre, r.hit, entered, leaf0, leaf1, up)) {
                store_hit(p.hits, ray_index, r.hit);
                ray_index = -1;
            }
            // the vote on a refill is at the loop head
        } else {
            // Node steps until too few lanes are left (all of them once nothing is left to fetch).
            for (;;) {
                if (ray_index >= 0 && !stackless_afra_step<AnyHit>(c, ln, lt, r.ray, r.bpre, r.tpre, r.hit)) {
                    store_hit(p.hits, ray_index, r.hit);
                    ray_index = -1;
                }
                const int live = __popc(__ballot_sync(kFull, ray_index >= 0));
                if (live == 0 || (!exhausted && live < kFetchThreshold)) break;
            }
        }
    }
}

using KernelFn = void (*)(KParams);

// The four kernels: one thread per ray or dynamic fetch, step loop or while-while (which
// carries the 4-entry flag cache, see above). Tag<Bits> is what warp::launch_chunked takes.
template <bool DynamicFetch, bool WhileWhile>
struct Shape {
    static constexpr const char* name = DynamicFetch ? (WhileWhile ? "stackless_afra_ww_df" : "stackless_afra_df")
                                                     : (WhileWhile ? "stackless_afra_ww" : "stackless_afra");
    static constexpr int cached = WhileWhile ? 4 : 2;
    template <class Bits>
    struct Tag {
        static constexpr const char* name = Shape::name;
        static constexpr bool persistent = DynamicFetch;
        template <bool A>
        static constexpr KernelFn kernel = DynamicFetch ? stackless_afra_df_kernel<A, Bits, WhileWhile, cached>
                                                        : stackless_afra_kernel<A, Bits, WhileWhile, cached>;
    };
};

// The narrowest bitstack for the tree's depth.
template <class S>
TraceLaunch launch(const TraceArgs& a) {
    const auto make = binary_params(a);
    const int edges = afra_edges_needed(a.bvh.depth);
    if (edges <= BitStack64::capacity) return warp::launch_chunked<typename S::template Tag<BitStack64>>(a, make);
    if (edges <= BitStack128::capacity) return warp::launch_chunked<typename S::template Tag<BitStack128>>(a, make);
    throw Error("BVH depth " + std::to_string(a.bvh.depth) + " exceeds " + S::name + "'s limit of " +
                std::to_string(BitStack128::capacity + 2) + "; use a Hapala stackless kernel");
}

}  // namespace

void register_afra_kernels(KernelList& out) {
    out.push_back({Shape<false, false>::name, launch<Shape<false, false>>, false, false});
    out.push_back({Shape<true, false>::name, launch<Shape<true, false>>, false, false});
    out.push_back({Shape<false, true>::name, launch<Shape<false, true>>, false, false});
    out.push_back({Shape<true, true>::name, launch<Shape<true, true>>, false, false});
}

}  // namespace grove::cuda
