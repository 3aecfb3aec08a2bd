// Kernel selection by name, texture objects for the T/TE variants, and the launch wrapper.
#include <algorithm>
#include <map>
#include <mutex>
#include <string>
#include <tuple>
#include <utility>

#include "grove/error.hpp"
#include "src/core/bvh4.hpp"
#include "src/cuda/trace_common.cuh"

namespace grove::cuda {

const KernelList& kernel_registry() {
    static const KernelList r = [] {
        KernelList k;
        register_core_kernels(k);
        register_aila_kernels(k);
        register_hapala_kernels(k);
        register_ylitie_kernels(k);
        register_afra_kernels(k);
        register_binder_kernels(k);
        register_packet_kernels(k);
        register_bvh4_kernels(k);
        register_hachisuka_kernels(k);
        // The first is the default: Aila & Laine's dynamic fetch, the fastest kernel on every AO
        // and diffuse cell of the seed study's ten scenes and within 9% of the fastest binary
        // kernel on primary rays; 1.13-2.08x core_stack, the default before (H100, 2026-12-14).
        std::stable_partition(k.begin(), k.end(),
                              [](const KernelEntry& e) { return std::string(e.name) == "aila_dynamic_fetch"; });
        return k;
    }();
    return r;
}

const char* default_kernel_name() { return kernel_registry().front().name; }

namespace {
const KernelEntry* find_kernel(const std::string& name) {
    for (const auto& k : kernel_registry())
        if (name == k.name) return &k;
    return nullptr;
}
}  // namespace

bool kernel_needs_cwbvh(const std::string& kernel) {
    const KernelEntry* e = find_kernel(kernel);
    return e && e->needs_cwbvh;
}

bool kernel_needs_bvh4(const std::string& kernel) {
    const KernelEntry* e = find_kernel(kernel);
    return e && e->needs_bvh4;
}

bool kernel_needs_mtbvh(const std::string& kernel) {
    const KernelEntry* e = find_kernel(kernel);
    return e && e->needs_mtbvh;
}

bool kernel_needs_backtrack_keys(const std::string& kernel) {
    const KernelEntry* e = find_kernel(kernel);
    return e && e->needs_keys;
}

namespace {

cudaTextureObject_t make_float4_texture(const void* ptr, size_t texels) {
    cudaResourceDesc rd{};
    rd.resType = cudaResourceTypeLinear;
    rd.res.linear.devPtr = const_cast<void*>(ptr);
    rd.res.linear.desc = cudaCreateChannelDesc<float4>();
    rd.res.linear.sizeInBytes = texels * sizeof(float4);
    cudaTextureDesc td{};
    td.readMode = cudaReadModeElementType;
    cudaTextureObject_t t = 0;
    GROVE_CUDA_CHECK(cudaCreateTextureObject(&t, &rd, &td, nullptr));
    return t;
}

// Texture objects over one BVH's nodes and triangles (the T/TE kernels).
struct TexKey {
    int device;
    const void* nodes;
    const void* tris;
    int32_t node_count, tri_count;
    bool operator<(const TexKey& o) const {
        return std::tie(device, nodes, tris, node_count, tri_count) <
               std::tie(o.device, o.nodes, o.tris, o.node_count, o.tri_count);
    }
};
struct TexPair {
    cudaTextureObject_t node_tex = 0, tri_tex = 0;
};

// Launch state shared by all calls. The work counters of the persistent and dynamic-fetch
// kernels are per (device, stream): traces on different streams may run at once, while calls on
// one stream are ordered, so the memset of one call never meets the kernel of another.
// Textures are cached per BVH; a kernel in flight may still read an evicted entry, so eviction
// (only past kCacheLimit entries) waits for the device first.
struct Context {
    static constexpr size_t kCacheLimit = 32;
    std::mutex m;
    std::map<std::pair<int, cudaStream_t>, DeviceBuffer> counters;
    std::map<TexKey, TexPair> textures;
    std::map<int, DeviceInfo> info;

    int* counter(int device, cudaStream_t stream) {
        auto key = std::make_pair(device, stream);
        auto it = counters.find(key);
        if (it != counters.end()) return it->second.as<int>();
        if (counters.size() >= kCacheLimit) {
            GROVE_CUDA_CHECK(cudaDeviceSynchronize());
            counters.clear();
        }
        DeviceBuffer b;
        b.reserve(16 * sizeof(int));
        return counters.emplace(key, std::move(b)).first->second.as<int>();
    }

