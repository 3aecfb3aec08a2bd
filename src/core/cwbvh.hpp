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

// The plane distances are computed as q * (2^e * inv) + (p - org) * inv, the form that
// needs one FMA per plane. That form's rounding error is bounded by the operands' size, not
// the result's, so each axis's interval is widened by 8 ulp of |p - org| * |inv| + 255 * |step|
// (covering the subtraction, both products, the sum and the reciprocal): the test is
// conservative, and the quantized boxes already contain the true ones, so no box that the
// ray touches is culled. The widening is ~5e-7 of the node's extent.
constexpr float cwbvh_margin = 4.76837158203125e-07f;  // 8 * 2^-24

struct CwbvhAxis {
    float step;    // 2^e * inv
    float lo, hi;  // (p - org) * inv, widened down and up
};
GROVE_HD CwbvhAxis cwbvh_axis(float p, uint32_t e, float org, float inv) {
    const float a = (p - org) * inv;
    const float step = cw_exp2(e) * inv;  // exact: a power of two times inv
    const float err = cwbvh_margin * (fabsf(a) + 255.0f * fabsf(step));
    return {step, a - err, a + err};
}

// Tests the node's eight child boxes against [tmin, tmax]. Returns the hit mask: inner
// children at bit 24 + (slot ^ oct_inv), leaf triangles at their offsets in bits 0-23.
GROVE_HD uint32_t cwbvh_intersect_children(const CwbvhNode& n, const RayBoxPre& pre, uint32_t oct_inv, float tmin,
                                           float tmax) {
    const CwbvhAxis ax = cwbvh_axis(n.px, n.ex, pre.org.x, pre.inv_dir.x);
    const CwbvhAxis ay = cwbvh_axis(n.py, n.ey, pre.org.y, pre.inv_dir.y);
    const CwbvhAxis az = cwbvh_axis(n.pz, n.ez, pre.org.z, pre.inv_dir.z);
    // For a negative inverse the hi plane is the near one.
    const bool nx = pre.inv_dir.x < 0.0f, ny = pre.inv_dir.y < 0.0f, nz = pre.inv_dir.z < 0.0f;
    uint32_t hits = 0;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
    for (int k = 0; k < 8; ++k) {
        const uint32_t meta = n.meta[k];
        const float lx = n.qlo_x[k], hx = n.qhi_x[k];
        const float ly = n.qlo_y[k], hy = n.qhi_y[k];
        const float lz = n.qlo_z[k], hz = n.qhi_z[k];
        const float near_x = (nx ? hx : lx) * ax.step + ax.lo, far_x = (nx ? lx : hx) * ax.step + ax.hi;
        const float near_y = (ny ? hy : ly) * ay.step + ay.lo, far_y = (ny ? ly : hy) * ay.step + ay.hi;
        const float near_z = (nz ? hz : lz) * az.step + az.lo, far_z = (nz ? lz : hz) * az.step + az.hi;
        const float tn = max_f(max_f(near_x, near_y), max_f(near_z, tmin));
        const float tf = min_f(min_f(far_x, far_y), min_f(far_z, tmax));
        if (meta != 0 && tn <= tf) {
            const bool inner = (meta & 0x18u) == 0x18u;  // offset field 24..31
            const uint32_t bit = inner ? ((meta ^ oct_inv) & 0x1Fu) : (meta & 0x1Fu);
            hits |= (meta >> 5) << bit;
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
            const CwbvhNode n = load_node(static_cast<int32_t>(index));
            const uint32_t h = cwbvh_intersect_children(n, bpre, oct_inv, ray.tmin, hit.t);
            node_base = n.child_base;
            node_bits = (h & 0xFF000000u) | n.imask;
            tri_base = n.tri_base;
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
    GROVE_HD CwbvhNode operator()(int32_t i) const { return nodes[i]; }
};

}  // namespace grove
