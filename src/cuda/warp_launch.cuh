// Shared by the warp-level traversal kernels (trace_aila.cu, trace_hapala.cu, trace_ylitie.cu,
// trace_afra.cu): warp batch fetching, dynamic fetch, and the launcher (block size from
// occupancy, persistent grids, 2^29-ray chunks).
#pragma once
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "grove/error.hpp"
#include "src/cuda/trace_common.cuh"

namespace grove::cuda::warp {

constexpr unsigned full_mask = 0xffffffffu;
constexpr int max_block = 128;                      // __launch_bounds__ and the largest block tried
constexpr int fetch_threshold = 20;                 // dynamic fetch below this many busy lanes (Aila: 20)
// Rays per launch: the kernels index with int, and a grid-stride step i + stride (stride up to
// n + block - 1) must stay below 2^31; 2^30 overflowed it for a block size that does not divide n.
constexpr int64_t chunk_rays = int64_t(1) << 29;

// The trace kernels' __launch_bounds__. GROVE_TRACE_MIN_BLOCKS > 0 asks ptxas for that many
// resident blocks per SM, capping registers (10: 48, 12: 40), for the occupancy sweep of
// scripts/gpu-check's "bounds" step; 0 leaves the register count to ptxas.
#ifndef GROVE_TRACE_MIN_BLOCKS
#define GROVE_TRACE_MIN_BLOCKS 0
#endif
constexpr int min_blocks_bound = GROVE_TRACE_MIN_BLOCKS;
#if GROVE_TRACE_MIN_BLOCKS > 0
#define GROVE_TRACE_BOUNDS __launch_bounds__(::grove::cuda::warp::max_block, GROVE_TRACE_MIN_BLOCKS)
#else
#define GROVE_TRACE_BOUNDS __launch_bounds__(::grove::cuda::warp::max_block)
#endif

__device__ __forceinline__ int lane_id() { return static_cast<int>(threadIdx.x & 31); }

// 32 rays for the warp: lane 0 bumps the counter and broadcasts the base. Called by all 32
// lanes together, from warp-uniform control flow only.
__device__ __forceinline__ int fetch_batch(int* counter, int rays = 32) {
    int base = 0;
    if (lane_id() == 0) base = atomicAdd(counter, rays);
    return __shfl_sync(full_mask, base, 0);
}

// Dynamic fetch (Aila & Laine 2009): the lanes that hold no ray (not in `busy`) take the next
// rays from the counter, one atomicAdd for the warp; each one's index is base + the number of
// empty lanes below it. All 32 lanes call it together. Sets `exhausted` (warp-uniform) once
// the counter has passed n; returns this lane's new ray index, or -1.
__device__ __forceinline__ int fetch_into_empty_lanes(int* counter, int n, unsigned busy, bool& exhausted) {
    const unsigned empty = ~busy;
    const int count = __popc(empty);
    int base = 0;
    if (lane_id() == 0) base = atomicAdd(counter, count);
    base = __shfl_sync(full_mask, base, 0);
    exhausted = base + count >= n;  // nothing is left after this batch
    if (!((empty >> lane_id()) & 1u)) return -1;
    const int i = base + __popc(empty & ((1u << lane_id()) - 1u));
    return i < n ? i : -1;
}

// The dynamic-fetch loop head: when fewer than `threshold` lanes hold a ray (ray_index >= 0),
// the empty lanes take new ones (fetch_into_empty_lanes). All 32 lanes call it together; the
// early return is warp-uniform (exhausted and the vote are). Returns true in the lanes that got
// a ray, with ray_index set.
__device__ __forceinline__ bool refill_below(int* counter, int n, int threshold, int& ray_index, bool& exhausted) {
    const unsigned busy = __ballot_sync(full_mask, ray_index >= 0);
    if (exhausted || __popc(busy) >= threshold) return false;
    const int i = fetch_into_empty_lanes(counter, n, busy, exhausted);
    if (i < 0) return false;
    ray_index = i;
    return true;
}

struct LaunchCache {
    int device = -1;
    int block = 0;
    int blocks_per_sm = 0;
    int registers = 0;
    int local_bytes = 0;
};

// What a kernel uses at `block` threads: resident blocks per SM, registers, local bytes.
template <class KernelFn>
LaunchCache kernel_resources(KernelFn k, int device, int block) {
    int per_sm = 0;
    GROVE_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, k, block, 0));
    cudaFuncAttributes attr{};
    GROVE_CUDA_CHECK(cudaFuncGetAttributes(&attr, k));
    return {device, block, std::max(1, per_sm), attr.numRegs, static_cast<int>(attr.localSizeBytes)};
}

