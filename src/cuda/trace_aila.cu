// Aila & Laine 2009 ("Understanding the Efficiency of Ray Traversal on GPUs") and the 2012
// Kepler/Fermi update: the while-while stack kernels.
//
//   aila_while_while    one thread per ray; outer loop until the stack is empty, inner loop
//                       over inner nodes until a leaf is found, then the leaves.
//   aila_speculative    while-while with speculative traversal: a found leaf is postponed and
//                       the lane keeps traversing until every lane of the warp has a leaf.
//   aila_persistent     persistent threads (grid = SMs x resident blocks) fetching warp
//                       batches of 32 rays from a global counter, speculative body.
//   aila_dynamic_fetch  persistent + dynamic fetch: when fewer than kFetchThreshold lanes still
//                       hold a ray, the empty lanes fetch new rays.
//   aila_persistent_ww  persistent warps, plain while-while body (no speculation).
//   aila_dynamic_fetch_ww  dynamic fetch between while-while passes, no speculation.
//   aila_ww_steal       while-while where lanes whose ray is done take stack entries of the
//                       warp's busy lanes (grove's, for the long warps of a launch's tail).
//
// All: nearest child first (entry distances from the shared test_children), both children
// tested per step, the stack in local memory with a sentinel at the bottom.
//
// ---- What the 2009/2012 code relied on that is wrong under Volta+ independent thread
// scheduling (ITS), and what is done here instead ----
//  * Implicit warp-synchronous execution: the original assumed the lanes of a warp run in
//    lock step and that the lanes "active" at a vote are exactly the lanes still in a loop.
//    Under ITS diverged lanes need not reconverge at any point, so `__any(searchingLeaf)` or
//    `__popc(__ballot(true))` (the dynamic-fetch test) may see an arbitrary subset of the warp.
//    Here every warp-level loop is warp-uniform: all 32 lanes execute every iteration (lanes
//    with nothing to do are predicated off), the loop exits only on a vote result that every
//    lane sees, and each vote has an explicit predicate ("my node is inner and I have no
//    leaf", "I hold a ray"). So the participating set is always the full warp and every
//    *_sync uses kFull. __activemask() is never used: it reports the lanes that happen to be
//    converged, not the lanes that take part, and would be wrong here.
//  * Non-_sync votes and shuffles (`__any`, `__all`, `__ballot`, `__shfl`): deprecated in CUDA 9
//    and not available when compiling for sm_70+; only the *_sync forms with a real mask.
//  * Volatile shared-memory broadcasts (the dynamic-fetch `volatile int& rayBase =
//    nextRayArray[threadIdx.y]` written by one lane and read by the others without a barrier):
//    a data race under ITS. The batch base is broadcast with __shfl_sync(kFull, ..., 0) from
//    lane 0, which did the atomicAdd. No shared memory is used at all, so no __syncwarp is
//    needed.
//  * Legacy texture references (`texture<float4, 1>` + tex1Dfetch on them), removed in CUDA
//    12: these kernels read nodes and triangles with __ldg (the texture variants live in
//    trace_hapala.cu and use texture objects).
//  * Per-lane `break` out of the persistent loop (`if (rayidx >= numRays) break;`): lanes left
//    the loop individually while the rest kept voting. Here the exit is a warp-uniform
//    decision (the shuffled batch base, or a vote), so no lane waits at a *_sync for a lane
//    that has left.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

using warp::fetch_batch;
using warp::lane_id;

constexpr unsigned kFull = warp::full_mask;
constexpr int kFetchThreshold = warp::fetch_threshold;
constexpr int32_t kSentinel = done_ref;                  // bottom of the stack / terminated
constexpr int kStackEntries = traversal_stack_size + 1;  // + the sentinel slot

using KParams = BinaryParams;

