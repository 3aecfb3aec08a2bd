// Loops behind the Python bindings that the C++ API does not offer: packing separate origin,
// direction and range arrays into grove::Ray records, unpacking grove::Hit records into
// separate t / prim / u / v arrays, and input checks on device memory. The CPU versions live in
// glue_cpu.cpp, the CUDA ones in glue_cuda.cu (asynchronous on the given stream).
#pragma once
#include <cstdint>
#include <vector>

#include "grove/mesh.hpp"
#include "grove/types.hpp"

#if GROVE_WITH_CUDA
#include <cuda_runtime_api.h>
#endif

namespace grove::py {

// A ray's tmin or tmax: one value per ray (arr) or one for all (value).
struct RangeSource {
    const float* arr = nullptr;
    float value = 0;
};

// An invalid input element, reported as (index << 2) | reason; the smallest one wins.
enum BadReason : uint64_t {
    bad_ray_not_finite = 1,  // NaN or Inf origin or direction, or a NaN range
    bad_ray_zero_dir = 2,    // zero direction
    bad_hit_prim = 3,        // a hit's prim is out of range for the mesh, or its t not finite
};
constexpr uint64_t no_bad = ~uint64_t(0);
inline uint64_t bad_code(int64_t index, BadReason r) { return (static_cast<uint64_t>(index) << 2) | r; }

// The ray that replaces an invalid one on the device: an empty range, so every kernel misses.
constexpr Ray empty_ray = {{0, 0, 0}, 1.0f, {1, 0, 0}, 0.0f};

// --- CPU (TBB) ---
void pack_rays_cpu(const float* org, const float* dir, RangeSource tmin, RangeSource tmax, int64_t n, Ray* out);
// False if some ray would fail grove::validate_rays (which then names the first one).
bool rays_valid_cpu(const Ray* rays, int64_t n);
void unpack_hits_cpu(const Hit* hits, int64_t n, float* t, int32_t* prim, float* u, float* v);
void unpack_occluded_cpu(const Hit* hits, int64_t n, bool* out);

// AO shading as grove::render does it: sky gradient where the primary ray missed, else the
// fraction of unoccluded samples^0.8. `occluded` holds the any-hit results of the AO rays:
// `samples` per primary hit, in pixel order.
void shade_ao(const Hit* primary, int64_t width, int64_t height, const Hit* occluded, int samples, uint8_t* image);
// Primary shading as grove::render does it: grey by |cos| between the ray and the face.
void shade_primary(const MeshView& mesh, const Ray* rays, const Hit* hits, int64_t width, int64_t height,
                   uint8_t* image);

#if GROVE_WITH_CUDA
// --- CUDA (glue_cuda.cu); `bad` and `count` are device words the caller initialises ---
// Packs rays; invalid ones become empty_ray and are reported through atomicMin on *bad.
void pack_rays_cuda(const float* org, const float* dir, RangeSource tmin, RangeSource tmax, int64_t n, Ray* out,
                    unsigned long long* bad, cudaStream_t stream);
// Reports the first invalid ray of a packed batch through *bad (rays are left as they are).
void check_rays_cuda(const Ray* rays, int64_t n, unsigned long long* bad, cudaStream_t stream);
void unpack_hits_cuda(const Hit* hits, int64_t n, float* t, int32_t* prim, float* u, float* v, cudaStream_t stream);
void unpack_occluded_cuda(const Hit* hits, int64_t n, bool* out, cudaStream_t stream);
// Hit records from t and prim (u = v = 0) for the secondary generator; counts the hits in
// *count and reports a prim outside [-1, triangle_count) or a non-finite t of a hit in *bad.
void pack_hits_cuda(const float* t, const int32_t* prim, int64_t n, int64_t triangle_count, Hit* out,
                    unsigned long long* count, unsigned long long* bad, cudaStream_t stream);
#endif

}  // namespace grove::py
