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
    // A bit count without POPCNT (the host build targets baseline x86-64, where
    // __builtin_popcount is a library call).
    x = x - ((x >> 1) & 0x55555555u);
    x = (x & 0x33333333u) + ((x >> 2) & 0x33333333u);
    return (((x + (x >> 4)) & 0x0F0F0F0Fu) * 0x01010101u) >> 24;
#endif
}
// 2^(e - 127) for a biased exponent e in 1..254.
GROVE_HD float cw_exp2(uint32_t e) { return bits_float(e << 23); }

// The node as the kernels read it: twenty 32-bit words (five 16-byte loads), little-endian:
// 0-2 p, 3 ex | ey << 8 | ez << 16 | imask << 24, 4 child_base, 5 tri_base, 6-7 meta,
// 8-9 qlo_x, 10-11 qlo_y, 12-13 qlo_z, 14-15 qhi_x, 16-17 qhi_y, 18-19 qhi_z.
struct CwbvhWords {
    uint32_t w[20];
};
static_assert(sizeof(CwbvhWords) == sizeof(CwbvhNode), "CwbvhWords mirrors CwbvhNode");

// Byte k of a word, as the float 2^23 + 256 * byte: one PRMT on the device instead of an I2F
// (a quarter-rate conversion), exact on both.
GROVE_HD float cw_byte_float(uint32_t word, int k) {
#if GROVE_ON_DEVICE
    return __uint_as_float(__byte_perm(word, 0x4B000000u, 0x7404u | (static_cast<uint32_t>(k) << 4)));
#else
    return bits_float(0x4B000000u | (((word >> (8 * k)) & 0xFFu) << 8));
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

// A node's planes for one ray: per axis the step and widened base, and whether hi is near.
struct CwbvhFrame {
    CwbvhAxis x, y, z;
    bool nx, ny, nz;
};
GROVE_HD CwbvhFrame cwbvh_frame(const CwbvhWords& n, const RayBoxPre& pre) {
    const uint32_t e = n.w[3];
    return {cwbvh_axis(bits_float(n.w[0]), e & 0xFFu, pre.org.x, pre.inv_dir.x),
            cwbvh_axis(bits_float(n.w[1]), (e >> 8) & 0xFFu, pre.org.y, pre.inv_dir.y),
            cwbvh_axis(bits_float(n.w[2]), (e >> 16) & 0xFFu, pre.org.z, pre.inv_dir.z),
            pre.inv_dir.x < 0.0f,
            pre.inv_dir.y < 0.0f,
            pre.inv_dir.z < 0.0f};
}

// Tests the node's eight child boxes against [tmin, tmax]. Returns the hit mask: inner
// children at bit 24 + (slot ^ oct_inv), leaf triangles at their offsets in bits 0-23.
// Per node, the near and far planes are picked per axis for four children at once (a
// negative inverse makes hi the near plane), and the meta bytes are decoded four at a time
// (Ylitie et al.'s SWAR form).
// Four meta bytes decoded at once (Ylitie et al.'s SWAR form): inner_mask4 0xFF in the bytes of
// inner children (offset field 24..31), each child's hit bit index (inner: 24 + slot ^ oct_inv)
// and its bits (inner: 1; leaf: the unary triangle count; empty: 0).
struct CwbvhMeta4 {
    uint32_t inner_mask4, bit_index4, child_bits4;
};
GROVE_HD CwbvhMeta4 cwbvh_meta4(uint32_t meta4, uint32_t oct_inv4) {
    const uint32_t is_inner4 = (meta4 & (meta4 << 1)) & 0x10101010u;
    const uint32_t inner_mask4 = (is_inner4 >> 4) * 0xFFu;
    return {inner_mask4, (meta4 ^ (oct_inv4 & inner_mask4)) & 0x1F1F1F1Fu, (meta4 >> 5) & 0x07070707u};
}

// The hit leaf slots of a node: their entry distances and which slots they are, so that the
// traversal takes them nearest first and skips those beyond the hit found so far.
struct CwbvhLeaves {
    float t[8];
    uint32_t mask;   // bit s: slot s is a leaf the ray hit
    uint32_t inner;  // bit s: slot s is an inner child the ray hit
};

GROVE_HD uint32_t cwbvh_intersect_children(const CwbvhWords& n, const RayBoxPre& pre, uint32_t oct_inv, float tmin,
                                           float tmax, CwbvhLeaves& leaves) {
    const CwbvhFrame f = cwbvh_frame(n, pre);
    const CwbvhAxis &ax = f.x, &ay = f.y, &az = f.z;
    const bool nx = f.nx, ny = f.ny, nz = f.nz;
    const uint32_t oct_inv4 = oct_inv * 0x01010101u;
    uint32_t hits = 0;
    leaves.mask = 0;
    leaves.inner = 0;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
    for (int half = 0; half < 2; ++half) {
        const CwbvhMeta4 m = cwbvh_meta4(n.w[6 + half], oct_inv4);
        const uint32_t inner_mask4 = m.inner_mask4, bit_index4 = m.bit_index4, child_bits4 = m.child_bits4;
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
            const float tn = span_begin(tnx, tny, tnz, tmin);
            const float tf = span_end(tfx, tfy, tfz, tmax);
            leaves.t[4 * half + k] = tn;
            if (tn <= tf * box_far_scale) {  // as ray_box; empty slots have no child bits
                const uint32_t child_bits = (child_bits4 >> (8 * k)) & 0xFFu;
                const uint32_t bit_index = (bit_index4 >> (8 * k)) & 0xFFu;
                if ((inner_mask4 >> (8 * k)) & 1u) {
                    hits |= child_bits << bit_index;
                    leaves.inner |= 1u << (4 * half + k);
                } else if (child_bits) {
                    leaves.mask |= 1u << (4 * half + k);
                }
            }
        }
    }
    return hits;
}

