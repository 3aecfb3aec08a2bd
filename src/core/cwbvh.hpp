// Traversal of the compressed 8-wide BVH of Ylitie, Karras and Laine 2017, written once for
// the CPU backend and the GPU kernel. A stack entry is a node group: the base index of a
// node's inner children and, in bits 24-31, those of them that the ray hit (with the node's
// imask in bits 0-7), so one entry holds up to eight postponed children without their
// distances. Triangle hits go in bits 0-23 of a triangle group.
#pragma once
#include <cstdint>
#include <cstring>

#include "grove/bvh.hpp"
#include "src/core/traverse.hpp"

namespace grove {

GROVE_HD int cw_msb(uint32_t x) {  // x != 0
#if GROVE_ON_DEVICE
    return 31 - __clz(static_cast<int>(x));
#else
    return 31 - __builtin_clz(x);
#endif
}
GROVE_HD uint32_t cw_popc(uint32_t x) {
#if GROVE_ON_DEVICE
    return static_cast<uint32_t>(__popc(x));
#else
    return static_cast<uint32_t>(__builtin_popcount(x));
#endif
}
// 2^(e - 127) for a biased exponent e in 1..254.
GROVE_HD float cw_exp2(uint32_t e) {
#if GROVE_ON_DEVICE
    return __int_as_float(static_cast<int>(e << 23));
#else
    const uint32_t bits = e << 23;
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
#endif
}

// The node as the kernels read it: twenty 32-bit words (five 16-byte loads), little-endian:
// 0-2 p, 3 ex | ey << 8 | ez << 16 | imask << 24, 4 child_base, 5 tri_base, 6-7 meta,
// 8-9 qlo_x, 10-11 qlo_y, 12-13 qlo_z, 14-15 qhi_x, 16-17 qhi_y, 18-19 qhi_z.
struct CwbvhWords {
    uint32_t w[20];
};
static_assert(sizeof(CwbvhWords) == sizeof(CwbvhNode), "CwbvhWords mirrors CwbvhNode");

GROVE_HD float cw_as_float(uint32_t bits) {
#if GROVE_ON_DEVICE
    return __uint_as_float(bits);
#else
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
#endif
}

// Byte k of a word, as the float 2^23 + 256 * byte: one PRMT on the device instead of an I2F
// (a quarter-rate conversion), exact on both.
GROVE_HD float cw_byte_float(uint32_t word, int k) {
#if GROVE_ON_DEVICE
    return __uint_as_float(__byte_perm(word, 0x4B000000u, 0x7404u | (static_cast<uint32_t>(k) << 4)));
#else
    return cw_as_float(0x4B000000u | (((word >> (8 * k)) & 0xFFu) << 8));
#endif
}

// With f = 2^23 + 256 q, a plane's distance is (p + q 2^e - org) * inv = f * (step / 256) +
// ((p - org) * inv - 2^15 step), one FMA, step = 2^e * inv. Its rounding error is bounded by the
// operands' size, not the result's, so each axis's interval is widened by 8 ulp of
// |p - org| * |inv| + 2^15 |step| (covering the subtraction, the products, the sums and the
// reciprocal), plus a tiny absolute term for steps in the denormal range: the test is
// conservative, and the quantized boxes already contain the true ones, so no box that the
// ray touches is culled. The widening is 1/64 of a quantization step (~6e-5 of the extent).
constexpr float cwbvh_margin = 4.76837158203125e-07f;  // 8 * 2^-24
constexpr float cwbvh_tiny = 1e-35f;

struct CwbvhAxis {
    float step;    // 2^e * inv / 256
    float lo, hi;  // (p - org) * inv - 2^15 * 2^e * inv, widened down and up
};
GROVE_HD CwbvhAxis cwbvh_axis(float p, uint32_t e, float org, float inv) {
    const float a = (p - org) * inv;
    const float step = cw_exp2(e) * inv;  // exact, unless it underflows
    const float base = a - 32768.0f * step;
    const float err = cwbvh_margin * (fabsf(a) + 32768.0f * fabsf(step)) + cwbvh_tiny;
    return {step * 0.00390625f, base - err, base + err};
}

// Tests the node's eight child boxes against [tmin, tmax]. Returns the hit mask: inner
// children at bit 24 + (slot ^ oct_inv), leaf triangles at their offsets in bits 0-23.
// Per node, the near and far planes are picked per axis for four children at once (a
// negative inverse makes hi the near plane), and the meta bytes are decoded four at a time
// (Ylitie et al.'s SWAR form).
GROVE_HD uint32_t cwbvh_intersect_children(const CwbvhWords& n, const RayBoxPre& pre, uint32_t oct_inv, float tmin,
                                           float tmax) {
    const uint32_t e = n.w[3];
    const CwbvhAxis ax = cwbvh_axis(cw_as_float(n.w[0]), e & 0xFFu, pre.org.x, pre.inv_dir.x);
    const CwbvhAxis ay = cwbvh_axis(cw_as_float(n.w[1]), (e >> 8) & 0xFFu, pre.org.y, pre.inv_dir.y);
    const CwbvhAxis az = cwbvh_axis(cw_as_float(n.w[2]), (e >> 16) & 0xFFu, pre.org.z, pre.inv_dir.z);
    const bool nx = pre.inv_dir.x < 0.0f, ny = pre.inv_dir.y < 0.0f, nz = pre.inv_dir.z < 0.0f;
    const uint32_t oct_inv4 = oct_inv * 0x01010101u;
    uint32_t hits = 0;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
    for (int half = 0; half < 2; ++half) {
        const uint32_t meta4 = n.w[6 + half];
        const uint32_t is_inner4 = (meta4 & (meta4 << 1)) & 0x10101010u;  // offset field 24..31
        const uint32_t inner_mask4 = (is_inner4 >> 4) * 0xFFu;
        const uint32_t bit_index4 = (meta4 ^ (oct_inv4 & inner_mask4)) & 0x1F1F1F1Fu;
        const uint32_t child_bits4 = (meta4 >> 5) & 0x07070707u;
        const uint32_t lx = n.w[8 + half], hx = n.w[14 + half];
        const uint32_t ly = n.w[10 + half], hy = n.w[16 + half];
        const uint32_t lz = n.w[12 + half], hz = n.w[18 + half];
        const uint32_t near_x = nx ? hx : lx, far_x = nx ? lx : hx;
        const uint32_t near_y = ny ? hy : ly, far_y = ny ? ly : hy;
        const uint32_t near_z = nz ? hz : lz, far_z = nz ? lz : hz;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
        for (int k = 0; k < 4; ++k) {
            const float tnx = cw_byte_float(near_x, k) * ax.step + ax.lo;
            const float tfx = cw_byte_float(far_x, k) * ax.step + ax.hi;
            const float tny = cw_byte_float(near_y, k) * ay.step + ay.lo;
            const float tfy = cw_byte_float(far_y, k) * ay.step + ay.hi;
            const float tnz = cw_byte_float(near_z, k) * az.step + az.lo;
            const float tfz = cw_byte_float(far_z, k) * az.step + az.hi;
            const float tn = max_f(max_f(tnx, tny), max_f(tnz, tmin));
            const float tf = min_f(min_f(tfx, tfy), min_f(tfz, tmax));
            if (tn <= tf) {  // empty slots have no child bits
                const uint32_t child_bits = (child_bits4 >> (8 * k)) & 0xFFu;
                const uint32_t bit_index = (bit_index4 >> (8 * k)) & 0xFFu;
                hits |= child_bits << bit_index;
            }
        }
    }
    return hits;
}

// The octant bits, inverted: bit 2 set for dir.x >= 0 (y: bit 1, z: bit 0). Children are
// visited in decreasing slot ^ oct_inv, i.e. slot (7 ^ oct_inv) first.
GROVE_HD uint32_t cwbvh_oct_inv(const Ray& r) {
    return (r.dir.x < 0.0f ? 0u : 4u) | (r.dir.y < 0.0f ? 0u : 2u) | (r.dir.z < 0.0f ? 0u : 1u);
}

// Closest hit (or any hit) through the wide tree; the stack holds at most depth - 1 groups.
template <bool AnyHit, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_cwbvh(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    const uint32_t oct_inv = cwbvh_oct_inv(ray);
    Hit hit = miss_hit(ray);
    uint32_t stack_base[traversal_stack_size], stack_bits[traversal_stack_size];
    int sp = 0;
    // The root, as the one hit child of a virtual parent with imask 0.
    uint32_t node_base = 0, node_bits = 0x80000000u;
    for (;;) {
        uint32_t tri_base = 0, tri_bits = 0;
        if (node_bits > 0x00FFFFFFu) {
            const int bit = cw_msb(node_bits);
            const uint32_t imask = node_bits & 0xFFu;
            node_bits &= ~(1u << bit);
            if (node_bits > 0x00FFFFFFu) {
                stack_base[sp] = node_base;
                stack_bits[sp++] = node_bits;
            }
            const uint32_t slot = static_cast<uint32_t>(bit - 24) ^ oct_inv;
            const uint32_t index = node_base + cw_popc(imask & ((1u << slot) - 1u));
            const CwbvhWords n = load_node(static_cast<int32_t>(index));
            const uint32_t h = cwbvh_intersect_children(n, bpre, oct_inv, ray.tmin, hit.t);
            node_base = n.w[4];
            node_bits = (h & 0xFF000000u) | (n.w[3] >> 24);
            tri_base = n.w[5];
            tri_bits = h & 0x00FFFFFFu;
        }
        while (tri_bits) {
            const int b = cw_msb(tri_bits);
            tri_bits &= ~(1u << b);
            if (intersect_tri(static_cast<int32_t>(tri_base) + b, load_tri, ray, tpre, hit) && AnyHit) return hit;
        }
        if (node_bits <= 0x00FFFFFFu) {
            if (sp == 0) break;
            --sp;
            node_base = stack_base[sp];
            node_bits = stack_bits[sp];
        }
    }
    return hit;
}

struct DirectCwbvhLoader {
    const CwbvhNode* nodes;
    GROVE_HD CwbvhWords operator()(int32_t i) const {
        CwbvhWords w;
        std::memcpy(&w, nodes + i, sizeof w);
        return w;
    }
};

}  // namespace grove