// -DGROVE_WARP_CLOCKS=1 (a diagnostic build only, the device variant wclk): aila_while_while,
// aila_ww_steal and aila_persistent_ww record each warp batch's start and end (%globaltimer, ns) and SM, and the
// launcher writes them to $GROVE_WARP_CLOCKS_OUT/NAME-SEQ.bin after each launch (synchronising):
// where does a 786K-ray primary launch spend its time, in its tail or in every warp?
#ifndef GROVE_WARP_CLOCKS
#define GROVE_WARP_CLOCKS 0
#endif
#if GROVE_WARP_CLOCKS
struct WarpClock {
    unsigned long long t0, t1;
    int sm, rays;
};
__device__ WarpClock* g_warp_clocks = nullptr;
__device__ __forceinline__ int sm_id() {
    int s;
    asm volatile("mov.u32 %0, %%smid;" : "=r"(s));
    return s;
}
// Called by all 32 lanes of the warp at a batch's end, with the start lane 0 took.
__device__ __forceinline__ void record_batch(int base, unsigned long long t0, int n) {
    __syncwarp();
    if (lane_id() == 0) g_warp_clocks[base / 32] = {t0, globaltimer_ns(), sm_id(), min(32, n - base)};
}
#endif

// On by default (measured 1.5-6% faster on an H100 with the other two forms, 2026-12-14);
// -DGROVE_BRANCHLESS_STEP=0 builds the branching step.
#ifndef GROVE_BRANCHLESS_STEP
#define GROVE_BRANCHLESS_STEP 1
#endif

// One inner-node step: test both children against [tmin, hit.t]; continue with the nearer
// hit child and push the farther one when both are hit; pop when neither is.
// The stack: stack[0] = kSentinel, sp indexes the top.
template <class NodeLoader>
__device__ __forceinline__ void inner_step(int32_t& node, int32_t* stack, int& sp, const NodeLoader& ln,
                                           const RayState& s) {
    const BvhNode n = ln(node);
#if GROVE_BRANCHLESS_STEP
    // Without a branch on the mask, the child links load with the boxes (ptxas would sink
    // their load into the branch, an L1 round trip more in each step's dependency chain).
    // The two hits as predicates, not a mask: fewer instructions for the choice.
    float t0, t1;
    const bool h0 = ray_box(s.bpre, n.c0_lo_x, n.c0_hi_x, n.c0_lo_y, n.c0_hi_y, n.c0_lo_z, n.c0_hi_z, s.ray.tmin,
                            s.hit.t, t0);
    const bool h1 = ray_box(s.bpre, n.c1_lo_x, n.c1_hi_x, n.c1_lo_y, n.c1_hi_y, n.c1_lo_z, n.c1_hi_z, s.ray.tmin,
                            s.hit.t, t1);
    // A missed child's distance as +inf, so one compare orders the hit ones (ties: child 0
    // first, as trace_stack) and a miss never comes first. It differs from the mask's choice only
    // for a child hit at an entry of +inf (tmax +inf and every slab overflowing), where no finite
    // triangle hit can lie.
    const bool near1 = (h1 ? t1 : INFINITY) < (h0 ? t0 : INFINITY);
    const int32_t popped = stack[sp];
    if (h0 && h1) stack[++sp] = near1 ? n.child[0] : n.child[1];
    const bool none = !h0 && !h1;
    sp -= none;
    node = none ? popped : (near1 ? n.child[1] : n.child[0]);
#else
    float t0, t1;
    const int mask = test_children(n, s.bpre, s.ray.tmin, s.hit.t, t0, t1);
    if (mask == 0) {
        node = stack[sp--];
        return;
    }
    const bool near1 = mask == 2 || (mask == 3 && t1 < t0);  // ties: child 0 first, as trace_stack
    node = near1 ? n.child[1] : n.child[0];
    if (mask == 3) stack[++sp] = near1 ? n.child[0] : n.child[1];
#endif
}

