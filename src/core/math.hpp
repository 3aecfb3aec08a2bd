// Vector and box operations, written once for host and device.
#pragma once
#include <cmath>
#include <cstdint>
#include <cstring>

#include "grove/types.hpp"

namespace grove {

// Bit casts: a register move on the device.
GROVE_HD uint32_t float_bits(float x) {
#if GROVE_ON_DEVICE
    return __float_as_uint(x);
#else
    uint32_t b;
    std::memcpy(&b, &x, sizeof b);
    return b;
#endif
}
GROVE_HD float bits_float(uint32_t b) {
#if GROVE_ON_DEVICE
    return __uint_as_float(b);
#else
    float x;
    std::memcpy(&x, &b, sizeof x);
    return x;
#endif
}

// Arithmetic that the device compiler may not fuse into FMAs. Code whose result must be
// bit-identical on CPU and GPU (ray generation, Morton codes) uses these; the host build
// compiles with -ffp-contract=off.
GROVE_HD float mul_rn(float a, float b) {
#if GROVE_ON_DEVICE
    return __fmul_rn(a, b);
#else
    return a * b;
#endif
}
GROVE_HD float add_rn(float a, float b) {
#if GROVE_ON_DEVICE
    return __fadd_rn(a, b);
#else
    return a + b;
#endif
}
GROVE_HD float sub_rn(float a, float b) {
#if GROVE_ON_DEVICE
    return __fsub_rn(a, b);
#else
    return a - b;
#endif
}
GROVE_HD float div_rn(float a, float b) {
#if GROVE_ON_DEVICE
    return __fdiv_rn(a, b);
#else
    return a / b;
#endif
}
GROVE_HD float sqrt_rn(float a) {
#if GROVE_ON_DEVICE
    return __fsqrt_rn(a);
#else
    return std::sqrt(a);
#endif
}

// The same in double precision (the CWBVH collapse's plans, the triangle distance).
GROVE_HD double dmul_rn(double a, double b) {
#if GROVE_ON_DEVICE
    return __dmul_rn(a, b);
#else
    return a * b;
#endif
}
GROVE_HD double dadd_rn(double a, double b) {
#if GROVE_ON_DEVICE
    return __dadd_rn(a, b);
#else
    return a + b;
#endif
}
GROVE_HD double dsub_rn(double a, double b) {
#if GROVE_ON_DEVICE
    return __dsub_rn(a, b);
#else
    return a - b;
#endif
}
GROVE_HD double ddiv_rn(double a, double b) {
#if GROVE_ON_DEVICE
    return __ddiv_rn(a, b);
#else
    return a / b;
#endif
}

// A float widened to double where it is used. On the device the conversion is opaque to the
// optimizer: otherwise it hoists the ray's converted direction out of the traversal loop and
// holds six more registers for the whole traversal to save three conversions per triangle hit.
GROVE_HD double to_double_here(float x) {
#if GROVE_ON_DEVICE
    double r;
    asm volatile("cvt.f64.f32 %0, %1;" : "=d"(r) : "f"(x));
    return r;
#else
    return x;
#endif
}

// A float computed once and held: on the device an opaque move, which ptxas cannot recompute
// from its inputs where they are used (it would rather redo a chain of selects per triangle than
// hold a register).
GROVE_HD float held(float x) {
#if GROVE_ON_DEVICE
    float r;
    asm volatile("mov.b32 %0, %1;" : "=f"(r) : "f"(x));
    return r;
#else
    return x;
#endif
}

// fminf/fmaxf on the device (one instruction); on the host a compare, which compiles to
// minss/maxss where libm's fminf would be a call.
GROVE_HD float min_f(float a, float b) {
#if GROVE_ON_DEVICE
    return fminf(a, b);
#else
    return b < a ? b : a;
#endif
}
GROVE_HD float max_f(float a, float b) {
#if GROVE_ON_DEVICE
    return fmaxf(a, b);
#else
    return b > a ? b : a;
#endif
}

GROVE_HD Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
GROVE_HD Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
GROVE_HD Vec3 operator*(Vec3 a, float s) { return {a.x * s, a.y * s, a.z * s}; }
GROVE_HD Vec3 operator*(float s, Vec3 a) { return {a.x * s, a.y * s, a.z * s}; }
// Box bounds must be bit-identical on both backends, signed zeros included (fminf and a host
// compare disagree on min(+0, -0)), so boxes use an explicit rule: -0 < +0.
GROVE_HD bool sign_bit(float x) {
#if GROVE_ON_DEVICE
    return signbit(x);
#else
    return std::signbit(x);
#endif
}
GROVE_HD float min_exact(float a, float b) { return (a < b || (a == b && sign_bit(a))) ? a : b; }
GROVE_HD float max_exact(float a, float b) { return (a > b || (a == b && !sign_bit(a))) ? a : b; }
GROVE_HD Vec3 vmin(Vec3 a, Vec3 b) { return {min_exact(a.x, b.x), min_exact(a.y, b.y), min_exact(a.z, b.z)}; }
GROVE_HD Vec3 vmax(Vec3 a, Vec3 b) { return {max_exact(a.x, b.x), max_exact(a.y, b.y), max_exact(a.z, b.z)}; }
GROVE_HD float dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
GROVE_HD Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
GROVE_HD float length(Vec3 a) { return std::sqrt(dot(a, a)); }

// Exactly rounded versions (no contraction), for bit-identical host/device results.
GROVE_HD Vec3 add_rn(Vec3 a, Vec3 b) { return {add_rn(a.x, b.x), add_rn(a.y, b.y), add_rn(a.z, b.z)}; }
GROVE_HD Vec3 sub_rn(Vec3 a, Vec3 b) { return {sub_rn(a.x, b.x), sub_rn(a.y, b.y), sub_rn(a.z, b.z)}; }
GROVE_HD Vec3 scale_rn(Vec3 a, float s) { return {mul_rn(a.x, s), mul_rn(a.y, s), mul_rn(a.z, s)}; }
GROVE_HD float dot_rn(Vec3 a, Vec3 b) { return add_rn(add_rn(mul_rn(a.x, b.x), mul_rn(a.y, b.y)), mul_rn(a.z, b.z)); }
GROVE_HD Vec3 cross_rn(Vec3 a, Vec3 b) {
    return {sub_rn(mul_rn(a.y, b.z), mul_rn(a.z, b.y)), sub_rn(mul_rn(a.z, b.x), mul_rn(a.x, b.z)),
            sub_rn(mul_rn(a.x, b.y), mul_rn(a.y, b.x))};
}
GROVE_HD Vec3 normalize_rn(Vec3 a) {
    const float inv = div_rn(1.0f, sqrt_rn(dot_rn(a, a)));
    return scale_rn(a, inv);
}

GROVE_HD bool is_finite(float x) {
#if GROVE_ON_DEVICE
    return isfinite(x);
#else
    return std::isfinite(x);
#endif
}
GROVE_HD bool is_finite(Vec3 v) { return is_finite(v.x) && is_finite(v.y) && is_finite(v.z); }

// ---- boxes ----
GROVE_HD Aabb empty_box() {
    const float inf = INFINITY;
    return {{inf, inf, inf}, {-inf, -inf, -inf}};
}
GROVE_HD Aabb merge(Aabb a, Aabb b) { return {vmin(a.lo, b.lo), vmax(a.hi, b.hi)}; }
GROVE_HD Aabb merge(Aabb a, Vec3 p) { return {vmin(a.lo, p), vmax(a.hi, p)}; }
GROVE_HD Aabb triangle_box(Vec3 a, Vec3 b, Vec3 c) { return {vmin(vmin(a, b), c), vmax(vmax(a, b), c)}; }
// Box centre, computed without FMA so both backends give the same Morton codes.
GROVE_HD Vec3 box_center(Aabb b) { return scale_rn(add_rn(b.lo, b.hi), 0.5f); }
GROVE_HD bool box_is_empty(Aabb b) { return b.lo.x > b.hi.x || b.lo.y > b.hi.y || b.lo.z > b.hi.z; }
GROVE_HD bool box_contains(Aabb outer, Aabb inner) {
    return inner.lo.x >= outer.lo.x && inner.lo.y >= outer.lo.y && inner.lo.z >= outer.lo.z &&
           inner.hi.x <= outer.hi.x && inner.hi.y <= outer.hi.y && inner.hi.z <= outer.hi.z;
}
GROVE_HD bool box_overlaps(Aabb a, Aabb b) {
    return a.lo.x <= b.hi.x && b.lo.x <= a.hi.x && a.lo.y <= b.hi.y && b.lo.y <= a.hi.y && a.lo.z <= b.hi.z &&
           b.lo.z <= a.hi.z;
}
// The largest coordinate magnitude of a box (0 for an empty or non-finite one).
GROVE_HD float box_magnitude(Aabb b) {
    if (box_is_empty(b)) return 0.0f;
    const float m =
        max_exact(max_exact(max_exact(fabsf(b.lo.x), fabsf(b.hi.x)), max_exact(fabsf(b.lo.y), fabsf(b.hi.y))),
                  max_exact(fabsf(b.lo.z), fabsf(b.hi.z)));
    return is_finite(m) ? m : 0.0f;
}
// The box a tree stores for a triangle: its exact box widened by 2^-18 (64 float ulps) of the
// triangle's and the scene's coordinate magnitude (`scene_scale`, at least that of the
// triangles' centroids). The watertight test works on vertices translated to the ray origin
// and sheared in float, so it accepts points up to ~4 ulps of |v - o| outside the exact
// triangle; without the slack a tight box could cull a ray the triangle test (and brute
// force) would hit, so kernels on different trees disagreed. 64 ulps cover ray origins out to
// ~15x the scene's magnitude. Exactly rounded, so CPU and GPU trees stay equal.
GROVE_HD Aabb widen_for_traversal(Aabb b, float scene_scale) {
    const float e = mul_rn(add_rn(box_magnitude(b), scene_scale), 0x1p-18f);
    return {sub_rn(b.lo, Vec3{e, e, e}), add_rn(b.hi, Vec3{e, e, e})};
}
GROVE_HD float half_area(Aabb b) {
    if (box_is_empty(b)) return 0.0f;
    const Vec3 d = b.hi - b.lo;
    return d.x * d.y + d.y * d.z + d.z * d.x;
}
GROVE_HD int largest_axis(Vec3 d) { return (d.x >= d.y && d.x >= d.z) ? 0 : (d.y >= d.z ? 1 : 2); }
GROVE_HD float get(Vec3 v, int axis) { return axis == 0 ? v.x : (axis == 1 ? v.y : v.z); }
GROVE_HD float& at(Vec3& v, int axis) { return axis == 0 ? v.x : (axis == 1 ? v.y : v.z); }

}  // namespace grove
