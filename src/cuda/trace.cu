// Kernel selection by name, texture objects for the T/TE variants, and the launch wrapper.
#include <map>
#include <mutex>

#include "grove/error.hpp"
#include "src/cuda/trace_common.cuh"

namespace grove::cuda {

const KernelList& kernel_registry() {
    static const KernelList r = [] {
        KernelList k;
        register_core_kernels(k);  // first: core_stack stays the default
        register_aila_kernels(k);
        register_hapala_kernels(k);
        return k;
    }();
    return r;
}

const char* default_kernel_name() { return kernel_registry().front().name; }

namespace {

struct TexCache {
    const void* nodes = nullptr;
    const void* tris = nullptr;
    int32_t node_count = -1, tri_count = -1;
    cudaTextureObject_t node_tex = 0, tri_tex = 0;
};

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

struct Context {
    std::mutex m;
    TexCache tex;
    DeviceBuffer counter;
    DeviceInfo info;
    bool have_info = false;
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
    const auto& reg = kernel_registry();
    const KernelEntry* e = nullptr;
    const std::string want = kernel.empty() ? std::string(default_kernel_name()) : kernel;
    for (const auto& k : reg)
        if (want == k.name) e = &k;
    if (!e) {
        std::string names;
        for (const auto& k : reg) names += std::string(" ") + k.name;
        throw Error("unknown CUDA kernel '" + want + "' (available:" + names + ")");
    }
    if (e->needs_stack && bvh.depth > traversal_stack_size + 1)
        throw Error("BVH depth " + std::to_string(bvh.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    if (n <= 0) return {0, 0, e->name};
    Context& c = context();
    std::lock_guard<std::mutex> lock(c.m);
    if (!c.have_info) {
        c.info = device_info();
        c.counter.reserve(64);
        c.have_info = true;
    }
    if (e->uses_textures && (c.tex.nodes != bvh.nodes || c.tex.tris != bvh.tris || c.tex.node_count != bvh.node_count ||
        c.tex.tri_count != bvh.tri_count)) {
        if (c.tex.node_tex) cudaDestroyTextureObject(c.tex.node_tex);
        if (c.tex.tri_tex) cudaDestroyTextureObject(c.tex.tri_tex);
        c.tex = {bvh.nodes, bvh.tris, bvh.node_count, bvh.tri_count,
                 make_float4_texture(bvh.nodes, 4 * static_cast<size_t>(bvh.node_count)),
                 make_float4_texture(bvh.tris, 3 * static_cast<size_t>(bvh.tri_count))};
    }
    TraceArgs a{bvh, rays, hits, n, any_hit, stream, c.counter.as<int>(), c.tex.node_tex, c.tex.tri_tex,
                c.info.sm_count, c.info.max_threads_per_sm};
    GROVE_CUDA_CHECK(cudaMemsetAsync(a.counter, 0, sizeof(int) * 16, stream));
    TraceLaunch l = e->launch(a);
    l.kernel = e->name;
    return l;
}

}  // namespace grove::cuda