// Block size (from occupancy, or `fixed_block`) and the kernel's resources, cached per kernel
// and device: queried once, not at every launch (trace() holds a lock around the launch, so the
// statics are not raced).
// GROVE_TRACE_BLOCK (32..max_block, a multiple of 32) overrides the block size for every trace
// kernel, for the block-size sweep of the benchmark (the smaller blocks free an SM's slot sooner
// after their slowest warp); an invalid value is an error, not ignored.
// An integer environment setting: `unset` when absent or empty; a value that is not an integer
// in [lo, hi] with step `step` is an error naming the variable (`expected` says what it takes).
inline int env_int_setting(const char* name, int unset, long lo, long hi, long step, const std::string& expected) {
    const char* e = std::getenv(name);
    if (!e || !*e) return unset;
    char* end = nullptr;
    const long v = std::strtol(e, &end, 10);
    if (*end || v < lo || v > hi || v % step)
        throw ::grove::Error(std::string(name) + "=" + e + ": expected " + expected);
    return static_cast<int>(v);
}

inline int trace_block_override() {
    static const int v = env_int_setting("GROVE_TRACE_BLOCK", 0, 32, max_block, 32,
                                         "a multiple of 32 in [32, " + std::to_string(max_block) + "]");
    return v;
}

// GROVE_TRACE_CARVEOUT (0..100, the percentage of the SM's unified L1/shared memory to prefer
// as shared memory) sets the trace kernels' cudaFuncAttributePreferredSharedMemoryCarveout, for
// the L1 sweep of the benchmark: they use no shared memory, and 0 asks for the largest L1 the
// driver's reserve per block allows. Unset: the driver's choice. Invalid values are errors.
inline int trace_carveout_override() {
    static const int v = env_int_setting("GROVE_TRACE_CARVEOUT", -1, 0, 100, 1, "a percentage in [0, 100]");
    return v;
}

template <class KernelFn>
const LaunchCache& launch_config(KernelFn k, LaunchCache& c, const TraceArgs& a, int fixed_block = 0) {
    int dev = 0;
    GROVE_CUDA_CHECK(cudaGetDevice(&dev));
    if (c.device != dev) {
        if (const int carveout = trace_carveout_override(); carveout >= 0)
            GROVE_CUDA_CHECK(cudaFuncSetAttribute(k, cudaFuncAttributePreferredSharedMemoryCarveout, carveout));
        int block = fixed_block > 0 ? fixed_block : trace_block_override();
        if (block <= 0) {
            const int limit =
                std::max(32, std::min(max_block, a.max_threads_per_sm > 0 ? a.max_threads_per_sm : max_block));
            int min_grid = 0;
            GROVE_CUDA_CHECK(cudaOccupancyMaxPotentialBlockSize(&min_grid, &block, k, 0, limit));
            block = std::max(32, block & ~31);  // the warp-uniform loops need whole warps
        }
        c = kernel_resources(k, dev, block);
    }
    return c;
}

// Launches Tag::kernel<any_hit> over the rays in chunks; make(off, n, counter) builds the
// kernel's parameters for a chunk. Persistent kernels get SMs x resident blocks, and zeroed
// work counters (one per chunk, 16 at a time); the others get none, and no memset before them.
template <class Tag, class MakeParams>
TraceLaunch launch_chunked(const TraceArgs& a, MakeParams make) {
    static LaunchCache cache[2];
    const auto k = a.any_hit ? Tag::template kernel<true> : Tag::template kernel<false>;
    const LaunchCache& c = launch_config(k, cache[a.any_hit ? 1 : 0], a);
    int grid = 0;
    int slot = 0;
    for (int64_t off = 0; off < a.n; off += chunk_rays, ++slot) {
        const int n = static_cast<int>(std::min(chunk_rays, a.n - off));
        int* counter = a.counter + (slot & 15);
        if (Tag::persistent && slot % 16 == 0)
            GROVE_CUDA_CHECK(cudaMemsetAsync(counter, 0, sizeof(int) * 16, a.stream));
        grid = grid_for(n, c.block);
        if (Tag::persistent) grid = std::min(grid, std::max(1, a.sm_count) * c.blocks_per_sm);
        k<<<grid, c.block, 0, a.stream>>>(make(off, n, counter));
        GROVE_CUDA_CHECK_LAUNCH(Tag::name);
    }
    int bound = min_blocks_bound;  // a kernel with its own __launch_bounds__ says so in its tag
    if constexpr (requires { Tag::min_blocks; }) bound = Tag::min_blocks;
    return {c.block, grid, "", c.blocks_per_sm, c.registers, c.local_bytes, bound};
}

}  // namespace grove::cuda::warp
