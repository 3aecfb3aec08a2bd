// Hapala, Davidovic, Wald, Havran, Slusallek 2011 ("Efficient Stack-less BVH Traversal for Ray
// Tracing"): the stackless kernels, all on the core's stackless_step / StacklessCursor state
// machine (src/core/traverse.hpp), which is not duplicated here.
//
//   stackless_np      non-persistent, one thread per ray (grid-stride), the core body
//   stackless_p       persistent threads: warps fetch batches of 32 rays from a global counter
//   stackless_sp      speculative: a lane that finds a leaf postpones it and keeps stepping
//                     until every lane of the warp has a leaf (or is done); then all intersect
//   stackless_sp_p    speculative + persistent
//   stackless_sp_i    speculative + "I" = ray-Independent traversal order: the near child at a
//                     node is chosen from one per-warp direction sign per axis (the majority of
//                     the batch's ray directions, by __ballot_sync, computed once per batch),
//                     so all lanes walk the tree in the same order. Still exact: the order
//                     only changes how early the far subtrees are culled, never which
//                     triangles within [tmin, hit.t] are tested.
//   stackless_df      persistent + dynamic fetch (speculative body)
//   stackless_sp_tex  speculative, nodes and triangles through texture objects
//   stackless_sp_te   speculative, nodes through __ldg, triangles through a texture object
//
// The ray-independent order reuses stackless_step unchanged: stackless_step reads the ray only
// for ray.tmin (box test) and ray.dir (near_child's sign test on the split axis), so it is given
// an "order ray" whose direction is the warp's sign vector (+-1 per axis) and whose tmin is the
// real one; the box test itself uses the real ray's RayBoxPre. Ascending (from_child) evaluates
// near_child with the same order ray, so descent and ascent stay consistent.
//
// ---- What the 2011 code relied on that is wrong under Volta+ independent thread scheduling
// (ITS), and what is done here instead ----
//  * Implicit warp-synchronous execution: the speculative ("SP") variant voted with
//    `__all(leafFound || done)` over the lanes that happened to be active, assuming diverged
//    lanes reconverge before the vote and that finished lanes are masked off. Under ITS the lanes
//    present at a vote are whatever subset the scheduler converged. Here every warp-level loop is
//    warp-uniform: all 32 lanes execute each iteration (idle lanes are predicated off) and leave
//    only on a vote result all of them see; votes take explicit predicates ("still searching for
//    a first leaf", "not done", "holds a ray"), so the participating set is the full warp and
//    every *_sync uses kFull. __activemask() is never used (it reports converged lanes, not the
//    lanes that take part).
//  * Non-_sync intrinsics (`__all`, `__any`, `__ballot`): deprecated in CUDA 9 and not available
//    when compiling for sm_70+; only the *_sync forms with a real mask are used.
//  * Volatile shared-memory tricks (per-warp ray-batch base in `volatile` shared memory written
//    by one lane, read by the others without a barrier): a race under ITS. The base is broadcast
//    with __shfl_sync from lane 0, which did the atomicAdd; no shared memory is used.
//  * Legacy texture references (`texture<float4, 1, cudaReadModeElementType>` bound with
//    cudaBindTexture), removed in CUDA 12: the T / TE variants take cudaTextureObject_t
//    (TexNodeLoader / TexTriLoader, objects created by trace.cu).
//  * Per-lane exits from persistent loops: here the warp leaves on a shuffled batch base or a
//    vote, so no lane waits at a *_sync for a lane that already left.
#include <algorithm>
#include <cstdint>

#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

using warp::fetch_batch;
using warp::lane_id;

constexpr unsigned kFull = warp::full_mask;
constexpr int kFetchThreshold = warp::fetch_threshold;
constexpr int32_t kDone = 3;         
struct KParams {
    BvhView bvh;
    const Ray* rays;
    Hit* hits;
    int n;
    int* counter;
    cudaTextureObject_t node_tex;
    cudaTextureObject_t tri_tex;
};

// Where nodes and triangles are read from.
enum class Src { ldg, tex };

template <Src S>
struct NodeLoaderOf;
template <>
struct NodeLoaderOf<Src::ldg> {
    static __device__ __forceinline__ LdgNodeLoader make(const KParams& p) { return {p.bvh.nodes}; }
};
template <>
struct NodeLoaderOf<Src::tex> {
    static __device__ __forceinline__ TexNodeLoader make(const KParams& p) { return {p.node_tex}; }
};
template <Src S>
struct TriLoaderOf;
template <>
struct TriLoaderOf<Src::ldg> {
    static __device__ __forceinline__ LdgTriLoader make(const KParams& p) { return {p.bvh.tris}; }
};
template <>
struct TriLoaderOf<Src::tex> {
    static __device__ __forceinline__ TexTriLoader make(const KParams& p) { return {p.tri_tex}; }
};



