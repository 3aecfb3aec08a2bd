// Morton codes of primitive centroids, normalised to the centroid bounds (30- and 63-bit).
#pragma once
#include <cstdint>

#include "src/core/math.hpp"

namespace grove {

GROVE_HD uint32_t expand_bits_10(uint32_t v) {
    v &= 0x3ffu;
    v = (v | (v << 16)) & 0x030000ffu;
    v = (v | (v << 8)) & 0x0300f00fu;
    v = (v | (v << 4)) & 0x030c30c3u;
    v = (v | (v << 2)) & 0x09249249u;
    return v;
}

GROVE_HD uint64_t expand_bits_21(uint64_t v) {
    v &= 0x1fffffull;
    v = (v | (v << 32)) & 0x1f00000000ffffull;
    v = (v | (v << 16)) & 0x1f0000ff0000ffull;
    v = (v | (v << 8)) & 0x100f00f00f00f00full;
    v = (v | (v << 4)) & 0x10c30c30c30c30c3ull;
    v = (v | (v << 2)) & 0x1249249249249249ull;
    return v;
}

// Maps centroids into the integer grid. scale = cells / extent, or 0 on a flat axis; it is
// computed once on the host (make_morton_frame) so both backends use the same floats.
struct MortonFrame {
    Vec3 lo;
    Vec3 scale;
};

GROVE_HD float morton_axis_scale(float cells, float lo, float hi) {
    const float extent = sub_rn(hi, lo);
    if (!(extent > 0.0f) || !is_finite(extent)) return 0.0f;
    const float s = div_rn(cells, extent);
    return is_finite(s) ? s : 0.0f;
}

GROVE_HD MortonFrame make_morton_frame(Aabb centroid_bounds, int bits_per_axis) {
    const float cells = static_cast<float>(1u << bits_per_axis);
    MortonFrame f;
    f.lo = centroid_bounds.lo;
    if (!is_finite(f.lo)) f.lo = {0, 0, 0};
    f.scale = {morton_axis_scale(cells, centroid_bounds.lo.x, centroid_bounds.hi.x),
               morton_axis_scale(cells, centroid_bounds.lo.y, centroid_bounds.hi.y),
               morton_axis_scale(cells, centroid_bounds.lo.z, centroid_bounds.hi.z)};
    return f;
}

// Clamped to [0, max_cell]; NaN maps to 0.
GROVE_HD uint32_t quantize(float c, float lo, float scale, uint32_t max_cell) {
    const float x = mul_rn(sub_rn(c, lo), scale);
    if (!(x > 0.0f)) return 0;
    if (x >= static_cast<float>(max_cell)) return max_cell;
    return static_cast<uint32_t>(x);
}

GROVE_HD uint32_t morton30(Vec3 c, const MortonFrame& f) {
    const uint32_t x = quantize(c.x, f.lo.x, f.scale.x, 1023u);
    const uint32_t y = quantize(c.y, f.lo.y, f.scale.y, 1023u);
    const uint32_t z = quantize(c.z, f.lo.z, f.scale.z, 1023u);
    return (expand_bits_10(x) << 2) | (expand_bits_10(y) << 1) | expand_bits_10(z);
}

GROVE_HD uint64_t morton63(Vec3 c, const MortonFrame& f) {
    const uint32_t m = (1u << 21) - 1u;
    const uint64_t x = quantize(c.x, f.lo.x, f.scale.x, m);
    const uint64_t y = quantize(c.y, f.lo.y, f.scale.y, m);
    const uint64_t z = quantize(c.z, f.lo.z, f.scale.z, m);
    return (expand_bits_21(x) << 2) | (expand_bits_21(y) << 1) | expand_bits_21(z);
}

template <class Key>
struct MortonTraits;
template <>
struct MortonTraits<uint32_t> {
    static constexpr int bits = 30;
    static constexpr int bits_per_axis = 10;
    GROVE_HD static uint32_t encode(Vec3 c, const MortonFrame& f) { return morton30(c, f); }
};
template <>
struct MortonTraits<uint64_t> {
    static constexpr int bits = 63;
    static constexpr int bits_per_axis = 21;
    GROVE_HD static uint64_t encode(Vec3 c, const MortonFrame& f) { return morton63(c, f); }
};

// Stage 1, per triangle: its box and the Morton code of the box centre.
template <class Key>
GROVE_HD Key morton_of_box(Aabb box, const MortonFrame& f) {
    return MortonTraits<Key>::encode(box_center(box), f);
}

}  // namespace grove
