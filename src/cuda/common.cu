// CUDA error checks, device queries, buffers, device meshes and BVHs.
#include <algorithm>
#include <cstdlib>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/mtbvh_build.hpp"
#include "src/core/stackless_binder.hpp"
#include "src/cuda/common.cuh"

namespace grove::cuda {

void check(cudaError_t e, const char* what, const char* file, int line) {
    if (e == cudaSuccess) return;
    cudaGetLastError();  // clear a sticky-free error so later calls can proceed
    throw Error(std::string("CUDA error in ") + what + " (" + file + ":" + std::to_string(line) +
                "): " + cudaGetErrorName(e) + ": " + cudaGetErrorString(e));
}

bool sync_check_enabled() {
    static const bool sync = [] {
        const char* s = std::getenv("GROVE_SYNC_CHECK");
        return s && std::string(s) == "1";
    }();
    return sync;
}

void check_launch(const char* kernel, const char* file, int line) {
    check(cudaGetLastError(), kernel, file, line);
    if (sync_check_enabled()) check(cudaDeviceSynchronize(), kernel, file, line);
}

bool device_present() {
    int n = 0;
    if (cudaGetDeviceCount(&n) != cudaSuccess) {
        cudaGetLastError();
        return false;
    }
    return n > 0;
}

DeviceInfo device_info() {
    DeviceInfo d;
    int dev = 0;
    GROVE_CUDA_CHECK(cudaGetDevice(&dev));
    cudaDeviceProp p{};
    GROVE_CUDA_CHECK(cudaGetDeviceProperties(&p, dev));
    d.name = p.name;
    d.sm_count = p.multiProcessorCount;
    d.max_threads_per_sm = p.maxThreadsPerMultiProcessor;
    d.l2_bytes = p.l2CacheSize;
    d.global_bytes = p.totalGlobalMem;
    d.cc_major = p.major;
    d.cc_minor = p.minor;
    int v = 0;
    if (cudaDeviceGetAttribute(&v, cudaDevAttrClockRate, dev) == cudaSuccess) d.clock_mhz = v / 1000;
    if (cudaDeviceGetAttribute(&v, cudaDevAttrMemoryClockRate, dev) == cudaSuccess) d.memory_clock_mhz = v / 1000;
    if (cudaDeviceGetAttribute(&v, cudaDevAttrGlobalMemoryBusWidth, dev) == cudaSuccess) d.memory_bus_bits = v;
    cudaGetLastError();
    GROVE_CUDA_CHECK(cudaDriverGetVersion(&d.driver_version));
    GROVE_CUDA_CHECK(cudaRuntimeGetVersion(&d.runtime_version));
    return d;
}

DeviceBuffer::~DeviceBuffer() {
    if (ptr_) cudaFree(ptr_);
}

DeviceBuffer& DeviceBuffer::operator=(DeviceBuffer&& o) noexcept {
    if (this != &o) {
        if (ptr_) cudaFree(ptr_);
        ptr_ = o.ptr_;
        bytes_ = o.bytes_;
        o.ptr_ = nullptr;
        o.bytes_ = 0;
    }
    return *this;
}

void DeviceBuffer::reserve(size_t bytes) {
    if (bytes <= bytes_) return;
    // cudaFree synchronizes the device, so no kernel still in flight reads the old buffer
    // (attach_cwbvh grows its per-level buffers between launches on a stream).
    if (ptr_) GROVE_CUDA_CHECK(cudaFree(ptr_));
    ptr_ = nullptr;
    bytes_ = 0;
    const cudaError_t e = cudaMalloc(&ptr_, bytes);
    if (e == cudaErrorMemoryAllocation) {
        cudaGetLastError();
        ptr_ = nullptr;
        size_t free_b = 0, total_b = 0;
        cudaMemGetInfo(&free_b, &total_b);
        throw Error("out of GPU memory: cannot allocate " + std::to_string(bytes >> 20) + " MiB (" +
                    std::to_string(free_b >> 20) + " MiB free of " + std::to_string(total_b >> 20) + ")");
    }
    check(e, "cudaMalloc", __FILE__, __LINE__);
    bytes_ = bytes;
}

DeviceMesh::DeviceMesh(const MeshView& h) {
    validate_mesh(h, "mesh");
    vertices_.reserve(sizeof(Vec3) * h.vertex_count);
    indices_.reserve(sizeof(uint32_t) * 3 * h.triangle_count);
    GROVE_CUDA_CHECK(cudaMemcpy(vertices_.data(), h.vertices, sizeof(Vec3) * h.vertex_count, cudaMemcpyHostToDevice));
    GROVE_CUDA_CHECK(
        cudaMemcpy(indices_.data(), h.indices, sizeof(uint32_t) * 3 * h.triangle_count, cudaMemcpyHostToDevice));
    view_ = {vertices_.as<Vec3>(), indices_.as<uint32_t>(), h.vertex_count, h.triangle_count};
}

BvhView DeviceBvh::view() const {
    BvhView v{nodes.as<BvhNode>(), tris.as<PackedTri>(), node_count, tri_count, depth};
    if (wide_node_count > 0)
        v.wide = {wide_nodes.as<CwbvhNode>(), wide_tris.as<PackedTri>(), wide_node_count, wide_tri_count, wide_depth};
    if (key_slot_count > 0) v.keys = {key_slots.as<BkSlot>(), key_slot_count - 1, key_shift};
    if (quad_node_count > 0) v.quad = {quad_nodes.as<Bvh4Node>(), quad_node_count, quad_depth};
    if (mt_entry_count > 0) v.mt = {mt_nodes.as<MtbvhNode>(), mt_entry_count};
    return v;
}

HostBvh DeviceBvh::download() const {
    HostBvh h;
    h.nodes.resize(node_count);
    h.tris.resize(tri_count);
    h.depth = depth;
    GROVE_CUDA_CHECK(cudaMemcpy(h.nodes.data(), nodes.data(), sizeof(BvhNode) * node_count, cudaMemcpyDeviceToHost));
    GROVE_CUDA_CHECK(cudaMemcpy(h.tris.data(), tris.data(), sizeof(PackedTri) * tri_count, cudaMemcpyDeviceToHost));
    if (wide_node_count > 0) {
        h.wide.nodes.resize(wide_node_count);
        h.wide.tris.resize(wide_tri_count);
        h.wide.depth = wide_depth;
        GROVE_CUDA_CHECK(cudaMemcpy(h.wide.nodes.data(), wide_nodes.data(), sizeof(CwbvhNode) * wide_node_count,
                                    cudaMemcpyDeviceToHost));
        GROVE_CUDA_CHECK(cudaMemcpy(h.wide.tris.data(), wide_tris.data(), sizeof(PackedTri) * wide_tri_count,
                                    cudaMemcpyDeviceToHost));
    }
    return h;
}

namespace {
void upload_wide(DeviceBvh& d, const HostCwbvh& w) {
    d.wide_node_count = 0;
    if (w.nodes.empty()) return;
    d.wide_nodes.reserve(sizeof(CwbvhNode) * w.nodes.size());
    d.wide_tris.reserve(sizeof(PackedTri) * std::max<size_t>(1, w.tris.size()));
    GROVE_CUDA_CHECK(cudaMemcpy(d.wide_nodes.data(), w.nodes.data(), sizeof(CwbvhNode) * w.nodes.size(),
                                cudaMemcpyHostToDevice));
    if (!w.tris.empty())
        GROVE_CUDA_CHECK(cudaMemcpy(d.wide_tris.data(), w.tris.data(), sizeof(PackedTri) * w.tris.size(),
                                    cudaMemcpyHostToDevice));
    d.wide_node_count = static_cast<int32_t>(w.nodes.size());
    d.wide_tri_count = static_cast<int32_t>(w.tris.size());
    d.wide_depth = w.depth;
}
}  // namespace

void DeviceBvh::upload(const HostBvh& h) {
    nodes.reserve(sizeof(BvhNode) * h.nodes.size());
    tris.reserve(sizeof(PackedTri) * h.tris.size());
    GROVE_CUDA_CHECK(cudaMemcpy(nodes.data(), h.nodes.data(), sizeof(BvhNode) * h.nodes.size(), cudaMemcpyHostToDevice));
    GROVE_CUDA_CHECK(cudaMemcpy(tris.data(), h.tris.data(), sizeof(PackedTri) * h.tris.size(), cudaMemcpyHostToDevice));
    node_count = static_cast<int32_t>(h.nodes.size());
    tri_count = static_cast<int32_t>(h.tris.size());
    depth = h.depth;
    upload_wide(*this, h.wide);
    key_slot_count = 0;  // described the old tree
    quad_node_count = 0;
    mt_entry_count = 0;
}

void attach_bvh4(DeviceBvh& bvh) {
    if (bvh.node_count <= 0) throw Error("attach_bvh4: the tree has no nodes");
    bvh.quad_node_count = 0;
    GROVE_CUDA_CHECK(cudaDeviceSynchronize());  // the tree may still be in the making on a stream
    std::vector<BvhNode> nodes(bvh.node_count);
    GROVE_CUDA_CHECK(
        cudaMemcpy(nodes.data(), bvh.nodes.data(), sizeof(BvhNode) * nodes.size(), cudaMemcpyDeviceToHost));
    BvhView v{};
    v.nodes = nodes.data();
    v.node_count = bvh.node_count;
    const HostBvh4 q = collapse_bvh4(v);
    bvh.quad_nodes.reserve(sizeof(Bvh4Node) * q.nodes.size());
    GROVE_CUDA_CHECK(
        cudaMemcpy(bvh.quad_nodes.data(), q.nodes.data(), sizeof(Bvh4Node) * q.nodes.size(), cudaMemcpyHostToDevice));
    bvh.quad_node_count = static_cast<int32_t>(q.nodes.size());
    bvh.quad_depth = q.depth;
}

void attach_mtbvh(DeviceBvh& bvh, cudaStream_t stream) {
    if (bvh.node_count <= 0) throw Error("attach_mtbvh: the tree has no nodes");
    if (bvh.depth <= 0) throw Error("attach_mtbvh: the tree's depth is unset");
    bvh.mt_entry_count = 0;
    // The per-node steps of src/core/mtbvh_build.hpp: entry counts, then the entries, one thread
    // per inner node (and octant).
    const int32_t n = bvh.node_count, max_edges = bvh.depth;
    DeviceBuffer scratch(sizeof(int32_t) * (static_cast<size_t>(n) + 1));  // the counts, then a flag
    int32_t* sizes = scratch.as<int32_t>();
    int32_t* bad = sizes + n;
    GROVE_CUDA_CHECK(cudaMemsetAsync(sizes, 0, sizeof(int32_t) * (static_cast<size_t>(n) + 1), stream));
    const BvhNode* nodes = bvh.nodes.as<BvhNode>();
    for_each_index(
        n,
        [=] __device__(int64_t i) {
            if (!mtbvh_count_step(nodes, n, max_edges, static_cast<int32_t>(i), sizes)) atomicExch(bad, 1);
        },
        stream);
    int32_t root = 0, broken = 0;
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&root, sizes, sizeof(int32_t), cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&broken, bad, sizeof(int32_t), cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
    if (broken)
        throw Error(
            "attach_mtbvh: a child is out of range, does not link back to its parent or is named twice, the root "
            "has a parent, or the tree is deeper than its depth field says");
    const int64_t count = int64_t{root} + 1;  // and the end entry
    if (root <= 0 || 8 * count >= int64_t{done_ref})
        throw Error("attach_mtbvh: the tree's " + std::to_string(root) +
                    " entries do not fit eight int32-indexed trees");
    bvh.mt_nodes.reserve(sizeof(MtbvhNode) * 8 * static_cast<size_t>(count));
    MtbvhNode* all = bvh.mt_nodes.as<MtbvhNode>();
    const int32_t entries = static_cast<int32_t>(count);
    for_each_index(
        8 * int64_t{n},
        [=] __device__(int64_t k) {
            mtbvh_entry_step(nodes, n, max_edges, sizes, entries, static_cast<int>(k / n), static_cast<int32_t>(k % n),
                             all);
        },
        stream);
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));  // before the counts are freed
    bvh.mt_entry_count = entries;
}