// Per-lane state of the speculative kernels. `order` is the ray given to stackless_step: the
// ray itself, or (ray-independent order) the ray with its direction replaced by the warp's
// sign vector. Only order.tmin and order.dir are read through it.
struct LaneState {
    Ray ray;
    Ray order;
    RayBoxPre bpre;
    RayTriPre tpre;
    Hit hit;
    StacklessCursor c;
};

template <bool Ordered>
__device__ __forceinline__ void init_lane(LaneState& s, const Ray& r, bool active) {
    s.ray = r;
    if (!Ordered) s.order = r;
    s.bpre = make_ray_box_pre(r);
    s.tpre = make_ray_tri_pre(r);
    s.hit = miss_hit(r);
    s.c = StacklessCursor{};
    if (!active) s.c.from = kDone;
}

// The warp's common direction signs: per axis +1 when at least half of the batch's valid rays
// have a non-negative direction component, else -1. All 32 lanes call it together.
__device__ __forceinline__ Vec3 warp_order_dir(const Ray& r, bool valid) {
    const int nv = __popc(__ballot_sync(kFull, valid));
    const int px = __popc(__ballot_sync(kFull, valid && r.dir.x >= 0.0f));
    const int py = __popc(__ballot_sync(kFull, valid && r.dir.y >= 0.0f));
    const int pz = __popc(__ballot_sync(kFull, valid && r.dir.z >= 0.0f));
    return {2 * px >= nv ? 1.0f : -1.0f, 2 * py >= nv ? 1.0f : -1.0f, 2 * pz >= nv ? 1.0f : -1.0f};
}

// One speculative round for the whole warp (all 32 lanes call it together): step until every
// lane that is not done holds a first leaf; a lane with a postponed leaf keeps stepping
// (speculatively, with its old hit.t) until it finds a second one or is done. Then each lane
// intersects its leaves (no warp operations there, divergence is harmless).
template <bool AnyHit, class NodeLoader, class TriLoader>
__device__ __forceinline__ void speculative_round(LaneState& s, const NodeLoader& ln, const TriLoader& lt) {
    int32_t leaf1 = 0, leaf2 = 0;  // 0 = none (leaf references are negative)
    for (;;) {
        if (s.c.from != kDone && leaf2 == 0) {
            const int32_t r = stackless_step(s.c, ln, s.order, s.bpre, s.hit.t);
            if (r == stackless_done) {
                s.c.from = kDone;
            } else if (r < 0) {
                if (leaf1 == 0) leaf1 = r;
                else leaf2 = r;
            }
        }
        if (!__any_sync(kFull, s.c.from != kDone && leaf1 == 0)) break;
    }
    if (leaf1 < 0) {
        if (intersect_leaf<AnyHit>(leaf1, lt, s.ray, s.tpre, s.hit) && AnyHit) {
            s.c.from = kDone;
        } else if (leaf2 < 0 && intersect_leaf<AnyHit>(leaf2, lt, s.ray, s.tpre, s.hit) && AnyHit) {
            s.c.from = kDone;
        }
    }
}

// One warp batch [base, base + 32) through the speculative body; all 32 lanes call it.
template <bool AnyHit, bool Ordered, class NodeLoader, class TriLoader>
__device__ __forceinline__ void speculative_batch(const KParams& p, int base, const NodeLoader& ln,
                                                  const TriLoader& lt) {
    const int i = base + lane_id();
    const bool valid = i < p.n;
    LaneState s;
    init_lane<Ordered>(s, load_ray(p.rays, valid ? i : p.n - 1), valid);  // invalid lanes: a valid, unused ray
    if (Ordered) s.order = Ray{s.ray.org, s.ray.tmin, warp_order_dir(s.ray, valid), s.ray.tmax};
    while (__any_sync(kFull, s.c.from != kDone)) speculative_round<AnyHit>(s, ln, lt);
    if (valid) store_hit(p.hits, i, s.hit);
}

// ---- kernels ----

// NP: the core's per-ray stackless body, one thread per ray.
template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_np_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride)
        store_hit(p.hits, i, trace_stackless<AnyHit>(ln, lt, load_ray(p.rays, i)));
}

// P: persistent warps, per-lane core body; the warp fetches the next 32 when all are done.
template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_p_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    for (;;) {
        const int base = fetch_batch(p.counter);
        if (base >= p.n) break;  // warp-uniform
        const int i = base + lane_id();
        if (i < p.n) store_hit(p.hits, i, trace_stackless<AnyHit>(ln, lt, load_ray(p.rays, i)));
        // The lanes meet again at the next fetch's __shfl_sync(kFull).
    }
}

