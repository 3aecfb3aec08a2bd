// The simplest kernels: one thread per ray running the core's per-ray bodies unchanged.
// They are the baselines the warp-level kernels are measured against.
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

template <bool AnyHit, bool Stackless>
__global__ void __launch_bounds__(128) core_kernel(BvhView bvh, const Ray* rays, Hit* hits, int64_t n) {
    const LdgNodeLoader ln{bvh.nodes};
    const LdgTriLoader lt{bvh.tris};
    GROVE_GRID_STRIDE(i, n) {
        const Ray r = load_ray(rays, i);
        const Hit h = Stackless ? trace_stackless<AnyHit>(ln, lt, r) : trace_stack<AnyHit>(ln, lt, r);
        store_hit(hits, i, h);
    }
}

template <bool Stackless>
TraceLaunch launch(const TraceArgs& a) {
    static warp::LaunchCache cache[2];
    const auto k = a.any_hit ? core_kernel<true, Stackless> : core_kernel<false, Stackless>;
    const warp::LaunchCache& c = warp::launch_config(k, cache[a.any_hit ? 1 : 0], a, 128);
    const int grid = grid_for(a.n, c.block);
    k<<<grid, c.block, 0, a.stream>>>(a.bvh, a.rays, a.hits, a.n);
    GROVE_CUDA_CHECK_LAUNCH("core_kernel");
    return {c.block, grid, "", c.blocks_per_sm, c.registers, c.local_bytes, 0};
}

}  // namespace

void register_core_kernels(KernelList& out) {
    out.push_back({"core_stack", launch<false>, true, false});
    out.push_back({"core_stackless", launch<true>, false, false});
}
}  // namespace grove::cuda