    TexPair texture(const TexKey& key) {
        auto it = textures.find(key);
        if (it != textures.end()) return it->second;
        if (textures.size() >= kCacheLimit) {
            GROVE_CUDA_CHECK(cudaDeviceSynchronize());
            for (auto& [k, t] : textures) {
                cudaDestroyTextureObject(t.node_tex);
                cudaDestroyTextureObject(t.tri_tex);
            }
            textures.clear();
        }
        TexPair t;
        t.node_tex = make_float4_texture(key.nodes, 4 * static_cast<size_t>(key.node_count));
        t.tri_tex = make_float4_texture(key.tris, 3 * static_cast<size_t>(key.tri_count));
        return textures.emplace(key, t).first->second;
    }

    const DeviceInfo& device_info_of(int device) {
        auto it = info.find(device);
        if (it == info.end()) it = info.emplace(device, device_info()).first;
        return it->second;
    }
};
Context& context() {
    static Context c;
    return c;
}

}  // namespace

std::vector<std::string> kernel_names() {
    std::vector<std::string> names;
    for (const auto& k : kernel_registry()) names.push_back(k.name);
    return names;
}

TraceLaunch trace(const BvhView& bvh, const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel,
                  cudaStream_t stream) {
    const std::string want = kernel.empty() ? std::string(default_kernel_name()) : kernel;
    const KernelEntry* e = find_kernel(want);
    if (!e) {
        std::string names;
        for (const auto& k : kernel_registry()) names += std::string(" ") + k.name;
        throw Error("unknown CUDA kernel '" + want + "' (available:" + names + ")");
    }
    check_view_depth(bvh);
    if (e->needs_cwbvh) {
        if (!bvh.wide.nodes || bvh.wide.node_count <= 0)
            throw Error(std::string("kernel ") + e->name +
                        " traverses the 8-wide tree: call grove::cuda::attach_cwbvh on the BVH first");
        if (bvh.wide.depth > traversal_stack_size + 1)
            throw Error("CWBVH depth " + std::to_string(bvh.wide.depth) + " exceeds the kernel's stack of " +
                        std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    }
    if (e->needs_bvh4) {
        if (!bvh.quad.nodes || bvh.quad.node_count <= 0)
            throw Error(std::string("kernel ") + e->name +
                        " traverses the 4-wide tree: call grove::cuda::attach_bvh4 on the BVH first");
        if (bvh.quad.depth > bvh4_max_depth)
            throw Error("BVH4 depth " + std::to_string(bvh.quad.depth) + " exceeds the kernel's limit of " +
                        std::to_string(bvh4_max_depth) + "; use a stackless kernel");
    }
    if (e->needs_mtbvh && (!bvh.mt.nodes || bvh.mt.entry_count <= 0))
        throw Error(std::string("kernel ") + e->name +
                    " walks the threaded trees: call grove::cuda::attach_mtbvh on the BVH first");
    if (e->needs_keys && (!bvh.keys.slots || bvh.keys.mask == 0))
        throw Error(std::string("kernel ") + e->name +
                    " backtracks through path keys: call grove::cuda::attach_backtrack_keys on the BVH first");
    if (e->needs_stack && bvh.depth > traversal_stack_size + 1)
        throw Error("BVH depth " + std::to_string(bvh.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    if (n <= 0) return {0, 0, e->name};
    int device = 0;
    GROVE_CUDA_CHECK(cudaGetDevice(&device));
    Context& c = context();
    std::lock_guard<std::mutex> lock(c.m);
    const DeviceInfo& info = c.device_info_of(device);
    TexPair tex;
    if (e->uses_textures) tex = c.texture({device, bvh.nodes, bvh.tris, bvh.node_count, bvh.tri_count});
    TraceArgs a{bvh, rays, hits, n, any_hit, stream, c.counter(device, stream), tex.node_tex, tex.tri_tex,
                info.sm_count, info.max_threads_per_sm};
    TraceLaunch l = e->launch(a);
    l.kernel = e->name;
    return l;
}

}  // namespace grove::cuda
