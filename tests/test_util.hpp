// Helpers shared by the tests: seeded scenes and rays, and the hit comparison with its tie rule.
#pragma once
#include <cmath>
#include <random>
#include <algorithm>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "grove/grove.hpp"
#include "src/core/intersect.hpp"
#include "src/core/lbvh.hpp"

namespace grove::test {

// Every CPU traversal kernel (brute force aside), for the agreement tests.
inline constexpr CpuKernel all_cpu_kernels[] = {CpuKernel::stack,
                                                CpuKernel::stackless,
                                                CpuKernel::stack_bvh4,
                                                CpuKernel::ylitie_cwbvh,
                                                CpuKernel::ylitie_cwbvh_nearest,
                                                CpuKernel::stackless_afra,
                                                CpuKernel::stackless_binder,
                                                CpuKernel::gunther_packet,
                                                CpuKernel::stackless_binder_packet,
                                                CpuKernel::stackless_binder_aila,
                                                CpuKernel::stackless_hachisuka};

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

// The scene scale for widen_for_traversal, as the builders take it (here the whole mesh's box,
// which contains the centroids): hand-made trees store widened boxes like built ones.
inline float scene_scale_of(const Mesh& m) {
    Aabb all = empty_box();
    for (const Vec3& v : m.vertices) all = merge(all, v);
    return box_magnitude(all);
}

// A caterpillar tree over m's triangles (at least two): node k holds triangle k's leaf and node
// k + 1, so the depth is the triangle count, deeper than any builder makes. For the kernels'
// depth limits; validate_bvh accepts it.
inline HostBvh caterpillar_bvh(const Mesh& m) {
    const int32_t n = static_cast<int32_t>(m.triangle_count());
    HostBvh b;
    b.tris.resize(n);
    std::vector<Aabb> box(n), suffix(n);
    const float scale = scene_scale_of(m);
    for (int32_t i = 0; i < n; ++i) {
        Vec3 v0, v1, v2;
        load_triangle(m.view(), static_cast<uint32_t>(i), v0, v1, v2);
        b.tris[i] = {v0, i, v1, 0.0f, v2, 0.0f};
        box[i] = widen_for_traversal(merge(merge(Aabb{v0, v0}, v1), v2), scale);
    }
    suffix[n - 1] = box[n - 1];
    for (int32_t i = n - 2; i >= 0; --i) suffix[i] = merge(box[i], suffix[i + 1]);
    b.nodes.resize(n - 1);
    for (int32_t k = 0; k < n - 1; ++k) {
        BvhNode& nd = b.nodes[k];
        nd.child[0] = make_leaf_ref(k, 1);
        nd.child[1] = k + 1 < n - 1 ? k + 1 : make_leaf_ref(n - 1, 1);
        set_child_box(nd, 0, box[k]);
        set_child_box(nd, 1, suffix[k + 1]);
        nd.axis_info = split_axis_info(box[k], suffix[k + 1]);
        nd.parent = -1;
        if (k > 0) {  // node k is child 1 of node k - 1
            const int32_t pa = b.nodes[k - 1].axis_info;
            nd.parent = encode_parent(k - 1, axis_of(pa), low_child_is_1(pa));
        }
    }
    b.depth = n;
    return b;
}

// A comb over m's triangles (an even count, at least four): node k of the spine holds a twig
// (an inner node with two one-triangle leaves) and spine node k + 1; the last spine node holds
// two twigs. Both children of every spine node are inner, so deep rays flag pending children
// all the way down (the caterpillar flags none). Depth: triangles / 2 + 1.
inline HostBvh comb_bvh(const Mesh& m) {
    const int32_t n = static_cast<int32_t>(m.triangle_count()), twigs = n / 2, spine = twigs - 1;
    HostBvh b;
    b.tris.resize(n);
    std::vector<Aabb> box(n);
    const float scale = scene_scale_of(m);
    for (int32_t i = 0; i < n; ++i) {
        Vec3 v0, v1, v2;
        load_triangle(m.view(), static_cast<uint32_t>(i), v0, v1, v2);
        b.tris[i] = {v0, i, v1, 0.0f, v2, 0.0f};
        box[i] = widen_for_traversal(merge(merge(Aabb{v0, v0}, v1), v2), scale);
    }
    std::vector<Aabb> twig(twigs), suffix(twigs);
    for (int32_t j = 0; j < twigs; ++j) twig[j] = merge(box[2 * j], box[2 * j + 1]);
    suffix[twigs - 1] = twig[twigs - 1];
    for (int32_t j = twigs - 2; j >= 0; --j) suffix[j] = merge(twig[j], suffix[j + 1]);
    // Spine node k at index k, twig j at index spine + j.
    b.nodes.resize(spine + twigs);
    auto link = [&](int32_t child, int32_t parent, int side) {
        const int32_t pa = b.nodes[parent].axis_info;
        b.nodes[child].parent = encode_parent(parent, axis_of(pa), low_child_is_1(pa) == (side == 1));
    };
    for (int32_t j = 0; j < twigs; ++j) {
        BvhNode& t = b.nodes[spine + j];
        t.child[0] = make_leaf_ref(2 * j, 1);
        t.child[1] = make_leaf_ref(2 * j + 1, 1);
        set_child_box(t, 0, box[2 * j]);
        set_child_box(t, 1, box[2 * j + 1]);
        t.axis_info = split_axis_info(box[2 * j], box[2 * j + 1]);
    }
    for (int32_t k = 0; k < spine; ++k) {
        BvhNode& nd = b.nodes[k];
        const bool last = k + 1 == spine;
        nd.child[0] = spine + k;
        nd.child[1] = last ? spine + k + 1 : k + 1;
        set_child_box(nd, 0, twig[k]);
        set_child_box(nd, 1, suffix[k + 1]);
        nd.axis_info = split_axis_info(twig[k], suffix[k + 1]);
    }
    b.nodes[0].parent = -1;
    for (int32_t k = 0; k < spine; ++k) {
        link(spine + k, k, 0);
        link(k + 1 == spine ? spine + k + 1 : k + 1, k, 1);
    }
    b.depth = twigs + 1;
    return b;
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
// Counts the indices in [0, n) where bad(i), in parallel chunks; `first` is the smallest one.
template <class Bad>
int64_t count_bad(int64_t n, int64_t& first, Bad bad) {
    const int64_t threads = std::max<int64_t>(1, std::min<int64_t>(std::thread::hardware_concurrency(), n / 65536 + 1));
    std::vector<int64_t> counts(threads, 0), firsts(threads, -1);
    std::vector<std::thread> pool;
    for (int64_t k = 0; k < threads; ++k)
        pool.emplace_back([&, k] {
            for (int64_t i = n * k / threads; i < n * (k + 1) / threads; ++i)
                if (bad(i) && counts[k]++ == 0) firsts[k] = i;
        });
    for (auto& t : pool) t.join();
    int64_t total = 0;
    first = -1;
    for (int64_t k = 0; k < threads; ++k) {
        total += counts[k];
        if (first < 0 && firsts[k] >= 0) first = firsts[k];
    }
    return total;
}

inline ::testing::AssertionResult same_closest(const Mesh& m, const Ray* rays, const Hit* ref, const Hit* got, int64_t n,
                                               float rel_tol = 0.0f, float tie_tol = 1e-5f) {
    auto bad = [&](int64_t i) {
        const Hit& a = ref[i];
        const Hit& b = got[i];
        if (std::isnan(b.t)) return true;  // never written (the GPU tests poison the output with NaNs)
        if (a.prim < 0 || b.prim < 0) return a.prim != b.prim;
        if (a.prim == b.prim) return !(std::fabs(a.t - b.t) <= rel_tol * std::max(1.0f, std::fabs(a.t)));
        const float tol = std::max(rel_tol, tie_tol);
        return !(std::fabs(a.t - b.t) <= tol * std::max(1.0f, std::fabs(a.t)) && prim_hit_at(m, rays[i], b.prim, a.t, tol));
    };
    int64_t first = -1;
    const int64_t count = count_bad(n, first, bad);
    if (count == 0) return ::testing::AssertionSuccess();
    const Hit& a = ref[first];
    const Hit& b = got[first];
    return ::testing::AssertionFailure() << count << " of " << n << " rays differ; first: ray " << first << ": ref (t="
                                         << a.t << ", prim=" << a.prim << ") got (t=" << b.t << ", prim=" << b.prim << ")";
}
inline ::testing::AssertionResult same_closest(const Mesh& m, const std::vector<Ray>& rays, const std::vector<Hit>& ref,
                                               const std::vector<Hit>& got, float rel_tol = 0.0f,
                                               float tie_tol = 1e-5f) {
    if (ref.size() != rays.size() || got.size() != rays.size())
        return ::testing::AssertionFailure() << "hit counts differ from the ray count";
    return same_closest(m, rays.data(), ref.data(), got.data(), static_cast<int64_t>(rays.size()), rel_tol, tie_tol);
}

// Any hit: hit/miss equals the closest-hit result against the same tmax.
inline ::testing::AssertionResult same_occlusion(const Hit* closest, const Hit* any, int64_t n) {
    int64_t first = -1;
    const int64_t count = count_bad(n, first, [&](int64_t i) { return (closest[i].prim >= 0) != (any[i].prim >= 0); });
    if (count == 0) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << count << " of " << n << " rays differ; first: ray " << first;
}
// Any hit, checked as a record: hit/miss as the closest-hit result, every record written (no NaN
// t: the GPU tests poison the output first) and a hit's prim a triangle of the mesh at a t in
// [tmin, tmax] (which triangle may differ by traversal order; its edge cases are the GPU's own).
inline ::testing::AssertionResult same_any_hit(const Mesh& m, const Ray* rays, const Hit* closest, const Hit* any,
                                               int64_t n) {
    const int64_t tris = static_cast<int64_t>(m.indices.size() / 3);
    int64_t first = -1;
    const int64_t count = count_bad(n, first, [&](int64_t i) {
        const Hit& b = any[i];
        if (std::isnan(b.t) || (closest[i].prim >= 0) != (b.prim >= 0)) return true;
        return b.prim >= 0 && (b.prim >= tris || !(b.t >= rays[i].tmin && b.t <= rays[i].tmax));
    });
    if (count == 0) return ::testing::AssertionSuccess();
    return ::testing::AssertionFailure() << count << " of " << n << " rays differ; first: ray " << first
                                         << ": closest prim " << closest[first].prim << ", any (t=" << any[first].t
                                         << ", prim=" << any[first].prim << ")";
}
inline ::testing::AssertionResult same_occlusion(const std::vector<Hit>& closest, const std::vector<Hit>& any) {
    if (closest.size() != any.size()) return ::testing::AssertionFailure() << "hit counts differ";
    return same_occlusion(closest.data(), any.data(), static_cast<int64_t>(closest.size()));
}

}  // namespace grove::test
