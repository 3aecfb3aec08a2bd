// The simplest kernels: one thread per ray running the core's per-ray bodies unchanged.
// They are the baselines the warp-level kernels are measured against.
#include "src/cuda/trace_common.cuh"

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
    const int block = 128;
    const int grid = grid_for(a.n, block);
    const auto k = a.any_hit ? core_kernel<true, Stackless> : core_kernel<false, Stackless>;
    k<<<grid, block, 0, a.stream>>>(a.bvh, a.rays, a.hits, a.n);
    GROVE_CUDA_CHECK_LAUNCH("core_kernel");
    cudaFuncAttributes attr{};
    GROVE_CUDA_CHECK(cudaFuncGetAttributes(&attr, k));
    int per_sm = 0;
    GROVE_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, k, block, 0));
    return {block, grid, "", per_sm, attr.numRegs, static_cast<int>(attr.localSizeBytes), 0};
}

}  // namespace

void register_core_kernels(KernelList& out) {
    out.push_back({"core_stack", launch<false>, true, false});
    out.push_back({"core_stackless", launch<true>, false, false});
}
}  // namespace grove::cuda
