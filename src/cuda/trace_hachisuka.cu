// The multiple threaded BVH's stackless walk (src/core/mtbvh.hpp) on the GPU: a ray's state is
// one entry index; a step is two 16-byte loads, one box test in the octant's plane order and a
// select of the next entry. No stack, no parent links, no bitstack.
//
//   stackless_hachisuka     one thread per ray.
//   stackless_hachisuka_df  the same with dynamic fetch: one pass (the walk to a hit leaf, its
//                           triangles) per lane per round, then the warp votes on a refill.
//
// Under ITS: the dynamic-fetch kernel votes over the full warp from warp-uniform control flow
// with an explicit predicate ("holds a ray"), as trace_binder.cu; no shared memory.
#include "src/core/mtbvh.hpp"
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

constexpr unsigned kFull = warp::full_mask;

using KParams = BinaryParams;

// Entries through the non-coherent path, as two 16-byte loads.
struct LdgMtbvhLoader {
    const MtbvhNode* nodes;
    __device__ __forceinline__ MtbvhNode operator()(int32_t i) const {
        const float4* p = reinterpret_cast<const float4*>(nodes + i);
        const float4 a = __ldg(p), b = __ldg(p + 1);
        MtbvhNode n;
        n.near_x = a.x; n.near_y = a.y; n.near_z = a.z; n.far_x = a.w;
        n.far_y = b.x; n.far_z = b.y; n.ref = __float_as_int(b.z); n.pad = 0;
        return n;
    }
};

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_hachisuka_kernel(KParams p) {
    const LdgMtbvhLoader ln{p.bvh.mt.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int stride = gridDim.x * blockDim.x;
    for (int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += stride)
        store_hit(p.hits, i, trace_stackless_hachisuka<AnyHit>(ln, p.bvh.mt.entry_count, lt, load_ray(p.rays, i)));
}

// Dynamic fetch (as stackless_binder_aila_df): one pass per lane per round, then the warp votes
// on a refill at the loop head (warp-uniform) once fewer than Aila's 20 lanes hold a ray.
template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_hachisuka_df_kernel(KParams p) {
    const LdgMtbvhLoader ln{p.bvh.mt.nodes};
    const LdgTriLoader lt{p.bvh.tris};
    const int32_t count = p.bvh.mt.entry_count;
    RayState r{};
    int32_t entry = done_ref;  // the walk's position in the ray's octant's tree
    int ray_index = -1;      // the lane's ray, -1 = none
    bool exhausted = false;  // warp-uniform: the counter has passed n
    for (;;) {
        if (warp::refill_below(p.counter, p.n, warp::fetch_threshold, ray_index, exhausted)) {
            init_ray(r, load_ray(p.rays, ray_index));
            entry = mtbvh_start(r.bpre, count);
        }
        if (!__any_sync(kFull, ray_index >= 0)) break;
        if (ray_index >= 0 && !mtbvh_pass<AnyHit>(ln, lt, entry, r.ray, r.bpre, r.tpre, r.hit)) {
            store_hit(p.hits, ray_index, r.hit);
            ray_index = -1;
        }
    }
}

using KernelFn = void (*)(KParams);

template <bool DynamicFetch>
struct Tag {
    static constexpr const char* name = DynamicFetch ? "stackless_hachisuka_df" : "stackless_hachisuka";
    static constexpr bool persistent = DynamicFetch;
    template <bool A>
    static constexpr KernelFn kernel = DynamicFetch ? stackless_hachisuka_df_kernel<A> : stackless_hachisuka_kernel<A>;
};

template <class T>
TraceLaunch launch(const TraceArgs& a) {
    return warp::launch_chunked<T>(a, binary_params(a));
}

}  // namespace

void register_hachisuka_kernels(KernelList& out) {
    for (const KernelEntry e : {KernelEntry{Tag<false>::name, launch<Tag<false>>, false, false},
                                KernelEntry{Tag<true>::name, launch<Tag<true>>, false, false}}) {
        KernelEntry k = e;
        k.needs_mtbvh = true;
        out.push_back(k);
    }
}

}  // namespace grove::cuda