// One outer iteration of the speculative while-while body for the whole warp (all 32 lanes
// must call it together). leaf >= 0 means "no postponed leaf".
template <bool AnyHit, class NodeLoader, class TriLoader>
__device__ __forceinline__ void speculative_iteration(int32_t& node, int32_t& leaf, int32_t* stack, int& sp,
                                                      const NodeLoader& ln, const TriLoader& lt, RayState& s) {
    // Inner loop, warp-uniform: lanes whose node is not inner sit it out (predicated).
    for (;;) {
        if (is_inner_ref(node)) {
            inner_step(node, stack, sp, ln, s);
            // First leaf: postpone it and keep traversing (speculatively, with the old hit.t).
            if (node < 0 && leaf >= 0) {
                leaf = node;
                node = stack[sp--];
            }
        }
        // Continue while some lane is still searching for its first leaf. A lane that holds
        // a postponed leaf and whose node is a second leaf (or the sentinel) just waits.
        if (!__any_sync(kFull, is_inner_ref(node) && leaf >= 0)) break;
    }
    // Leaf loop: per lane, no warp operations (divergence is harmless here).
    while (leaf < 0) {
        if (intersect_leaf<AnyHit>(leaf, lt, s.ray, s.tpre, s.hit) && AnyHit) {
            node = kSentinel;
            leaf = 0;
            break;
        }
        leaf = node;                         // a second leaf, or "none" (>= 0)
        if (node < 0) node = stack[sp--];    // it was a leaf: move on
    }
}



// ---- kernels ----

// One pass of the while-while body for one lane (no warp operations): inner nodes until a
// leaf (or the sentinel), then leaves until an inner node (or the sentinel).
template <bool AnyHit, class NodeLoader, class TriLoader>
__device__ __forceinline__ void while_while_pass(int32_t& node, int32_t* stack, int& sp, const NodeLoader& ln,
                                                 const TriLoader& lt, RayState& s) {
    while (is_inner_ref(node)) inner_step(node, stack, sp, ln, s);
    while (node < 0) {
        if (intersect_leaf<AnyHit>(node, lt, s.ray, s.tpre, s.hit) && AnyHit) {
            node = kSentinel;
            break;
        }
        node = stack[sp--];
    }
}

// Ray i, start to end, in the while-while shape (one lane, no warp operations).
template <bool AnyHit, class NodeLoader, class TriLoader>
__device__ __forceinline__ void while_while_ray(const KParams& p, int i, int32_t* stack, const NodeLoader& ln,
                                                const TriLoader& lt) {
    RayState s;
    init_ray(s, load_ray(p.rays, i));
    int32_t node = 0;
    int sp = 0;
    while (node != kSentinel) while_while_pass<AnyHit>(node, stack, sp, ln, lt, s);
    store_hit(p.hits, i, s.hit);
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS aila_while_while_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    int32_t stack[kStackEntries];
    stack[0] = kSentinel;
    const int stride = gridDim.x * blockDim.x;
#if GROVE_WARP_CLOCKS
    // Warp-uniform loop over the warp's batches (stride is a multiple of 32).
    for (int base = (blockIdx.x * blockDim.x + threadIdx.x) & ~31; base < p.n; base += stride) {
        const unsigned long long t0 = globaltimer_ns();
        const int i = base + lane_id();
        if (i < p.n) while_while_ray<AnyHit>(p, i, stack, ln, lt);
        record_batch(base, t0, p.n);
    }
#else
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride) while_while_ray<AnyHit>(p, i, stack, ln, lt);
#endif
}