// SP / SP_I / SP_T / SP_TE (non-persistent, warp-strided batches) and SP_P (persistent).
template <bool AnyHit, bool Persistent, bool Ordered, Src NodeSrc, Src TriSrc>
__global__ void GROVE_TRACE_BOUNDS stackless_sp_kernel(KParams p) {
    const auto ln = NodeLoaderOf<NodeSrc>::make(p);
    const auto lt = TriLoaderOf<TriSrc>::make(p);
    if (Persistent) {
        for (;;) {
            const int base = fetch_batch(p.counter);
            if (base >= p.n) break;  // warp-uniform
            speculative_batch<AnyHit, Ordered>(p, base, ln, lt);
        }
    } else {
        const int warp = (blockIdx.x * blockDim.x + threadIdx.x) >> 5;
        const int stride = (gridDim.x * blockDim.x) & ~31;
        for (int base = warp * 32; base < p.n; base += stride)  // base is warp-uniform
            speculative_batch<AnyHit, Ordered>(p, base, ln, lt);
    }
}

// DF: persistent + dynamic fetch. After each speculative round, if fewer than kFetchThreshold
// lanes hold a ray, the empty lanes take new rays: one atomicAdd by lane 0 for their number,
// each empty lane's index = base + (empty lanes below it).
template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_df_kernel(KParams p) {
    const LdgNodeLoader ln{p.bvh.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    LaneState s{};
    s.c.from = kDone;
    int ray_index = -1;      // the lane's ray, -1 = none
    bool exhausted = false;  // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, kFetchThreshold, ray_index, exhausted))
            init_lane<false>(s, load_ray(p.rays, ray_index), true);
        // Ends once no lane holds a ray; the counter has then passed n (an empty warp that is
        // not exhausted always fetches, and lane 0 gets a ray unless base >= n).
        if (!__any_sync(kFull, ray_index >= 0)) break;
        speculative_round<AnyHit>(s, ln, lt);
        if (ray_index >= 0 && s.c.from == kDone) {
            store_hit(p.hits, ray_index, s.hit);
            ray_index = -1;
        }
    }
}

// ---- launchers ----

using KernelFn = void (*)(KParams);

template <class Tag>
TraceLaunch launch(const TraceArgs& a) {
    return warp::launch_chunked<Tag>(a, [&](int64_t off, int n, int* counter) {
        return KParams{a.bvh, a.rays + off, a.hits + off, n, counter, a.node_tex, a.tri_tex};
    });
}

struct Np {
    static constexpr const char* name = "stackless_np";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = stackless_np_kernel<A>;
};
struct P {
    static constexpr const char* name = "stackless_p";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = stackless_p_kernel<A>;
};
// stackless_sp_kernel<AnyHit, Persistent, Ordered, NodeSrc, TriSrc>
struct Sp {
    static constexpr const char* name = "stackless_sp";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = stackless_sp_kernel<A, false, false, Src::ldg, Src::ldg>;
};
struct SpP {
    static constexpr const char* name = "stackless_sp_p";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = stackless_sp_kernel<A, true, false, Src::ldg, Src::ldg>;
};
struct SpI {
    static constexpr const char* name = "stackless_sp_i";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = stackless_sp_kernel<A, false, true, Src::ldg, Src::ldg>;
};
struct Df {
    static constexpr const char* name = "stackless_df";
    static constexpr bool persistent = true;
    template <bool A> static constexpr KernelFn kernel = stackless_df_kernel<A>;
};
struct SpTex {
    static constexpr const char* name = "stackless_sp_tex";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = stackless_sp_kernel<A, false, false, Src::tex, Src::tex>;
};
struct SpTe {
    static constexpr const char* name = "stackless_sp_te";
    static constexpr bool persistent = false;
    template <bool A> static constexpr KernelFn kernel = stackless_sp_kernel<A, false, false, Src::ldg, Src::tex>;
};

template <class Tag>
KernelEntry entry(bool uses_textures) {
    return {Tag::name, launch<Tag>, false, uses_textures};
}

}  // namespace

void register_hapala_kernels(KernelList& out) {
    out.push_back(entry<Np>(false));
    out.push_back(entry<P>(false));
    out.push_back(entry<Sp>(false));
    out.push_back(entry<SpP>(false));
    out.push_back(entry<SpI>(false));
    out.push_back(entry<Df>(false));
    out.push_back(entry<SpTex>(true));
    out.push_back(entry<SpTe>(true));
}

}  // namespace grove::cuda
