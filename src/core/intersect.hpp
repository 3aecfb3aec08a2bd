// Ray/box slab test and the watertight ray/triangle test (Woop, Benthin, Wald 2013).
#pragma once
#include <cstdint>

#include "src/core/math.hpp"

// The device's forms of the box and triangle tests (below), on by default since they measured
// 3-8% faster each on an H100 (docs/results/README.md, 2026-12-14); -DGROVE_BOX_FMA=0 and
// -DGROVE_TRI_ROWS=0 build the forms the host runs.
#ifndef GROVE_BOX_FMA
#define GROVE_BOX_FMA 1
#endif
#ifndef GROVE_TRI_ROWS
#define GROVE_TRI_ROWS 1
#endif
// The device combines the slab distances with integer min/max on their bits (span_begin;
// fewer instructions, not yet timed on a GPU): -DGROVE_BOX_IMNMX=0 builds the float form the
// host runs.
#ifndef GROVE_BOX_IMNMX
#define GROVE_BOX_IMNMX 1
#endif

namespace grove {

// Per-ray data for the box test. Zero direction components are replaced by a tiny value
// of the same sign (as in Aila & Laine's kernels) so no 0 * inf = NaN can arise.
struct RayBoxPre {
    Vec3 inv_dir;
    Vec3 org;
    Vec3 org_inv;  // org * inv_dir, for ray_box_fma
};

GROVE_HD float safe_inv(float d) {
    const float eps = 8.271806e-25f;  // 2^-80
    const float dd = fabsf(d) > eps ? d : copysignf(eps, d);
    return 1.0f / dd;
}

GROVE_HD RayBoxPre make_ray_box_pre(const Ray& r) {
    RayBoxPre p;
    p.inv_dir = {safe_inv(r.dir.x), safe_inv(r.dir.y), safe_inv(r.dir.z)};
    p.org = r.org;
    p.org_inv = {mul_rn(r.org.x, p.inv_dir.x), mul_rn(r.org.y, p.inv_dir.y), mul_rn(r.org.z, p.inv_dir.z)};
    return p;
}

// The exit distance, and the current hit distance it is clipped to, are scaled up by 1 + 2^-20
// (8 ulps; Ize 2013's bound for the slabs alone is 1 + 2 gamma(3), 3 ulps), so rounding never
// culls a box that the exact ray touches, nor one whose computed entry lands an ulp past a
// triangle hit inside it (the 8-wide kernels' larger quantized boxes would keep it, and the
// kernels would disagree).
constexpr float box_far_scale = 1.00000095367431640625f;

// Whether a pending box entered at t_entry still lies before the hit found since, by the box
// test's own scaled comparison: a deferred box is dropped exactly when a fresh test would drop
// it (an unscaled compare dropped boxes whose computed entry lands within the scale's ulps past
// a nearer triangle inside them). False for a NaN entry (the packets' mark of a missed child).
GROVE_HD bool within_hit(float t_entry, float hit_t) { return t_entry <= hit_t * box_far_scale; }

// The entry and exit of a box from its per-axis near and far distances (Aila & Laine's
// spanBegin/spanEnd). The device combines them with integer max/min on the bits: sm_90 has a
// three-input integer min/max (ptxas fuses two into one IMNMX) but only two-input float ones,
// so a box costs two instructions fewer. Float bits read as signed ints keep the order of
// values >= +0 and put every negative below them, in reverse. So an entry >= +0 (any tmin >= 0)
// is exact, an exit >= +0 too, and otherwise the integer form picks an entry no larger and an
// exit no smaller than the float one: it may keep a box the float form culls, never the reverse.
// No NaN reaches here (safe_inv).
// Max and min of float bits read as signed ints.
GROVE_HD uint32_t max_s(uint32_t a, uint32_t b) { return static_cast<int32_t>(a) > static_cast<int32_t>(b) ? a : b; }
GROVE_HD uint32_t min_s(uint32_t a, uint32_t b) { return static_cast<int32_t>(a) < static_cast<int32_t>(b) ? a : b; }
// The integer forms, also callable on the host (Traverse.IntegerSpansAreExactOrWider).
GROVE_HD float span_begin_int(float a, float b, float c, float tmin) {
    return bits_float(max_s(max_s(float_bits(a), float_bits(b)), max_s(float_bits(c), float_bits(tmin))));
}
GROVE_HD float span_end_int(float a, float b, float c, float tmax) {
    return bits_float(min_s(min_s(float_bits(a), float_bits(b)), min_s(float_bits(c), float_bits(tmax))));
}
GROVE_HD float span_begin(float a, float b, float c, float tmin) {
#if GROVE_BOX_IMNMX && GROVE_ON_DEVICE
    return span_begin_int(a, b, c, tmin);
#else
    return max_f(max_f(a, b), max_f(c, tmin));
#endif
}
GROVE_HD float span_end(float a, float b, float c, float tmax) {
#if GROVE_BOX_IMNMX && GROVE_ON_DEVICE
    return span_end_int(a, b, c, tmax);
#else
    return min_f(min_f(a, b), min_f(c, tmax));
#endif
}

// The slab intervals' combination: the entry distance, and whether [tmin, tmax] overlaps.
GROVE_HD bool ray_box_slabs(float x0, float x1, float y0, float y1, float z0, float z1, float tmin, float tmax,
                            float& t_entry) {
    const float tn = span_begin(min_f(x0, x1), min_f(y0, y1), min_f(z0, z1), tmin);
    const float tf = span_end(max_f(x0, x1), max_f(y0, y1), max_f(z0, z1), tmax);
    t_entry = tn;
    return tn <= tf * box_far_scale;
}

// The slab distances as (lo - org) * inv: an error of an ulp or two of |lo - org| in position.
GROVE_HD bool ray_box_sub(const RayBoxPre& p, float lox, float hix, float loy, float hiy, float loz, float hiz,
                          float tmin, float tmax, float& t_entry) {
    return ray_box_slabs((lox - p.org.x) * p.inv_dir.x, (hix - p.org.x) * p.inv_dir.x, (loy - p.org.y) * p.inv_dir.y,
                         (hiy - p.org.y) * p.inv_dir.y, (loz - p.org.z) * p.inv_dir.z, (hiz - p.org.z) * p.inv_dir.z,
                         tmin, tmax, t_entry);
}

// Aila & Laine's form, lo * inv - org * inv in one FMA per plane: half the instructions, but
// the rounded org * inv moves each plane by up to an ulp of |org| in position (plus an ulp of
// |lo - org|), a large error for boxes near an origin far from (0, 0, 0). The leaf boxes'
// widening (widen_for_traversal) covers it: Traverse.BoxTestsKeepEveryHit checks both forms.
GROVE_HD bool ray_box_fma(const RayBoxPre& p, float lox, float hix, float loy, float hiy, float loz, float hiz,
                          float tmin, float tmax, float& t_entry) {
    return ray_box_slabs(fmaf(lox, p.inv_dir.x, -p.org_inv.x), fmaf(hix, p.inv_dir.x, -p.org_inv.x),
                         fmaf(loy, p.inv_dir.y, -p.org_inv.y), fmaf(hiy, p.inv_dir.y, -p.org_inv.y),
                         fmaf(loz, p.inv_dir.z, -p.org_inv.z), fmaf(hiz, p.inv_dir.z, -p.org_inv.z), tmin, tmax,
                         t_entry);
}

// The traversal's box test. The device takes the FMA form unless built with GROVE_BOX_FMA=0;
// the host keeps the subtraction (it has no FMA without -mfma). Either is conservative on the
// trees grove builds, so backends that differ here still agree hit for hit.
GROVE_HD bool ray_box(const RayBoxPre& p, float lox, float hix, float loy, float hiy, float loz,
                      float hiz, float tmin, float tmax, float& t_entry) {
#if GROVE_BOX_FMA && GROVE_ON_DEVICE
    return ray_box_fma(p, lox, hix, loy, hiy, loz, hiz, tmin, tmax, t_entry);
#else
    return ray_box_sub(p, lox, hix, loy, hiy, loz, hiz, tmin, tmax, t_entry);
#endif
}

GROVE_HD bool ray_box(const RayBoxPre& p, const Aabb& b, float tmin, float tmax, float& t_entry) {
    return ray_box(p, b.lo.x, b.hi.x, b.lo.y, b.hi.y, b.lo.z, b.hi.z, tmin, tmax, t_entry);
}

// Per-ray data for the watertight test: the axis permutation and shear (the distance comes
// from the plane, in double, so the z scale is not needed).
struct RayTriPre {
    int kx, ky, kz;
    float sx, sy;
    // The same shear as two rows over (x, y, z): row_x = e_kx - sx e_kz, row_y = e_ky - sy e_kz.
    // Their dot products with v - o equal the permuted form's values (one term is exactly
    // zero, one exactly the coordinate), without selecting coordinates by axis per triangle.
    Vec3 row_x, row_y;
};

GROVE_HD RayTriPre make_ray_tri_pre(const Ray& r) {
    const Vec3 ad = {fabsf(r.dir.x), fabsf(r.dir.y), fabsf(r.dir.z)};
    RayTriPre p;
    p.kz = largest_axis(ad);
    p.kx = p.kz == 2 ? 0 : p.kz + 1;
    p.ky = p.kx == 2 ? 0 : p.kx + 1;
    if (get(r.dir, p.kz) < 0.0f) {
        const int t = p.kx;
        p.kx = p.ky;
        p.ky = t;
    }
    // The shear by the box test's reciprocal (safe_inv is 1 / dz for the largest axis of any
    // direction that is not all but zero): the same value on every backend, and no division.
    const float inv_z = get(Vec3{safe_inv(r.dir.x), safe_inv(r.dir.y), safe_inv(r.dir.z)}, p.kz);
    p.sx = mul_rn(get(r.dir, p.kx), inv_z);
    p.sy = mul_rn(get(r.dir, p.ky), inv_z);
    // Selects, not arrays indexed by axis (those go through local memory on the device), held
    // for the whole traversal.
    const auto row = [&p](int one, float s) {
        const auto c = [&](int axis) { return held(axis == one ? 1.0f : (axis == p.kz ? -s : 0.0f)); };
        return Vec3{c(0), c(1), c(2)};
    };
    p.row_x = row(p.kx, p.sx);
    p.row_y = row(p.ky, p.sy);
    return p;
}

// A sheared coordinate: dot(row, v), each product and sum rounded. With one term exactly zero and
// one exactly v's own coordinate this is sub_rn(v_k, mul_rn(s, v_kz)), up to the sign of a zero.
GROVE_HD float shear_rn(Vec3 row, Vec3 v) {
    return add_rn(add_rn(mul_rn(row.x, v.x), mul_rn(row.y, v.y)), mul_rn(row.z, v.z));
}

// Watertight ray/triangle test. On a hit with t in [tmin, tmax] writes t and the barycentrics of
// v1 (u) and v2 (v). Degenerate triangles (det == 0) are never hit. Both faces count.
// Rows: the sheared coordinates as shear_rn's dot products (what the device runs with
// GROVE_TRI_ROWS, the default: on sm_90 about 19 instructions fewer per triangle than selecting the
// permuted coordinates) rather than by axis index; the results are the same but for the sign
// of a zero barycentric (Traverse.ShearRowsEqualThePermutation).
template <bool Rows>
GROVE_HD bool ray_triangle_form(const Ray& r, const RayTriPre& p, Vec3 v0, Vec3 v1, Vec3 v2, float tmin,
                                float tmax, float& t_out, float& u_out, float& v_out) {
    // Watertightness needs every backend to evaluate the shear and the edge functions the
    // same way: a fused multiply-add on one side of a shared edge and not on the other would
    // let a ray slip between two triangles. So these use explicitly rounded operations.
    const Vec3 a = sub_rn(v0, r.org), b = sub_rn(v1, r.org), c = sub_rn(v2, r.org);
    float ax, ay, bx, by, cx, cy;
    if constexpr (Rows) {
        ax = shear_rn(p.row_x, a), ay = shear_rn(p.row_y, a);
        bx = shear_rn(p.row_x, b), by = shear_rn(p.row_y, b);
        cx = shear_rn(p.row_x, c), cy = shear_rn(p.row_y, c);
    } else {
        ax = sub_rn(get(a, p.kx), mul_rn(p.sx, get(a, p.kz)));
        ay = sub_rn(get(a, p.ky), mul_rn(p.sy, get(a, p.kz)));
        bx = sub_rn(get(b, p.kx), mul_rn(p.sx, get(b, p.kz)));
        by = sub_rn(get(b, p.ky), mul_rn(p.sy, get(b, p.kz)));
        cx = sub_rn(get(c, p.kx), mul_rn(p.sx, get(c, p.kz)));
        cy = sub_rn(get(c, p.ky), mul_rn(p.sy, get(c, p.kz)));
    }
    float U = sub_rn(mul_rn(cx, by), mul_rn(cy, bx));
    float V = sub_rn(mul_rn(ax, cy), mul_rn(ay, cx));
    float W = sub_rn(mul_rn(bx, ay), mul_rn(by, ax));
    if (U == 0.0f || V == 0.0f || W == 0.0f) {
        // Exact enough in double: the products of floats are exact, so the sign is right.
        U = static_cast<float>(static_cast<double>(cx) * by - static_cast<double>(cy) * bx);
        V = static_cast<float>(static_cast<double>(ax) * cy - static_cast<double>(ay) * cx);
        W = static_cast<float>(static_cast<double>(bx) * ay - static_cast<double>(by) * ax);
    }
    if ((U < 0.0f || V < 0.0f || W < 0.0f) && (U > 0.0f || V > 0.0f || W > 0.0f)) return false;
    const float det = add_rn(add_rn(U, V), W);
    if (det == 0.0f) return false;
    // The distance from the plane through the triangle, in double: the float T / det of the
    // sheared coordinates cancels on slivers (by 0.3% on a 272 x 0.45 triangle of
    // sponza_crytek, and to the wrong sign near a ray's origin), which puts the hit outside
    // the triangle's box, where one traversal order culls it and another does not. Float
    // differences are exact in double and every operation is rounded explicitly, so each
    // backend returns the same t, within two ulps of the exact plane distance.
    const double e1x = dsub_rn(v1.x, v0.x), e1y = dsub_rn(v1.y, v0.y), e1z = dsub_rn(v1.z, v0.z);
    const double e2x = dsub_rn(v2.x, v0.x), e2y = dsub_rn(v2.y, v0.y), e2z = dsub_rn(v2.z, v0.z);
    const double nx = dsub_rn(dmul_rn(e1y, e2z), dmul_rn(e1z, e2y));
    const double ny = dsub_rn(dmul_rn(e1z, e2x), dmul_rn(e1x, e2z));
    const double nz = dsub_rn(dmul_rn(e1x, e2y), dmul_rn(e1y, e2x));
    const double num = dadd_rn(dadd_rn(dmul_rn(nx, dsub_rn(v0.x, to_double_here(r.org.x))),
                                       dmul_rn(ny, dsub_rn(v0.y, to_double_here(r.org.y)))),
                               dmul_rn(nz, dsub_rn(v0.z, to_double_here(r.org.z))));
    const double den = dadd_rn(dadd_rn(dmul_rn(nx, to_double_here(r.dir.x)), dmul_rn(ny, to_double_here(r.dir.y))),
                               dmul_rn(nz, to_double_here(r.dir.z)));
    if (den == 0.0) return false;  // the exact ray runs in the plane
    // Rounding both to float first costs an ulp but no double division; outside float's
    // normal range the division stays in double.
    const float num_f = static_cast<float>(num), den_f = static_cast<float>(den);
    const float t = fabsf(den_f) >= 1.17549435e-38f && fabsf(num_f) <= 3.40282347e38f
                        ? div_rn(num_f, den_f)
                        : static_cast<float>(ddiv_rn(num, den));
    const float inv_det = div_rn(1.0f, det);
    // (An infinite t, from a ray all but parallel to the plane, is rounding: it crosses the
    // triangle, so the exact distance is finite. Rays with tmax = inf must not hit at inf.)
    if (!(t >= tmin && t <= tmax) || t > 3.40282347e38f) return false;
    t_out = t;
    u_out = mul_rn(V, inv_det);
    v_out = mul_rn(W, inv_det);
    return true;
}

GROVE_HD bool ray_triangle(const Ray& r, const RayTriPre& p, Vec3 v0, Vec3 v1, Vec3 v2, float tmin, float tmax,
                           float& t_out, float& u_out, float& v_out) {
#if GROVE_TRI_ROWS && GROVE_ON_DEVICE
    return ray_triangle_form<true>(r, p, v0, v1, v2, tmin, tmax, t_out, u_out, v_out);
#else
    return ray_triangle_form<false>(r, p, v0, v1, v2, tmin, tmax, t_out, u_out, v_out);
#endif
}

}  // namespace grove
