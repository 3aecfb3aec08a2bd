// Helpers shared by the tests: seeded scenes and rays, and the hit comparison with its tie rule.
#pragma once
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "grove/grove.hpp"
#include "src/core/intersect.hpp"
#include "src/core/lbvh.hpp"

namespace grove::test {

inline std::optional<std::string> scenes_dir() { return find_standard_scenes(); }

// Random rays of three kinds: random origin and direction; aimed exactly at vertices and at
// points on edges (the watertightness cases); and axis-aligned.
inline std::vector<Ray> random_rays(const Mesh& m, int64_t n, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    const Aabb b = mesh_bounds(m.view());
    const Vec3 ext = b.hi - b.lo;
    auto rand_point = [&](float pad) {
        return Vec3{b.lo.x - pad * ext.x + (1 + 2 * pad) * ext.x * u(rng), b.lo.y - pad * ext.y + (1 + 2 * pad) * ext.y * u(rng),
                    b.lo.z - pad * ext.z + (1 + 2 * pad) * ext.z * u(rng)};
    };
    std::vector<Ray> rays(n);
    for (int64_t i = 0; i < n; ++i) {
        Ray r;
        r.org = rand_point(0.5f);
        r.tmin = 0.0f;
        r.tmax = INFINITY;
        const int kind = static_cast<int>(i % 4);
        Vec3 target = rand_point(0.0f);
        if (kind == 1 || kind == 2) {
            const uint32_t t = static_cast<uint32_t>(rng() % m.triangle_count());
            const Vec3 a = m.vertices[m.indices[3 * t]], c = m.vertices[m.indices[3 * t + 1]];
            const float s = kind == 1 ? 0.0f : u(rng);
            target = a + (c - a) * s;  // a vertex, or a point on an edge
        }
        r.dir = target - r.org;
        if (kind == 3) {
            const int axis = static_cast<int>(rng() % 3);
            const float sign = (rng() & 1) ? 1.0f : -1.0f;
            r.dir = {axis == 0 ? sign : 0.0f, axis == 1 ? sign : 0.0f, axis == 2 ? sign : 0.0f};
            r.org = {axis == 0 ? r.org.x : target.x, axis == 1 ? r.org.y : target.y, axis == 2 ? r.org.z : target.z};
        }
        if (r.dir.x == 0 && r.dir.y == 0 && r.dir.z == 0) r.dir = {0, 0, 1};
        if (i % 7 == 0) r.tmax = 0.5f * length(ext);  // bounded rays too
        rays[i] = r;
    }
    return rays;
}

// Does triangle `prim` of the mesh intersect the ray at (nearly) t?
inline bool prim_hit_at(const Mesh& m, const Ray& r, int32_t prim, float t, float rel_tol) {
    Vec3 a, b, c;
    load_triangle(m.view(), static_cast<uint32_t>(prim), a, b, c);
    float tt, uu, vv;
    if (!ray_triangle(r, make_ray_tri_pre(r), a, b, c, r.tmin, r.tmax, tt, uu, vv)) return false;
    return std::fabs(tt - t) <= rel_tol * std::max(1.0f, std::fabs(t));
}

// Closest hit: the same nearest t (within rel_tol) and the same prim. Tie rule: where two
// triangles are hit at the same t (within tie_tol, e.g. duplicate triangles), either one is
// accepted, provided the other one really is hit there.
inline ::testing::AssertionResult same_closest(const Mesh& m, const std::vector<Ray>& rays, const std::vector<Hit>& ref,
                                               const std::vector<Hit>& got, float rel_tol = 0.0f,
                                               float tie_tol = 1e-5f) {
    int64_t bad = 0;
    std::string first;
    for (size_t i = 0; i < rays.size(); ++i) {
        const Hit& a = ref[i];
        const Hit& b = got[i];
        bool ok;
        if (a.prim < 0 || b.prim < 0) {
            ok = a.prim == b.prim;
        } else if (a.prim == b.prim) {
            ok = std::fabs(a.t - b.t) <= rel_tol * std::max(1.0f, std::fabs(a.t));
        } else {
            const float tol = std::max(rel_tol, tie_tol);
            ok = std::fabs(a.t - b.t) <= tol * std::max(1.0f, std::fabs(a.t)) && prim_hit_at(m, rays[i], b.prim, a.t, tol);
        }
        if (!ok && bad++ == 0)
            first = "ray " + std::to_string(i) + ": ref (t=" + std::to_string(a.t) + ", prim=" + std::to_string(a.prim) +
                    ") got (t=" + std::to_string(b.t) + ", prim=" + std::to_string(b.prim) + ")";
    }
    if (bad == 0) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << bad << " of " << rays.size() << " rays differ; first: " << first;
}

// Any hit: hit/miss equals the closest-hit result against the same tmax.
inline ::testing::AssertionResult same_occlusion(const std::vector<Hit>& closest, const std::vector<Hit>& any) {
    int64_t bad = 0;
    size_t first = 0;
    for (size_t i = 0; i < closest.size(); ++i)
        if ((closest[i].prim >= 0) != (any[i].prim >= 0) && bad++ == 0) first = i;
    if (bad == 0) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << bad << " of " << closest.size() << " rays differ; first: ray " << first;
}

}  // namespace grove::test
