// Ray generation bodies, written with explicitly rounded arithmetic so that CPU and GPU give
// bit-identical rays (no FMA contraction, no library transcendentals).
#pragma once
#include <cstdint>

#include "grove/rays.hpp"
#include "src/core/math.hpp"

namespace grove {

GROVE_HD uint32_t pcg_hash(uint32_t v) {
    const uint32_t state = v * 747796405u + 2891336453u;
    const uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
// A uniform float in [0, 1) from the top 24 bits.
GROVE_HD float hash_to_unit(uint32_t h) { return static_cast<float>(h >> 8) * (1.0f / 16777216.0f); }

// sin and cos of 2*pi*u for u in [0, 1), by quadrant and Taylor polynomials (error < 1e-7).
GROVE_HD void sincos_turns(float u, float& s, float& c) {
    const float x = u * 4.0f;  // exact
    int q = static_cast<int>(x);
    if (q > 3) q = 3;
    const float f = sub_rn(x, static_cast<float>(q));
    const float th = mul_rn(f, 1.57079637f);
    const float t2 = mul_rn(th, th);
    float ps = -2.5052108e-8f;  // -1/11!
    ps = add_rn(mul_rn(ps, t2), 2.7557319e-6f);
    ps = add_rn(mul_rn(ps, t2), -1.9841270e-4f);
    ps = add_rn(mul_rn(ps, t2), 8.3333333e-3f);
    ps = add_rn(mul_rn(ps, t2), -1.6666667e-1f);
    ps = add_rn(mul_rn(ps, t2), 1.0f);
    const float sn = mul_rn(ps, th);
    float pc = 2.0876757e-9f;  // 1/12!
    pc = add_rn(mul_rn(pc, t2), -2.7557319e-7f);
    pc = add_rn(mul_rn(pc, t2), 2.4801587e-5f);
    pc = add_rn(mul_rn(pc, t2), -1.3888889e-3f);
    pc = add_rn(mul_rn(pc, t2), 4.1666667e-2f);
    pc = add_rn(mul_rn(pc, t2), -0.5f);
    const float cs = add_rn(mul_rn(pc, t2), 1.0f);
    switch (q) {
        case 0: s = sn; c = cs; break;
        case 1: s = cs; c = -sn; break;
        case 2: s = -sn; c = -cs; break;
        default: s = -cs; c = sn; break;
    }
}

// Pixel (i, j) of the camera, i left to right, j top to bottom.
GROVE_HD Ray primary_ray(const CameraFrame& cam, int32_t i, int32_t j) {
    const float fw = static_cast<float>(cam.width), fh = static_cast<float>(cam.height);
    const float px = div_rn(mul_rn(2.0f, add_rn(static_cast<float>(i), 0.5f)), fw);
    const float py = div_rn(mul_rn(2.0f, add_rn(static_cast<float>(j), 0.5f)), fh);
    const float sx = mul_rn(sub_rn(px, 1.0f), cam.sx_scale);
    const float sy = mul_rn(sub_rn(1.0f, py), cam.sy_scale);
    const Vec3 d = sub_rn(add_rn(scale_rn(cam.x, sx), scale_rn(cam.y, sy)), cam.z);
    Ray r;
    r.org = cam.eye;
    r.tmin = cam.tmin;
    r.dir = normalize_rn(d);
    r.tmax = cam.tmax;
    return r;
}

// Geometric normal of the hit triangle, turned to face the incoming ray.
GROVE_HD Vec3 facing_normal(Vec3 v0, Vec3 v1, Vec3 v2, Vec3 dir) {
    Vec3 n = normalize_rn(cross_rn(sub_rn(v1, v0), sub_rn(v2, v0)));
    if (dot_rn(n, dir) > 0.0f) n = {-n.x, -n.y, -n.z};
    return n;
}

// Secondary ray `sample` of primary ray `pixel` that hit at distance t: origin offset along
// the facing normal n, cosine-weighted direction around n (frame of Duff et al. 2017).
GROVE_HD Ray secondary_ray(const Ray& primary, float t, Vec3 n, uint32_t pixel, uint32_t sample,
                           const SecondaryParams& p) {
    const Vec3 hit = add_rn(primary.org, scale_rn(primary.dir, t));
    const uint32_t h1 = pcg_hash(pixel ^ pcg_hash(sample ^ pcg_hash(p.seed)));
    const uint32_t h2 = pcg_hash(h1);
    const float u1 = hash_to_unit(h1), u2 = hash_to_unit(h2);
    const float r = sqrt_rn(u1);
    float s, c;
    sincos_turns(u2, s, c);
    const float lx = mul_rn(r, c), ly = mul_rn(r, s), lz = sqrt_rn(sub_rn(1.0f, u1));
    const float sign = n.z >= 0.0f ? 1.0f : -1.0f;
    const float a = div_rn(-1.0f, add_rn(sign, n.z));
    const float b = mul_rn(mul_rn(n.x, n.y), a);
    const Vec3 b1 = {add_rn(1.0f, mul_rn(mul_rn(sign, mul_rn(n.x, n.x)), a)), mul_rn(sign, b), -mul_rn(sign, n.x)};
    const Vec3 b2 = {b, add_rn(sign, mul_rn(mul_rn(n.y, n.y), a)), -n.y};
    const Vec3 d = add_rn(add_rn(scale_rn(b1, lx), scale_rn(b2, ly)), scale_rn(n, lz));
    Ray out;
    out.org = add_rn(hit, scale_rn(n, p.offset));
    out.tmin = 0.0f;
    out.dir = d;
    out.tmax = p.tmax;
    return out;
}

}  // namespace grove