#if GROVE_HOST_SSE
// The host's form of cwbvh_intersect_children: four children per SSE register (bytes widened
// to floats exactly), the same planes and widening as the scalar test, unfused products and
// sums, which the widening covers. Hits may differ from the scalar test's only for boxes
// within the widening, and those are conservative either way.
inline uint32_t cwbvh_intersect_children_sse(const CwbvhWords& n, const RayBoxPre& pre, uint32_t oct_inv, float tmin,
                                             float tmax, CwbvhLeaves& leaves) {
    const CwbvhFrame f = cwbvh_frame(n, pre);
    const CwbvhAxis &ax = f.x, &ay = f.y, &az = f.z;
    const bool nx = f.nx, ny = f.ny, nz = f.nz;
    const uint32_t oct_inv4 = oct_inv * 0x01010101u;
    const __m128i zero = _mm_setzero_si128();
    // The planes as 2^23 + 256 q (cw_byte_float's value), four per register.
    auto planes = [&](uint32_t word) {
        const __m128i b8 = _mm_cvtsi32_si128(static_cast<int>(word));
        const __m128i b32 = _mm_unpacklo_epi16(_mm_unpacklo_epi8(b8, zero), zero);
        return _mm_castsi128_ps(_mm_or_si128(_mm_slli_epi32(b32, 8), _mm_set1_epi32(0x4B000000)));
    };
    const __m128 sx = _mm_set1_ps(ax.step), sy = _mm_set1_ps(ay.step), sz = _mm_set1_ps(az.step);
    const __m128 lox = _mm_set1_ps(ax.lo), loy = _mm_set1_ps(ay.lo), loz = _mm_set1_ps(az.lo);
    const __m128 hix = _mm_set1_ps(ax.hi), hiy = _mm_set1_ps(ay.hi), hiz = _mm_set1_ps(az.hi);
    const __m128 vmin = _mm_set1_ps(tmin), vmax = _mm_set1_ps(tmax);
    uint32_t hits = 0;
    leaves.mask = 0;
    leaves.inner = 0;
    for (int half = 0; half < 2; ++half) {
        const uint32_t meta4 = n.w[6 + half];
        const uint32_t lx = n.w[8 + half], hx = n.w[14 + half];
        const uint32_t ly = n.w[10 + half], hy = n.w[16 + half];
        const uint32_t lz = n.w[12 + half], hz = n.w[18 + half];
        const __m128 tnx = _mm_add_ps(_mm_mul_ps(planes(nx ? hx : lx), sx), lox);
        const __m128 tfx = _mm_add_ps(_mm_mul_ps(planes(nx ? lx : hx), sx), hix);
        const __m128 tny = _mm_add_ps(_mm_mul_ps(planes(ny ? hy : ly), sy), loy);
        const __m128 tfy = _mm_add_ps(_mm_mul_ps(planes(ny ? ly : hy), sy), hiy);
        const __m128 tnz = _mm_add_ps(_mm_mul_ps(planes(nz ? hz : lz), sz), loz);
        const __m128 tfz = _mm_add_ps(_mm_mul_ps(planes(nz ? lz : hz), sz), hiz);
        const __m128 tn = _mm_max_ps(_mm_max_ps(tnx, tny), _mm_max_ps(tnz, vmin));
        const __m128 tf = _mm_min_ps(_mm_min_ps(tfx, tfy), _mm_min_ps(tfz, vmax));
        int mask = _mm_movemask_ps(_mm_cmple_ps(tn, _mm_mul_ps(tf, _mm_set1_ps(box_far_scale))));
        if (!mask) continue;
        _mm_storeu_ps(leaves.t + 4 * half, tn);
        const CwbvhMeta4 m = cwbvh_meta4(meta4, oct_inv4);
        const uint32_t inner_mask4 = m.inner_mask4, bit_index4 = m.bit_index4, child_bits4 = m.child_bits4;
        while (mask) {
            const int k = __builtin_ctz(static_cast<unsigned>(mask));
            mask &= mask - 1;
            const uint32_t child_bits = (child_bits4 >> (8 * k)) & 0xFFu;
            if ((inner_mask4 >> (8 * k)) & 1u) {
                hits |= child_bits << ((bit_index4 >> (8 * k)) & 0xFFu);
                leaves.inner |= 1u << (4 * half + k);
            } else if (child_bits) {
                leaves.mask |= 1u << (4 * half + k);
            }
        }
    }
    return hits;
}
#endif