void attach_for_kernel(DeviceBvh& bvh, const std::string& kernel, cudaStream_t stream) {
    if (kernel_needs_cwbvh(kernel) && !bvh.has_cwbvh()) attach_cwbvh(bvh, stream);
    if (kernel_needs_bvh4(kernel) && !bvh.has_bvh4()) attach_bvh4(bvh);
    if (kernel_needs_mtbvh(kernel) && !bvh.has_mtbvh()) attach_mtbvh(bvh, stream);
    if (kernel_needs_backtrack_keys(kernel) && !bvh.has_backtrack_keys()) attach_backtrack_keys(bvh, stream);
}

void attach_backtrack_keys(DeviceBvh& bvh, cudaStream_t stream) {
    if (bvh.node_count <= 0) throw Error("attach_backtrack_keys: the tree has no nodes");
    bvh.key_slot_count = 0;
    if (bvh.depth <= 0) throw Error("attach_backtrack_keys: the tree's depth is unset");
    check_backtrack_table_depth(bvh.depth);
    // The host's per-node step (build_backtrack_keys), one thread per node.
    const int bits = binder_table_bits(bvh.node_count);
    const size_t slots = size_t{1} << bits;
    bvh.key_slots.reserve(sizeof(BkSlot) * slots + sizeof(int));
    BkSlot* table = bvh.key_slots.as<BkSlot>();
    int* bad = reinterpret_cast<int*>(table + slots);
    GROVE_CUDA_CHECK(cudaMemsetAsync(table, 0, sizeof(BkSlot) * slots + sizeof(int), stream));
    const BvhNode* nodes = bvh.nodes.as<BvhNode>();
    const int32_t n = bvh.node_count, shift = 64 - bits;
    const uint32_t mask = static_cast<uint32_t>(slots - 1);
    for_each_index(
        n,
        [=] __device__(int64_t i) {
            const int32_t node = static_cast<int32_t>(i);
            if (!binder_key_step(nodes, n, table, mask, shift, node)) atomicExch(bad, 1);
        },
        stream);
    int h_bad = 0;
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&h_bad, bad, sizeof(int), cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
    if (h_bad) fail_broken_binder_tree("attach_backtrack_keys");
    bvh.key_slot_count = static_cast<uint32_t>(slots);
    bvh.key_shift = shift;
}