// Speculative traversal of one warp batch [base, base + 32): all 32 lanes call it.
template <bool AnyHit, class NodeLoader, class TriLoader>
__device__ __forceinline__ void speculative_batch(const KParams& p, int base, int32_t* stack, const NodeLoader& ln,
                                                  const TriLoader& lt) {
    const int i = base + lane_id();
    const bool valid = i < p.n;
    RayState s;
    init_ray(s, load_ray(p.rays, valid ? i : p.n - 1));  // invalid lanes load a valid ray, unused
    int32_t node = valid ? 0 : kSentinel, leaf = 0;
    int sp = 0;
    while (__any_sync(kFull, node != kSentinel)) speculative_iteration<AnyHit>(node, leaf, stack, sp, ln, lt, s);
    if (valid) store_hit(p.hits, i, s.hit);
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS aila_speculative_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    int32_t stack[kStackEntries];
    stack[0] = kSentinel;
    // Warp-strided batches: base is the same in all lanes, so the loop is warp-uniform.
    const int warp = (blockIdx.x * blockDim.x + threadIdx.x) >> 5;
    const int stride = (gridDim.x * blockDim.x) & ~31;
    for (int base = warp * 32; base < p.n; base += stride) speculative_batch<AnyHit>(p, base, stack, ln, lt);
}

// Persistent warps fetching batches of 32 rays from the counter. Speculative: Aila & Laine's
// body (aila_persistent); else the plain while-while body (aila_persistent_ww: no block holds its
// SM slot for its slowest warp, no launch tail, no speculation).
// GROVE_PERSISTENT_BATCHES=K (default 1): a fetch takes K consecutive batches, traced one after
// the other by the warp, so that neighbouring 8x4 tiles share the SM's L1 as they do in a block of
// the non-persistent kernels (the device variant pb4; the H200 traced aila_persistent_ww 4-11%
// below aila_while_while with K = 1, 2026-12-24).
#ifndef GROVE_PERSISTENT_BATCHES
#define GROVE_PERSISTENT_BATCHES 1
#endif
constexpr int kPersistentBatches = GROVE_PERSISTENT_BATCHES;
static_assert(kPersistentBatches >= 1 && kPersistentBatches <= 64, "GROVE_PERSISTENT_BATCHES: 1..64");

template <bool AnyHit, bool Speculative>
__global__ void GROVE_TRACE_BOUNDS aila_persistent_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    int32_t stack[kStackEntries];
    stack[0] = kSentinel;
    for (;;) {
        const int first = fetch_batch(p.counter, 32 * kPersistentBatches);
        if (first >= p.n) break;  // warp-uniform: first came from one shuffle
#pragma unroll 1
        for (int k = 0; k < kPersistentBatches; ++k) {
            const int base = first + 32 * k;
            if (base >= p.n) break;  // warp-uniform
            if constexpr (Speculative) {
                speculative_batch<AnyHit>(p, base, stack, ln, lt);
            } else {
#if GROVE_WARP_CLOCKS
                const unsigned long long t0 = globaltimer_ns();
#endif
                const int i = base + lane_id();
                if (i < p.n) while_while_ray<AnyHit>(p, i, stack, ln, lt);
#if GROVE_WARP_CLOCKS
                record_batch(base, t0, p.n);
#endif
            }
        }
    }
}

// Dynamic fetch: at the loop head (warp-uniform, where every lane meets the votes) the empty
// lanes refill once fewer than kFetchThreshold lanes hold a ray. Speculative: one speculative
// iteration per round (aila_dynamic_fetch); else one while-while pass per lane, each lane on its
// own inside it (aila_dynamic_fetch_ww).
template <bool AnyHit, bool Speculative>
__global__ void GROVE_TRACE_BOUNDS aila_dynamic_fetch_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    int32_t stack[kStackEntries];
    stack[0] = kSentinel;
    RayState s{};
    int ray_index = -1;  // the lane's ray, -1 = none
    int32_t node = kSentinel, leaf = 0;
    int sp = 0;
    bool exhausted = false;  // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, kFetchThreshold, ray_index, exhausted)) {
            init_ray(s, load_ray(p.rays, ray_index));
            node = 0;
            leaf = 0;
            sp = 0;
        }
        // Ends once no lane holds a ray; then the counter has passed n (an empty warp that
        // is not exhausted always fetches, and lane 0 gets a ray unless base >= n).
        if (!__any_sync(kFull, ray_index >= 0)) break;
        if constexpr (Speculative) {
            speculative_iteration<AnyHit>(node, leaf, stack, sp, ln, lt, s);  // all lanes: it votes
        } else if (ray_index >= 0) {
            while_while_pass<AnyHit>(node, stack, sp, ln, lt, s);
        }
        if (ray_index >= 0 && node == kSentinel) {
            store_hit(p.hits, ray_index, s.hit);
            ray_index = -1;
        }
    }
}