// The octant bits, inverted: bit 2 set for dir.x >= 0 (y: bit 1, z: bit 0). Children are
// visited in decreasing slot ^ oct_inv, i.e. slot (7 ^ oct_inv) first.
GROVE_HD uint32_t cwbvh_oct_inv(const Ray& r) {
    return (r.dir.x < 0.0f ? 0u : 4u) | (r.dir.y < 0.0f ? 0u : 2u) | (r.dir.z < 0.0f ? 0u : 1u);
}

// The triangles of a node's hit bits (any order: the tie rule makes the result independent
// of it). Returns true when any_hit found one.
template <bool AnyHit, class TriLoader>
GROVE_HD bool intersect_tri_bits(uint32_t base, uint32_t bits, const TriLoader& load_tri, const Ray& ray,
                                 const RayTriPre& pre, Hit& hit) {
    while (bits) {
        const int b = cw_msb(bits);
        bits &= ~(1u << b);
        if (intersect_tri(static_cast<int32_t>(base) + b, load_tri, ray, pre, hit) && AnyHit) return true;
    }
    return false;
}
#if GROVE_HOST_SSE
// Host memory: contiguous runs of bits through the four-triangles-a-register leaf test.
template <bool AnyHit>
inline bool intersect_tri_bits(uint32_t base, uint32_t bits, const DirectTriLoader& lt, const Ray& ray,
                               const RayTriPre& pre, Hit& hit) {
    while (bits) {
        const int lo = __builtin_ctz(bits);
        const uint32_t run = bits >> lo;
        const int len = __builtin_ctz(~run);  // run < 2^24, so ~run has a zero bit
        bits &= ~(((len == 32 ? 0u : (1u << len)) - 1u) << lo);
        const int32_t first = static_cast<int32_t>(base) + lo;
        if (intersect_range_sse<AnyHit>(first, first + len, lt, ray, pre, hit) && AnyHit) return true;
    }
    return false;
}
#endif

// The slot among `mask` with the smallest (largest) t; static indices, so t stays in registers
// on the GPU. Ties go to the lowest slot.
// Returns the slot; ts its t (read here: a runtime index into t would move it to local memory).
template <bool Largest>
GROVE_HD int cwbvh_pick(const float t[8], uint32_t mask, float& ts) {
    int s = -1;
    ts = 0.0f;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
    for (int k = 0; k < 8; ++k)
        if (((mask >> k) & 1u) && (s < 0 || (Largest ? t[k] > ts : t[k] < ts))) s = k, ts = t[k];
    return s;
}