double measure_copy_bandwidth(size_t bytes) {
    DeviceBuffer a(bytes), b(bytes);
    GROVE_CUDA_CHECK(cudaMemset(a.data(), 1, bytes));
    cudaEvent_t e0, e1;
    GROVE_CUDA_CHECK(cudaEventCreate(&e0));
    GROVE_CUDA_CHECK(cudaEventCreate(&e1));
    float best = 1e30f;
    for (int r = 0; r < 12; ++r) {
        GROVE_CUDA_CHECK(cudaEventRecord(e0));
        GROVE_CUDA_CHECK(cudaMemcpyAsync(b.data(), a.data(), bytes, cudaMemcpyDeviceToDevice));
        GROVE_CUDA_CHECK(cudaEventRecord(e1));
        GROVE_CUDA_CHECK(cudaEventSynchronize(e1));
        float ms = 0;
        GROVE_CUDA_CHECK(cudaEventElapsedTime(&ms, e0, e1));
        if (r >= 2 && ms < best) best = ms;
    }
    cudaEventDestroy(e0);
    cudaEventDestroy(e1);
    return 2.0 * static_cast<double>(bytes) / (best * 1e-3);  // read + write
}

namespace {
__global__ void stream_gate_kernel(volatile int* gate, long long timeout_ns) {
    const unsigned long long t0 = globaltimer_ns();
    while (gate[0] == 0) {
        if (globaltimer_ns() - t0 > static_cast<unsigned long long>(timeout_ns)) {
            gate[1] = 1;
            return;
        }
        __nanosleep(500);
    }
}
}  // namespace