// aila_ww_steal: the while-while body, where a lane whose ray is done takes the next stack
// entry of a busy lane of its warp (the one the donor would pop next) and traverses that
// subtree for the donor's ray. Not from Aila & Laine: grove's answer to the primary-ray tail
// that the warp clocks showed (2026-12-24, H200, conference view 0 in 8x4 tiles: the longest warp
// ran 10x the median, 117 us of the launch's 141, while most lanes of it had finished; the
// CPU's grove_warp_model --hot names the same warps and prices them 15-40% cheaper with stealing).
// At each pass boundary (warp-uniform): lanes fold their hits into the ray's owner lane (the
// lane that loaded it) and cull at the ray's nearest t; a finished lane with no busy helper
// stores its ray's hit and may then take work. Helpers cull at the donor's t when they take the
// entry and at the ray's t at each later boundary, so they test nothing the owner would have
// culled at that time. Ties at one t go to the smaller primitive, as everywhere (intersect_tri).
__device__ __forceinline__ unsigned ordered_key(float t) {
    const unsigned b = __float_as_uint(t);
    return (b & 0x80000000u) ? ~b : (b | 0x80000000u);  // unsigned order = float order
}

// Folds each helped ray's hits into its owner lane. All 32 lanes call it; `groups` (warp-uniform)
// has a bit for each owner that some other lane works for. One pass per such ray, with full-warp
// reductions: a reduction over per-lane group masks would run once per distinct mask.
template <bool AnyHit>
__device__ __forceinline__ void steal_merge(RayState& s, int32_t& node, int owner, unsigned groups) {
    const int lane = lane_id();
    const unsigned key = ordered_key(s.hit.t);
    for (; groups; groups &= groups - 1u) {
        const int o = __ffs(groups) - 1;
        const bool in = owner == o;
        const unsigned best = __reduce_min_sync(kFull, in ? key : ~0u);
        const bool at_best = in && s.hit.prim >= 0 && key == best;
        const unsigned prim = __reduce_min_sync(kFull, at_best ? static_cast<unsigned>(s.hit.prim) : ~0u);
        if (prim == ~0u) continue;  // no hit on this ray yet (warp-uniform)
        const int src = __ffs(__ballot_sync(kFull, at_best && static_cast<unsigned>(s.hit.prim) == prim)) - 1;
        const float t = __shfl_sync(kFull, s.hit.t, src);
        const float u = __shfl_sync(kFull, s.hit.u, src), v = __shfl_sync(kFull, s.hit.v, src);
        if (in) {
            if (lane == o) {
                s.hit = {t, static_cast<int32_t>(prim), u, v};
            } else {
                s.hit.t = t;  // the owner holds the hit; cull at it
                s.hit.prim = -1;
            }
            if (AnyHit) node = kSentinel;  // the ray has a hit: every lane on it stops
        }
    }
}

// 64 registers, 8 blocks of 128 per SM (ptxas, sm_90); -DGROVE_STEAL_MIN_BLOCKS=9 asks for the
// while-while kernel's 9 at 56 registers (36-44 bytes spilled), the device variant st9.
#ifndef GROVE_STEAL_MIN_BLOCKS
#define GROVE_STEAL_MIN_BLOCKS 8
#endif
// A bit for each lane whose ray another lane works on (or holds results for). All 32 lanes call it.
__device__ __forceinline__ unsigned helped_owners(int owner) {
    return __reduce_or_sync(kFull, owner != lane_id() ? 1u << owner : 0u);
}

