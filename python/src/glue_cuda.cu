// CUDA loops of the Python bindings: ray packing with validation, hit unpacking, and the hit
// records the secondary generator reads. Every launch is asynchronous on the caller's stream.
#include <cuda_runtime.h>

#include "grove/cuda.hpp"
#include "python/src/glue.hpp"

namespace grove::py {
namespace {

constexpr int block = 256;

int grid_for(int64_t n) {
    const int64_t g = (n + block - 1) / block;
    return static_cast<int>(g < 65535 ? (g > 0 ? g : 1) : 65535);
}

__device__ __forceinline__ int64_t first_index() { return blockIdx.x * int64_t(blockDim.x) + threadIdx.x; }
__device__ __forceinline__ int64_t stride() { return int64_t(gridDim.x) * blockDim.x; }

// 0 when the ray is valid, else the BadReason (the checks of grove::validate_rays).
__device__ __forceinline__ uint64_t ray_problem(const Ray& r) {
    const bool finite = isfinite(r.org.x) && isfinite(r.org.y) && isfinite(r.org.z) && isfinite(r.dir.x) &&
                        isfinite(r.dir.y) && isfinite(r.dir.z) && !isnan(r.tmin) && !isnan(r.tmax);
    if (!finite) return bad_ray_not_finite;
    if (r.dir.x == 0.0f && r.dir.y == 0.0f && r.dir.z == 0.0f) return bad_ray_zero_dir;
    return 0;
}

__global__ void pack_rays_kernel(const float* org, const float* dir, RangeSource tmin, RangeSource tmax, int64_t n,
                                 Ray* out, unsigned long long* bad) {
    for (int64_t i = first_index(); i < n; i += stride()) {
        Ray r{{org[3 * i], org[3 * i + 1], org[3 * i + 2]}, tmin.arr ? tmin.arr[i] : tmin.value,
              {dir[3 * i], dir[3 * i + 1], dir[3 * i + 2]}, tmax.arr ? tmax.arr[i] : tmax.value};
        if (const uint64_t p = ray_problem(r)) {
            atomicMin(bad, static_cast<unsigned long long>((static_cast<uint64_t>(i) << 2) | p));
            r = Ray{{0, 0, 0}, 1.0f, {1, 0, 0}, 0.0f};  // empty_ray: an empty range, a miss
        }
        reinterpret_cast<float4*>(out + i)[0] = make_float4(r.org.x, r.org.y, r.org.z, r.tmin);
        reinterpret_cast<float4*>(out + i)[1] = make_float4(r.dir.x, r.dir.y, r.dir.z, r.tmax);
    }
}

__global__ void check_rays_kernel(const Ray* rays, int64_t n, unsigned long long* bad) {
    for (int64_t i = first_index(); i < n; i += stride())
        if (const uint64_t p = ray_problem(rays[i]))
            atomicMin(bad, static_cast<unsigned long long>((static_cast<uint64_t>(i) << 2) | p));
}

__global__ void unpack_hits_kernel(const Hit* hits, int64_t n, float* t, int32_t* prim, float* u, float* v) {
    for (int64_t i = first_index(); i < n; i += stride()) {
        const float4 h = reinterpret_cast<const float4*>(hits)[i];
        t[i] = h.x;
        prim[i] = __float_as_int(h.y);
        u[i] = h.z;
        v[i] = h.w;
    }
}

__global__ void unpack_occluded_kernel(const Hit* hits, int64_t n, bool* out) {
    for (int64_t i = first_index(); i < n; i += stride()) out[i] = hits[i].prim >= 0;
}

__global__ void pack_hits_kernel(const float* t, const int32_t* prim, int64_t n, int64_t triangle_count, Hit* out,
                                 unsigned long long* count, unsigned long long* bad) {
    for (int64_t i = first_index(); i < n; i += stride()) {
        Hit h{t[i], prim[i], 0.0f, 0.0f};
        if (h.prim < -1 || h.prim >= triangle_count || (h.prim >= 0 && !isfinite(h.t))) {
            atomicMin(bad, static_cast<unsigned long long>((static_cast<uint64_t>(i) << 2) | bad_hit_prim));
            h.prim = -1;
        }
        if (h.prim >= 0) atomicAdd(count, 1ull);
        out[i] = h;
    }
}

}  // namespace

void pack_rays_cuda(const float* org, const float* dir, RangeSource tmin, RangeSource tmax, int64_t n, Ray* out,
                    unsigned long long* bad, cudaStream_t stream) {
    if (n <= 0) return;
    pack_rays_kernel<<<grid_for(n), block, 0, stream>>>(org, dir, tmin, tmax, n, out, bad);
    GROVE_CUDA_CHECK_LAUNCH("pack_rays_kernel");
}

void check_rays_cuda(const Ray* rays, int64_t n, unsigned long long* bad, cudaStream_t stream) {
    if (n <= 0) return;
    check_rays_kernel<<<grid_for(n), block, 0, stream>>>(rays, n, bad);
    GROVE_CUDA_CHECK_LAUNCH("check_rays_kernel");
}

void unpack_hits_cuda(const Hit* hits, int64_t n, float* t, int32_t* prim, float* u, float* v, cudaStream_t stream) {
    if (n <= 0) return;
    unpack_hits_kernel<<<grid_for(n), block, 0, stream>>>(hits, n, t, prim, u, v);
    GROVE_CUDA_CHECK_LAUNCH("unpack_hits_kernel");
}

void unpack_occluded_cuda(const Hit* hits, int64_t n, bool* out, cudaStream_t stream) {
    if (n <= 0) return;
    unpack_occluded_kernel<<<grid_for(n), block, 0, stream>>>(hits, n, out);
    GROVE_CUDA_CHECK_LAUNCH("unpack_occluded_kernel");
}

void pack_hits_cuda(const float* t, const int32_t* prim, int64_t n, int64_t triangle_count, Hit* out,
                    unsigned long long* count, unsigned long long* bad, cudaStream_t stream) {
    if (n <= 0) return;
    pack_hits_kernel<<<grid_for(n), block, 0, stream>>>(t, prim, n, triangle_count, out, count, bad);
    GROVE_CUDA_CHECK_LAUNCH("pack_hits_kernel");
}

}  // namespace grove::py