StreamGate::StreamGate(double timeout_ms) : timeout_ns_(static_cast<long long>(timeout_ms * 1e6)) {
    GROVE_CUDA_CHECK(cudaHostAlloc(reinterpret_cast<void**>(&host_), 2 * sizeof(int), cudaHostAllocMapped));
    GROVE_CUDA_CHECK(cudaHostGetDevicePointer(reinterpret_cast<void**>(&device_), host_, 0));
    host_[0] = 1;
    host_[1] = 0;
}

StreamGate::~StreamGate() {
    if (host_) cudaFreeHost(host_);
}

void StreamGate::hold(cudaStream_t stream) {
    reinterpret_cast<volatile int*>(host_)[0] = 0;
    reinterpret_cast<volatile int*>(host_)[1] = 0;
    stream_gate_kernel<<<1, 1, 0, stream>>>(device_, timeout_ns_);
    // Not check_launch: its GROVE_SYNC_CHECK synchronisation would wait out the timeout.
    GROVE_CUDA_CHECK(cudaGetLastError());
}

void StreamGate::release() {
    __atomic_store_n(host_, 1, __ATOMIC_RELEASE);
}

bool StreamGate::timed_out() const { return __atomic_load_n(host_ + 1, __ATOMIC_ACQUIRE) != 0; }

}  // namespace grove::cuda