template <bool AnyHit>
__global__ void __launch_bounds__(warp::max_block, GROVE_STEAL_MIN_BLOCKS) aila_ww_steal_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    int32_t stack[kStackEntries];
    stack[0] = kSentinel;
    const int lane = lane_id();
    const int stride = (gridDim.x * blockDim.x) & ~31;
    for (int base = (blockIdx.x * blockDim.x + threadIdx.x) & ~31; base < p.n; base += stride) {  // warp-uniform
#if GROVE_WARP_CLOCKS
        const unsigned long long t0 = globaltimer_ns();
#endif
        const int i = base + lane;
        bool pending = i < p.n;  // this lane's ray: its hit not yet stored
        RayState s;
        init_ray(s, load_ray(p.rays, pending ? i : p.n - 1));
        int32_t node = pending ? 0 : kSentinel;
        int sp = 0, owner = lane;
        unsigned helped = 0;  // warp-uniform: a bit for each lane whose ray another lane works on (or has)
        for (;;) {
            if (helped) {
                // Merge only the rays a helper has finished for (its lane is then free again;
                // merging every helped ray at every boundary, commit 5ecf0e9, made the longest
                // warps longer); between merges a helper culls at its owner's t, one shuffle.
                const bool fin = node == kSentinel && owner != lane;
                const unsigned merge = __reduce_or_sync(kFull, fin ? 1u << owner : 0u);
                if (merge) {
                    steal_merge<AnyHit>(s, node, owner, merge);
                    if (node == kSentinel) owner = lane;  // its work is folded into the owner
                    helped = helped_owners(owner);
                }
                const float to = __shfl_sync(kFull, s.hit.t, owner);
                const bool owner_hit = __shfl_sync(kFull, s.hit.prim, owner) >= 0;
                if (owner != lane && node != kSentinel) {
                    if (to < s.hit.t) {
                        s.hit.t = to;  // the owner's hit is nearer: cull at it
                        s.hit.prim = -1;
                    }
                    if (AnyHit && owner_hit) node = kSentinel;  // the ray has a hit
                }
            }
            const bool done = node == kSentinel;
            const bool free_lane = done && !((helped >> lane) & 1u);
            if (pending && free_lane) {
                store_hit(p.hits, i, s.hit);
                pending = false;
            }
            // A lane still pending waits for helpers: busy ones, or ones done since the merge (a
            // helper stopped by its owner's any hit), which the next boundary folds in.
            if (!__any_sync(kFull, !done || pending)) break;
            const unsigned donors = __ballot_sync(kFull, !done && sp > 0);
            const unsigned takers = __ballot_sync(kFull, free_lane);
            if (donors && takers) {
                // The k-th taker (in lane order) takes from the k-th donor.
                const unsigned below = (1u << lane) - 1u;
                const int n = min(__popc(donors), __popc(takers));
                const int rank = __popc(takers & below);
                const bool take = free_lane && rank < n;
                const bool give = ((donors >> lane) & 1u) && __popc(donors & below) < n;
                unsigned m = donors;
                for (int k = 0; take && k < rank; ++k) m &= m - 1u;
                const int src = take ? __ffs(m) - 1 : lane;
                const int32_t top = sp > 0 ? stack[sp] : kSentinel;  // finished lanes' sp may be -1
                Ray r;
                r.org.x = __shfl_sync(kFull, s.ray.org.x, src);
                r.org.y = __shfl_sync(kFull, s.ray.org.y, src);
                r.org.z = __shfl_sync(kFull, s.ray.org.z, src);
                r.tmin = __shfl_sync(kFull, s.ray.tmin, src);
                r.dir.x = __shfl_sync(kFull, s.ray.dir.x, src);
                r.dir.y = __shfl_sync(kFull, s.ray.dir.y, src);
                r.dir.z = __shfl_sync(kFull, s.ray.dir.z, src);
                r.tmax = __shfl_sync(kFull, s.hit.t, src);
                const int32_t entry = __shfl_sync(kFull, top, src);
                const int new_owner = __shfl_sync(kFull, owner, src);
                if (give) --sp;
                if (take) {
                    init_ray(s, r);
                    node = entry;
                    sp = 0;
                    owner = new_owner;
                }
                helped = helped_owners(owner);
            }
            if (node != kSentinel) while_while_pass<AnyHit>(node, stack, sp, ln, lt, s);
        }
#if GROVE_WARP_CLOCKS
        record_batch(base, t0, p.n);
#endif
    }
}

