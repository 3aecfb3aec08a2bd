// GPU PLOC (Meister & Bittner 2018): the rounds and the layout of src/core/ploc.hpp as
// grid-stride kernels, with CUB's scans; the same tree as the CPU's, node for node.
#include <cub/device/device_scan.cuh>
#include <string>

#include "grove/error.hpp"
#include "src/core/ploc.hpp"
#include "src/cuda/common.cuh"
#include "src/cuda/ploc.cuh"

namespace grove::cuda {
namespace {

constexpr size_t align_up(size_t b) { return (b + 255) & ~size_t(255); }

void exclusive_sum(const PlocScratch& s, const int32_t* in, int32_t* out, int n, cudaStream_t st) {
    size_t bytes = s.cub_bytes;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(s.cub_temp, bytes, in, out, n, st));
}

// totals[slot] = the scan's total (its last position plus its last flag).
__global__ void scan_total_kernel(const int32_t* flag, const int32_t* pos, int n, int32_t* totals, int slot) {
    totals[slot] = pos[n - 1] + flag[n - 1];
}

}  // namespace

size_t ploc_scratch_bytes(int64_t n) {
    return 2 * align_up(sizeof(BoxSlot) * n) + align_up(2 * sizeof(BoxSlot) * n) + 9 * align_up(4 * n) + align_up(16);
}

size_t ploc_scan_temp_bytes(int64_t n) {
    size_t bytes = 0;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, bytes, static_cast<int32_t*>(nullptr),
                                                   static_cast<int32_t*>(nullptr), static_cast<int>(n)));
    return bytes;
}

PlocScratch ploc_carve(void* arena, int64_t n, int32_t* host_pinned, void* cub_temp, size_t cub_bytes) {
    char* p = static_cast<char*>(arena);
    auto take = [&](size_t bytes) {
        char* q = p;
        p += align_up(bytes);
        return q;
    };
    PlocScratch s{};
    s.cl[0] = reinterpret_cast<BoxSlot*>(take(sizeof(BoxSlot) * n));
    s.cl[1] = reinterpret_cast<BoxSlot*>(take(sizeof(BoxSlot) * n));
    s.tree = reinterpret_cast<BoxSlot*>(take(2 * sizeof(BoxSlot) * n));
    for (auto& w : s.word) w = reinterpret_cast<int32_t*>(take(4 * n));
    s.cost = reinterpret_cast<float*>(take(4 * n));
    s.leaf_up = reinterpret_cast<int32_t*>(take(4 * n));
    s.visits = reinterpret_cast<int32_t*>(take(4 * n));
    s.totals = reinterpret_cast<int32_t*>(take(16));
    s.host = host_pinned;
    s.cub_temp = cub_temp;
    s.cub_bytes = cub_bytes;
    return s;
}

void ploc_cluster_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int radius,
                         const PlocScratch& s, cudaStream_t st, int max_blocks) {
    BoxSlot* cl = s.cl[0];
    BoxSlot* next = s.cl[1];
    BoxSlot* tree = s.tree;
    int32_t *nn = s.word[0], *merge_flag = s.word[1], *merge_pos = s.word[2], *keep_flag = s.word[3],
            *keep_pos = s.word[4];
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_init_step(m, ids, *scene_scale, cl, static_cast<int>(i)); }, st,
        max_blocks);
    int c = n;
    int32_t nodes_left = n - 1;
    bool forced = false;
    while (c > 1) {
        const BoxSlot* cur = cl;
        for_each_index(
            c, [=] __device__(int64_t i) { ploc_nn_step(cur, c, radius, forced, nn, static_cast<int>(i)); }, st,
            max_blocks);
        for_each_index(
            c, [=] __device__(int64_t i) { ploc_flag_step(nn, merge_flag, keep_flag, static_cast<int>(i)); }, st,
            max_blocks);
        exclusive_sum(s, merge_flag, merge_pos, c, st);
        exclusive_sum(s, keep_flag, keep_pos, c, st);
        scan_total_kernel<<<1, 1, 0, st>>>(merge_flag, merge_pos, c, s.totals, 0);
        GROVE_CUDA_CHECK_LAUNCH("scan_total_kernel");
        scan_total_kernel<<<1, 1, 0, st>>>(keep_flag, keep_pos, c, s.totals, 1);
        GROVE_CUDA_CHECK_LAUNCH("scan_total_kernel");
        GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host, s.totals, 2 * sizeof(int32_t), cudaMemcpyDeviceToHost, st));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
        const int32_t merges = s.host[0], kept = s.host[1];
        if (merges < 1 || kept != c - merges)
            throw Error("build_ploc: internal error, a round merged " + std::to_string(merges) + " of " +
                        std::to_string(c) + " clusters");
        const int32_t base = nodes_left - merges;
        BoxSlot* out = next;
        for_each_index(
            c,
            [=] __device__(int64_t i) {
                ploc_merge_step(cur, nn, merge_flag, merge_pos, keep_flag, keep_pos, base, tree, out,
                                static_cast<int>(i));
            },
            st, max_blocks);
        next = cl;
        cl = out;
        forced = ploc_forced_round(merges, c);
        nodes_left = base;
        c = kept;
    }
    if (nodes_left != 0)
        throw Error("build_ploc: internal error, the rounds left " + std::to_string(nodes_left) + " nodes");
}

int32_t ploc_layout_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int max_leaf,
                           const PlocScratch& s, BvhNode* nodes, PackedTri* tris, cudaStream_t st, int max_blocks) {
    const int inner = n - 1;
    const PlocLayout L{s.tree, s.word[0], s.leaf_up, s.word[1], s.cost, s.word[2], s.visits, s.word[3], s.word[4]};
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_link_step(L, static_cast<int>(k)); }, st, max_blocks);
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_cost_climb(L, max_leaf, static_cast<int>(i)); }, st, max_blocks);
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_keep_step(L, max_leaf, static_cast<int>(k)); }, st, max_blocks);
    exclusive_sum(s, L.kept, L.out_index, inner, st);
    scan_total_kernel<<<1, 1, 0, st>>>(L.kept, L.out_index, inner, s.totals, 2);
    GROVE_CUDA_CHECK_LAUNCH("scan_total_kernel");
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_write_step(L, nodes, static_cast<int>(k)); }, st, max_blocks);
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_pack_step(m, ids, *scene_scale, L, tris, static_cast<int>(i)); }, st,
        max_blocks);
    GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host + 2, s.totals + 2, sizeof(int32_t), cudaMemcpyDeviceToHost, st));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
    return s.host[2];
}

}  // namespace grove::cuda