// A node's hit leaves, nearest first (Ylitie et al. test a node's triangles in one group;
// ordering them lets a near hit cull the farther leaves of the same node). Returns true when
// any_hit found one.
template <bool AnyHit, class TriLoader>
GROVE_HD bool cwbvh_intersect_leaves(const CwbvhWords& n, CwbvhLeaves& leaves, const TriLoader& load_tri,
                                     const Ray& ray, const RayTriPre& tpre, Hit& hit) {
    while (leaves.mask) {
        float ts;
        const int s = cwbvh_pick<false>(leaves.t, leaves.mask, ts);
        leaves.mask &= ~(1u << s);
        if (!AnyHit && !within_hit(ts, hit.t)) break;                                // the rest are farther still
        const uint32_t meta = ((s < 4 ? n.w[6] : n.w[7]) >> (8 * (s & 3))) & 0xFFu;  // no runtime index into n
        if (intersect_tri_bits<AnyHit>(n.w[5], (meta >> 5) << (meta & 0x1Fu), load_tri, ray, tpre, hit) && AnyHit)
            return true;
    }
    return false;
}

GROVE_HD uint32_t cwbvh_children(const CwbvhWords& n, const RayBoxPre& pre, uint32_t oct_inv, float tmin, float tmax,
                                 CwbvhLeaves& leaves) {
#if GROVE_HOST_SSE
    return cwbvh_intersect_children_sse(n, pre, oct_inv, tmin, tmax, leaves);
#else
    return cwbvh_intersect_children(n, pre, oct_inv, tmin, tmax, leaves);
#endif
}

// The octant-order traversal's steps on its state: the current node group (node_base + node_bits,
// the root first as the one hit child of a virtual parent) and a stack of postponed groups, at
// most depth - 1 of them. Free functions on references, not a struct: a struct holding the
// stack arrays puts the group in local memory too (ptxas, sm_90).
GROVE_HD bool cwbvh_has_child(uint32_t node_bits) { return node_bits > 0x00FFFFFFu; }

// The next child of the current group in octant order (its node index); the rest are postponed.
GROVE_HD int32_t cwbvh_take_child(uint32_t& node_base, uint32_t& node_bits, uint32_t oct_inv, uint32_t* stack_base,
                                  uint32_t* stack_bits, int& sp) {
    const int bit = cw_msb(node_bits);
    const uint32_t imask = node_bits & 0xFFu;
    node_bits &= ~(1u << bit);
    if (node_bits > 0x00FFFFFFu) {
        stack_base[sp] = node_base;
        stack_bits[sp++] = node_bits;
    }
    const uint32_t slot = static_cast<uint32_t>(bit - 24) ^ oct_inv;
    return static_cast<int32_t>(node_base + cw_popc(imask & ((1u << slot) - 1u)));
}

// Node n, whose children hit as `h` (cwbvh_children), becomes the current group.
GROVE_HD void cwbvh_enter(uint32_t& node_base, uint32_t& node_bits, const CwbvhWords& n, uint32_t h) {
    node_base = n.w[4];
    node_bits = (h & 0xFF000000u) | (n.w[3] >> 24);
}

// With no child left in the current group, the newest postponed one; false when none is.
GROVE_HD bool cwbvh_refill(uint32_t& node_base, uint32_t& node_bits, const uint32_t* stack_base,
                           const uint32_t* stack_bits, int& sp) {
    if (node_bits > 0x00FFFFFFu) return true;
    if (sp == 0) return false;
    --sp;
    node_base = stack_base[sp];
    node_bits = stack_bits[sp];
    return true;
}

