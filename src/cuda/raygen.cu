// GPU ray generation: the same bodies as the CPU generators (src/core/raygen.hpp).
#include <cub/device/device_scan.cuh>

#include "grove/error.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/raygen.hpp"
#include "src/cuda/common.cuh"

namespace grove::cuda {
namespace {

__global__ void hit_flags_kernel(const Hit* hits, int64_t n, int32_t* flags) {
    GROVE_GRID_STRIDE(i, n) flags[i] = hits[i].prim >= 0 ? 1 : 0;
}

__global__ void secondary_kernel(MeshView m, const Ray* primary, const Hit* hits, int64_t n, const int32_t* offsets,
                                 SecondaryParams p, Ray* out) {
    // One thread per (primary ray, sample): consecutive threads write consecutive rays.
    const int64_t total = n * p.samples;
    GROVE_GRID_STRIDE(k, total) {
        const int64_t i = k / p.samples;
        const int32_t s = static_cast<int32_t>(k - i * p.samples);
        const Hit h = hits[i];
        if (h.prim < 0) continue;
        Vec3 a, b, c;
        load_triangle(m, static_cast<uint32_t>(h.prim), a, b, c);
        const Ray r = primary[i];
        const Vec3 nrm = facing_normal(a, b, c, r.dir);
        out[static_cast<int64_t>(offsets[i]) * p.samples + s] =
            secondary_ray(r, h.t, nrm, static_cast<uint32_t>(i), static_cast<uint32_t>(s), p);
    }
}

}  // namespace

void generate_primary_rays(const CameraFrame& cam, Ray* rays, cudaStream_t stream) {
    const int64_t n = static_cast<int64_t>(cam.width) * cam.height;
    for_each_index(
        n, [=] __device__(int64_t p) { rays[p] = primary_ray(cam, static_cast<int32_t>(p % cam.width),
                                                             static_cast<int32_t>(p / cam.width)); },
        stream);
}

int64_t generate_secondary_rays(const MeshView& m, const Ray* primary, const Hit* hits, int64_t n,
                                const SecondaryParams& p, Ray* out, DeviceBuffer& scratch, cudaStream_t stream) {
    if (n <= 0) return 0;
    if (n > (int64_t(1) << 31) - 1) throw Error("generate_secondary_rays: too many primary rays");
    size_t cub_bytes = 0;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, cub_bytes, static_cast<int32_t*>(nullptr),
                                                   static_cast<int32_t*>(nullptr), static_cast<int>(n)));
    const size_t flag_bytes = ((sizeof(int32_t) * n + 255) / 256) * 256;
    scratch.reserve(2 * flag_bytes + cub_bytes + 256);
    int32_t* flags = scratch.as<int32_t>();
    int32_t* offsets = reinterpret_cast<int32_t*>(scratch.as<char>() + flag_bytes);
    void* temp = scratch.as<char>() + 2 * flag_bytes;
    hit_flags_kernel<<<grid_for(n, 256), 256, 0, stream>>>(hits, n, flags);
    GROVE_CUDA_CHECK_LAUNCH("hit_flags_kernel");
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(temp, cub_bytes, flags, offsets, static_cast<int>(n), stream));
    int32_t last_off = 0, last_flag = 0;
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&last_off, offsets + n - 1, 4, cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&last_flag, flags + n - 1, 4, cudaMemcpyDeviceToHost, stream));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
    const int64_t count = static_cast<int64_t>(last_off) + last_flag;
    if (out) {
        secondary_kernel<<<grid_for(n * p.samples, 256), 256, 0, stream>>>(m, primary, hits, n, offsets, p, out);
        GROVE_CUDA_CHECK_LAUNCH("secondary_kernel");
    }
    return count * p.samples;
}

}  // namespace grove::cuda
