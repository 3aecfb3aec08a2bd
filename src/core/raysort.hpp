// Ray sorting keys (Aila & Laine 2009's framework sorted rays on the CPU by a 6-D Morton
// code of origin and direction): 10 bits per coordinate, origin in the scene box, direction
// in [-1, 1]^3, interleaved into 60 bits. Rays that are near in both land next to each other.
#pragma once
#include <cstdint>

#include "grove/error.hpp"
#include "src/core/morton.hpp"

namespace grove {

constexpr int ray_key_bits = 60;

// Spreads 10 bits to every 6th bit (bit i goes to bit 6 i).
GROVE_HD uint64_t expand_bits_10_by_6(uint32_t v) {
    uint64_t r = 0;
    for (int i = 0; i < 10; ++i) r |= static_cast<uint64_t>((v >> i) & 1u) << (6 * i);
    return r;
}

// The frame maps origins into [0, 1024) per axis (make_morton_frame(scene box, 10)).
GROVE_HD uint64_t ray_sort_key(const Ray& r, const MortonFrame& origin_frame) {
    const uint32_t ox = quantize(r.org.x, origin_frame.lo.x, origin_frame.scale.x, 1023u);
    const uint32_t oy = quantize(r.org.y, origin_frame.lo.y, origin_frame.scale.y, 1023u);
    const uint32_t oz = quantize(r.org.z, origin_frame.lo.z, origin_frame.scale.z, 1023u);
    // Directions need not be unit length: scale by the largest component into [-1, 1].
    const float m = fmaxf(fabsf(r.dir.x), fmaxf(fabsf(r.dir.y), fabsf(r.dir.z)));
    const float inv = m > 0.0f && is_finite(m) ? div_rn(512.0f, m) : 0.0f;
    const uint32_t dx = quantize(r.dir.x, -m, inv, 1023u);
    const uint32_t dy = quantize(r.dir.y, -m, inv, 1023u);
    const uint32_t dz = quantize(r.dir.z, -m, inv, 1023u);
    // Direction first: a warp then shares an octant, which matters more than the origin.
    return (expand_bits_10_by_6(dx) << 5) | (expand_bits_10_by_6(dy) << 4) | (expand_bits_10_by_6(dz) << 3) |
           (expand_bits_10_by_6(ox) << 2) | (expand_bits_10_by_6(oy) << 1) | expand_bits_10_by_6(oz);
}

// The argument rules of both backends' sort_rays (host code). False: nothing to sort.
inline bool check_sort_rays_args(const Ray* rays, int64_t n, const Ray* out, const int32_t* order) {
    if (n < 0 || n > INT32_MAX) throw Error("sort_rays: the ray count must be in [0, 2^31)");
    if (n == 0) return false;
    if (!rays || !out || !order) throw Error("sort_rays: null pointer");
    if (rays == out) throw Error("sort_rays: out must not alias the input");
    return true;
}

}  // namespace grove