// Closest hit (or any hit) through the wide tree, children in octant order.
template <bool AnyHit, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_cwbvh(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    const uint32_t oct_inv = cwbvh_oct_inv(ray);
    Hit hit = miss_hit(ray);
    uint32_t stack_base[traversal_stack_size], stack_bits[traversal_stack_size];
    int sp = 0;
    uint32_t node_base = 0, node_bits = 0x80000000u;
    for (;;) {
        if (cwbvh_has_child(node_bits)) {
            const CwbvhWords n = load_node(cwbvh_take_child(node_base, node_bits, oct_inv, stack_base, stack_bits, sp));
            CwbvhLeaves leaves;
            cwbvh_enter(node_base, node_bits, n, cwbvh_children(n, bpre, oct_inv, ray.tmin, hit.t, leaves));
            if (cwbvh_intersect_leaves<AnyHit>(n, leaves, load_tri, ray, tpre, hit) && AnyHit) return hit;
        }
        if (!cwbvh_refill(node_base, node_bits, stack_base, stack_bits, sp)) return hit;
    }
}

// trace_cwbvh in Aila & Laine's while-while shape: node groups until a node hands back hit
// leaves, then those leaves. Per ray the same work in the same order (bit for bit its answers);
// on a GPU the lanes that reach leaves wait at the inner loop's end, so a warp tests its
// triangles together instead of one lane's at every node.
template <bool AnyHit, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_cwbvh_ww(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    const uint32_t oct_inv = cwbvh_oct_inv(ray);
    Hit hit = miss_hit(ray);
    uint32_t stack_base[traversal_stack_size], stack_bits[traversal_stack_size];
    int sp = 0;
    uint32_t node_base = 0, node_bits = 0x80000000u;
    for (;;) {
        CwbvhWords n;
        CwbvhLeaves leaves;
        leaves.mask = 0;
        for (;;) {
            if (cwbvh_has_child(node_bits)) {
                n = load_node(cwbvh_take_child(node_base, node_bits, oct_inv, stack_base, stack_bits, sp));
                cwbvh_enter(node_base, node_bits, n, cwbvh_children(n, bpre, oct_inv, ray.tmin, hit.t, leaves));
                if (leaves.mask) break;
            }
            if (!cwbvh_refill(node_base, node_bits, stack_base, stack_bits, sp)) return hit;
        }
        if (cwbvh_intersect_leaves<AnyHit>(n, leaves, load_tri, ray, tpre, hit) && AnyHit) return hit;
        if (!cwbvh_refill(node_base, node_bits, stack_base, stack_bits, sp)) return hit;
    }
}

// Closest hit with the children of every node visited nearest first, and stack entries that
// keep their entry distance, so an entry farther than the hit found since it was pushed is
// dropped (where trace_cwbvh's node groups keep octant order and no distances). Each node
// pushes at most seven entries, so the stack bounds the depth (cwbvh_nearest_max_depth).
constexpr int cwbvh_nearest_stack = 192;
constexpr int cwbvh_nearest_max_depth = (cwbvh_nearest_stack - 1) / 7 + 1;

template <class NodeLoader, class TriLoader>
GROVE_HD Hit trace_cwbvh_nearest(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    const uint32_t oct_inv = cwbvh_oct_inv(ray);
    Hit hit = miss_hit(ray);
    uint32_t stack_node[cwbvh_nearest_stack];
    float stack_t[cwbvh_nearest_stack];
    int sp = 0;
    uint32_t node = 0;
    for (;;) {
        const CwbvhWords n = load_node(static_cast<int32_t>(node));
        CwbvhLeaves c;
        cwbvh_children(n, bpre, oct_inv, ray.tmin, hit.t, c);
        cwbvh_intersect_leaves<false>(n, c, load_tri, ray, tpre, hit);
        // Inner children farthest first onto the stack; the nearest is next.
        const uint32_t imask = n.w[3] >> 24;
        bool have = false;
        while (c.inner) {
            float ts;
            const int s = cwbvh_pick<true>(c.t, c.inner, ts);
            c.inner &= ~(1u << s);
            if (!within_hit(ts, hit.t)) continue;  // behind a hit in this node's leaves
            const uint32_t child = n.w[4] + cw_popc(imask & ((1u << s) - 1u));
            if (c.inner == 0) {
                node = child;
                have = true;
            } else {
                stack_node[sp] = child;
                stack_t[sp++] = ts;
            }
        }
        if (have) continue;
        while (sp > 0 && !within_hit(stack_t[sp - 1], hit.t)) --sp;
        if (sp == 0) break;
        node = stack_node[--sp];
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