// ---- launchers ----

using KernelFn = void (*)(KParams);

template <class Tag>
TraceLaunch launch(const TraceArgs& a) {
#if GROVE_WARP_CLOCKS
    if (a.n > warp::chunk_rays) throw Error("GROVE_WARP_CLOCKS: one chunk of rays at most");
    const int batches = static_cast<int>((a.n + 31) / 32);
    static DeviceBuffer buf;
    buf.reserve(sizeof(WarpClock) * batches);
    GROVE_CUDA_CHECK(cudaMemsetAsync(buf.data(), 0, sizeof(WarpClock) * batches, a.stream));
    WarpClock* ptr = buf.as<WarpClock>();
    GROVE_CUDA_CHECK(cudaMemcpyToSymbolAsync(g_warp_clocks, &ptr, sizeof(ptr), 0, cudaMemcpyHostToDevice, a.stream));
    const TraceLaunch l = warp::launch_chunked<Tag>(a, binary_params(a));
    std::vector<WarpClock> host(batches);
    GROVE_CUDA_CHECK(cudaMemcpyAsync(host.data(), ptr, sizeof(WarpClock) * batches, cudaMemcpyDeviceToHost, a.stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(a.stream));
    static int seq = 0;
    if (const char* dir = std::getenv("GROVE_WARP_CLOCKS_OUT")) {
        const std::string path = std::string(dir) + "/" + Tag::name + "-" + std::to_string(seq++) + ".bin";
        if (FILE* f = std::fopen(path.c_str(), "wb")) {
            std::fwrite(host.data(), sizeof(WarpClock), host.size(), f);
            std::fclose(f);
        }
    }
    return l;
#else
    return warp::launch_chunked<Tag>(a, binary_params(a));
#endif
}

struct WhileWhile {
    static constexpr const char* name = "aila_while_while";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = aila_while_while_kernel<A>;
};
struct Speculative {
    static constexpr const char* name = "aila_speculative";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = aila_speculative_kernel<A>;
};
struct Persistent {
    static constexpr const char* name = "aila_persistent";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = aila_persistent_kernel<A, true>;
};
struct PersistentWw {
    static constexpr const char* name = "aila_persistent_ww";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = aila_persistent_kernel<A, false>;
};
struct DynamicFetchWw {
    static constexpr const char* name = "aila_dynamic_fetch_ww";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = aila_dynamic_fetch_kernel<A, false>;
};
struct WwSteal {
    static constexpr const char* name = "aila_ww_steal";
    static constexpr bool persistent = false;
    static constexpr int min_blocks = GROVE_STEAL_MIN_BLOCKS;
    template <bool A>
    static constexpr KernelFn kernel = aila_ww_steal_kernel<A>;
};
struct DynamicFetch {
    static constexpr const char* name = "aila_dynamic_fetch";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = aila_dynamic_fetch_kernel<A, true>;
};

}  // namespace

void register_aila_kernels(KernelList& out) {
    out.push_back({WhileWhile::name, launch<WhileWhile>, true, false});
    out.push_back({Speculative::name, launch<Speculative>, true, false});
    out.push_back({Persistent::name, launch<Persistent>, true, false});
    out.push_back({DynamicFetch::name, launch<DynamicFetch>, true, false});
    out.push_back({PersistentWw::name, launch<PersistentWw>, true, false});
    out.push_back({DynamicFetchWw::name, launch<DynamicFetchWw>, true, false});
    out.push_back({WwSteal::name, launch<WwSteal>, true, false});
}

}  // namespace grove::cuda
