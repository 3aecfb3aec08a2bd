// The 8-wide collapse on the device: the steps of src/core/cwbvh_build.hpp (the SAH costs
// bottom-up; then level by level plan and count, CUB scan, plan again and write), the same the
// CPU runs, so the trees are equal node for node. One synchronisation per level reads the
// level's totals.
#include <algorithm>
#include <cub/device/device_scan.cuh>
#include <utility>

#include "grove/error.hpp"
#include "src/core/cwbvh_build.hpp"
#include "src/cuda/common.cuh"

namespace grove::cuda {
namespace {

// Grows a buffer to `bytes`, keeping its first `keep` bytes.
void grow_keep(DeviceBuffer& b, size_t bytes, size_t keep, cudaStream_t stream) {
    if (b.size() >= bytes) return;
    DeviceBuffer bigger(std::max(bytes, b.size() + b.size() / 2));
    if (keep) GROVE_CUDA_CHECK(cudaMemcpyAsync(bigger.data(), b.data(), keep, cudaMemcpyDeviceToDevice, stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));  // the copy reads b, which is freed next
    b = std::move(bigger);
}

}  // namespace

void attach_cwbvh(DeviceBvh& bvh, cudaStream_t stream) {
    if (bvh.node_count <= 0) throw Error("attach_cwbvh: the tree has no nodes");
    bvh.wide_node_count = 0;
    BvhView b = bvh.view();
    b.wide = {};
    const int64_t tri_count = bvh.tri_count;
    bvh.wide_tris.reserve(sizeof(PackedTri) * std::max<int64_t>(1, tri_count));
    grow_keep(bvh.wide_nodes, sizeof(CwbvhNode) * (static_cast<size_t>(bvh.node_count) / 3 + 1), 0, stream);
    DeviceBuffer cur(sizeof(CwbvhTask)), next, counts, offsets, temp, flag(sizeof(uint64_t) * 2);
    const CwbvhTask root{0, 0};
    GROVE_CUDA_CHECK(cudaMemcpyAsync(cur.data(), &root, sizeof root, cudaMemcpyHostToDevice, stream));
    GROVE_CUDA_CHECK(cudaMemsetAsync(flag.data(), 0, sizeof(int), stream));
    int* failed = flag.as<int>();
    // The SAH costs bottom-up (cwbvh_cost_climb), read by every plan below.
    DeviceBuffer cost_buf(sizeof(float) * 8 * static_cast<size_t>(bvh.node_count)),
        arrivals_buf(sizeof(int32_t) * static_cast<size_t>(bvh.node_count));
    GROVE_CUDA_CHECK(cudaMemsetAsync(arrivals_buf.data(), 0, arrivals_buf.size(), stream));
    float* cost = cost_buf.as<float>();
    int32_t* arrivals = arrivals_buf.as<int32_t>();
    for_each_index(
        bvh.node_count, [=] __device__(int64_t i) { cwbvh_cost_climb(b, cost, arrivals, static_cast<int32_t>(i)); },
        stream, 0, 256);
    uint64_t m = 1, node_total = 1, tri_cursor = 0;
    int depth = 0;
    while (m > 0) {
        ++depth;
        counts.reserve(sizeof(uint64_t) * m);
        offsets.reserve(sizeof(uint64_t) * m);
        const CwbvhTask* tasks = cur.as<CwbvhTask>();
        uint64_t* cnt = counts.as<uint64_t>();
        uint64_t* off = offsets.as<uint64_t>();
        for_each_index(
            static_cast<int64_t>(m),
            [=] __device__(int64_t i) {
                CwbvhPlan p;
                cwbvh_plan(b, tasks[i], p, cost);
                cnt[i] = (uint64_t(p.inner) << 32) | p.tris;
            },
            stream, 0, 128);
        size_t temp_bytes = 0;
        GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, temp_bytes, cnt, off, static_cast<int64_t>(m), stream));
        temp.reserve(std::max<size_t>(1, temp_bytes));
        GROVE_CUDA_CHECK(
            cub::DeviceScan::ExclusiveSum(temp.data(), temp_bytes, cnt, off, static_cast<int64_t>(m), stream));
        uint64_t last[2];
        GROVE_CUDA_CHECK(cudaMemcpyAsync(&last[0], cnt + m - 1, sizeof(uint64_t), cudaMemcpyDeviceToHost, stream));
        GROVE_CUDA_CHECK(cudaMemcpyAsync(&last[1], off + m - 1, sizeof(uint64_t), cudaMemcpyDeviceToHost, stream));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
        const uint64_t total = last[0] + last[1];
        const uint64_t inner = total >> 32, tris = total & 0xFFFFFFFFu;
        if (tri_cursor + tris > static_cast<uint64_t>(tri_count))
            throw Error("attach_cwbvh: the leaves hold more triangles than the tree");
        grow_keep(bvh.wide_nodes, sizeof(CwbvhNode) * (node_total + inner), sizeof(CwbvhNode) * node_total, stream);
        next.reserve(sizeof(CwbvhTask) * std::max<uint64_t>(1, inner));
        CwbvhNode* nodes = bvh.wide_nodes.as<CwbvhNode>();
        PackedTri* wtris = bvh.wide_tris.as<PackedTri>();
        CwbvhTask* out_tasks = next.as<CwbvhTask>();
        const uint32_t child_start = static_cast<uint32_t>(node_total), tri_start = static_cast<uint32_t>(tri_cursor);
        for_each_index(
            static_cast<int64_t>(m),
            [=] __device__(int64_t i) {
                CwbvhPlan p;
                cwbvh_plan(b, tasks[i], p, cost);
                const uint32_t io = static_cast<uint32_t>(off[i] >> 32), to = static_cast<uint32_t>(off[i]);
                if (!cwbvh_write(b, tasks[i], p, child_start + io, tri_start + to, nodes, wtris, out_tasks + io))
                    atomicExch(failed, 1);
            },
            stream, 0, 128);
        node_total += inner;
        tri_cursor += tris;
        m = inner;
        std::swap(cur, next);
    }
    int h_failed = 0;
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&h_failed, failed, sizeof(int), cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
    if (h_failed) throw Error("attach_cwbvh: a node's extent does not fit the 8-bit quantization");
    if (tri_cursor != static_cast<uint64_t>(tri_count))
        throw Error("attach_cwbvh: the leaves do not hold every triangle of the tree");
    bvh.wide_node_count = static_cast<int32_t>(node_total);
    bvh.wide_tri_count = static_cast<int32_t>(tri_count);
    bvh.wide_depth = depth;
}

}  // namespace grove::cuda
