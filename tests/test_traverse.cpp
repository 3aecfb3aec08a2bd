#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "grove/grove.hpp"
#include "src/core/bvh4.hpp"
#include "src/core/cwbvh.hpp"
#include "src/core/mtbvh.hpp"
#include "src/core/mtbvh_build.hpp"
#include "src/core/stackless_afra.hpp"
#include "src/core/stackless_binder.hpp"
#include "src/core/traverse.hpp"
#include "src/cpu/parallel.hpp"
#include "tests/test_util.hpp"

using namespace grove;

namespace {

// Sets one coordinate of v (get's counterpart).
void set(Vec3& v, int axis, float x) { (axis == 0 ? v.x : (axis == 1 ? v.y : v.z)) = x; }

void check_against_brute_force(const Mesh& m, const BuildConfig& cfg, int64_t nrays, uint32_t seed) {
    const HostBvh bvh = build_bvh_cpu(m.view(), cfg);
    const std::vector<Ray> rays = test::random_rays(m, nrays, seed);
    std::vector<Hit> ref(nrays), ref_any(nrays);
    trace_brute_force(m.view(), rays.data(), ref.data(), nrays, false);
    for (CpuKernel k : test::all_cpu_kernels) {
        SCOPED_TRACE(std::string(to_string(k)) + " on " + m.name + " " + to_string(cfg.builder));
        std::vector<Hit> got(nrays), any(nrays);
        trace_cpu(bvh.view(), rays.data(), got.data(), nrays, false, k);
        EXPECT_TRUE(test::same_closest(m, rays, ref, got));
        trace_cpu(bvh.view(), rays.data(), any.data(), nrays, true, k);
        EXPECT_TRUE(test::same_occlusion(ref, any));
    }
    // The brute-force any-hit agrees with its own closest hit.
    trace_brute_force(m.view(), rays.data(), ref_any.data(), nrays, true);
    EXPECT_TRUE(test::same_occlusion(ref, ref_any));
    int64_t hits = 0;
    for (const Hit& h : ref) hits += h.prim >= 0;
    EXPECT_GT(hits, nrays / 10) << "too few hits for a meaningful test";
}

}  // namespace

TEST(Traverse, RandomScenesAgainstBruteForce) {
    for (uint32_t seed : {11u, 12u, 13u}) {
        const Mesh scenes[] = {generate_soup(3000, seed), generate_terrain(4000, seed), generate_hairball(3000, seed)};
        for (const Mesh& m : scenes) {
            BuildConfig lbvh, fused, sah, sbvh;
            fused.variant = LbvhVariant::fused_apetrei;
            fused.max_leaf_size = 1;
            sah.builder = Builder::sah;
            sbvh.builder = Builder::sbvh;
            sbvh.sbvh_alpha = 0.0f;  // split wherever it pays, so that many triangles have parts
            // Counts that are not multiples of 32: the packet kernels' last packet is partial.
            check_against_brute_force(m, lbvh, 11999, seed);
            check_against_brute_force(m, fused, 4001, seed + 100);
            check_against_brute_force(m, sah, 3997, seed + 200);
            check_against_brute_force(m, sbvh, 4005, seed + 300);
        }
    }
}

TEST(Traverse, SingleTriangleAndDegenerates) {
    Mesh m;
    m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {5, 5, 5}, {6, 6, 6}};
    m.indices = {0, 1, 2, 3, 4, 3};  // the second triangle has zero area and is never hit
    const HostBvh bvh = build_bvh_cpu(m.view());
    std::vector<Ray> rays = {
        {{0.25f, 0.25f, -1}, 0, {0, 0, 1}, INFINITY},  // hits the first
        {{2, 2, -1}, 0, {0, 0, 1}, INFINITY},          // misses
        {{5.5f, 5.5f, 0}, 0, {0, 0, 1}, INFINITY},     // through the degenerate one
        {{0.25f, 0.25f, -1}, 0, {0, 0, 1}, 0.5f},      // too short
        {{0.25f, 0.25f, -1}, 2, {0, 0, 1}, 5},         // starts past it
    };
    for (CpuKernel k : test::all_cpu_kernels) {
        std::vector<Hit> h(rays.size());
        trace_cpu(bvh.view(), rays.data(), h.data(), static_cast<int64_t>(rays.size()), false, k);
        EXPECT_EQ(h[0].prim, 0);
        EXPECT_FLOAT_EQ(h[0].t, 1.0f);
        EXPECT_FLOAT_EQ(h[0].u, 0.25f);
        EXPECT_FLOAT_EQ(h[0].v, 0.25f);
        EXPECT_EQ(h[1].prim, -1);
        EXPECT_EQ(h[2].prim, -1);
        EXPECT_EQ(h[3].prim, -1);
        EXPECT_EQ(h[4].prim, -1);
    }
}

TEST(Traverse, WatertightSharedEdge) {
    // Two triangles sharing the diagonal of a unit square: rays along the diagonal hit one.
    Mesh m;
    m.vertices = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
    m.indices = {0, 1, 2, 0, 2, 3};
    const HostBvh bvh = build_bvh_cpu(m.view());
    std::vector<Ray> rays;
    for (int i = 0; i <= 64; ++i) {
        const float s = static_cast<float>(i) / 64.0f;
        rays.push_back({{s, s, 1}, 0, {0, 0, -1}, INFINITY});
        rays.push_back({{s, s, 1}, 0, {0.001f, -0.002f, -1}, INFINITY});
    }
    std::vector<Hit> h(rays.size());
    trace_cpu(bvh.view(), rays.data(), h.data(), static_cast<int64_t>(rays.size()), false);
    for (size_t i = 0; i < rays.size(); ++i) {
        const bool inside = rays[i].org.x + rays[i].dir.x > 0.0f && rays[i].org.x + rays[i].dir.x < 1.0f &&
                            rays[i].org.y + rays[i].dir.y > 0.0f && rays[i].org.y + rays[i].dir.y < 1.0f;
        if (inside) {
            EXPECT_GE(h[i].prim, 0) << "ray " << i << " fell through the shared edge";
        }
    }
}

// A hit lies in its triangle's box as ray_box sees it, however thin the triangle: else a
// traversal that meets the box with the hit distance as tmax culls it while another (a
// different order, the 8-wide tree's larger boxes) keeps it, and the kernels disagree. The
// float T / det of the sheared coordinates failed this by 0.3% on sponza_crytek's slivers.
TEST(Traverse, HitsStayInTheirTrianglesBoxes) {
    auto in_box = [](const Ray& r, Vec3 a, Vec3 b, Vec3 c, float t) {
        const Aabb box = merge(merge(merge(empty_box(), a), b), c);
        float te;
        return ray_box(make_ray_box_pre(r), box, r.tmin, t, te);
    };
    // The two rays of the full-size H200 run (2026-12-13) that the old distance got wrong.
    {
        const Vec3 a{-142.735001f, 41.9963989f, -63.6974983f}, b{129.764008f, 41.9963989f, -63.7048988f},
            c{130.218994f, 42.4466019f, -64.160202f};
        const Ray r{{24.9018402f, 41.599472f, -63.3274612f},
                    0.0f,
                    {-0.628604114f, 0.565491199f, -0.533925653f},
                    std::numeric_limits<float>::infinity()};
        float t, u, v;
        if (ray_triangle(r, make_ray_tri_pre(r), a, b, c, r.tmin, r.tmax, t, u, v)) {
            EXPECT_TRUE(in_box(r, a, b, c, t)) << t;
        }
    }
    {
        // The ray leaves the triangle's plane (y = 22.8178005 below its origin): no hit at t > 0.
        const Vec3 a{-946.888f, 22.8178005f, -49.2943001f}, b{-946.888f, 22.8178005f, 522.661987f},
            c{-943.88501f, 22.8178005f, 522.661987f};
        const Ray r{{-946.560486f, 22.8178406f, 372.94696f}, 0.0f, {0.480802715f, 0.319090992f, 0.816706479f}, 300.0f};
        float t, u, v;
        EXPECT_FALSE(ray_triangle(r, make_ray_tri_pre(r), a, b, c, r.tmin, r.tmax, t, u, v)) << t;
    }
    // Random slivers (long edges, heights down to 1e-4 of the length) and rays through them.
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u01(0.0f, 1.0f);
    int hits = 0;
    for (int it = 0; it < 200000; ++it) {
        const Vec3 p{u01(rng) * 200 - 100, u01(rng) * 200 - 100, u01(rng) * 200 - 100};
        const Vec3 e{u01(rng) * 2 - 1, u01(rng) * 2 - 1, u01(rng) * 2 - 1};
        const float len = 300.0f * u01(rng) + 1.0f, h = len * std::pow(10.0f, -4.0f * u01(rng));
        const Vec3 side{u01(rng) * 2 - 1, u01(rng) * 2 - 1, u01(rng) * 2 - 1};
        const Vec3 a = p, b = p + e * len, c = p + e * (len * u01(rng)) + side * h;
        // A ray from a random origin at a random point of the triangle.
        const float s = u01(rng), q = u01(rng) * (1.0f - s);
        const Vec3 target = a + (b - a) * s + (c - a) * q;
        const Vec3 o{u01(rng) * 400 - 200, u01(rng) * 400 - 200, u01(rng) * 400 - 200};
        const Vec3 d = normalize_rn(target - o);
        const Ray r{o, 0.0f, d, std::numeric_limits<float>::infinity()};
        float t, uu, vv;
        if (!ray_triangle(r, make_ray_tri_pre(r), a, b, c, r.tmin, r.tmax, t, uu, vv)) continue;
        ++hits;
        ASSERT_TRUE(in_box(r, a, b, c, t)) << "iteration " << it << " t " << t;
    }
    EXPECT_GT(hits, 100000);
}

// The device's shear rows (GROVE_TRI_ROWS) give the permuted form's answers: the same hits and
// misses, t and barycentrics (equal as floats; a zero may differ in sign), on random
// triangles, slivers, triangles with vertices on the ray's axis planes (exact zeros in the
// edge functions), shared edges hit through their vertices, and rays along the axes.
TEST(Traverse, ShearRowsEqualThePermutation) {
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u01(0.0f, 1.0f);
    auto pick = [&](float s) { return std::round(u01(rng) * 8.0f) * s; };  // on a coarse grid: exact zeros
    int64_t hits = 0, zeros = 0;
    for (int it = 0; it < 400000; ++it) {
        const bool grid = it % 2 == 0;
        auto vtx = [&]() {
            return grid ? Vec3{pick(0.25f) - 1, pick(0.25f) - 1, pick(0.25f) - 1}
                        : Vec3{u01(rng) * 4 - 2, u01(rng) * 4 - 2, u01(rng) * 4 - 2};
        };
        const Vec3 a = vtx(), b = vtx(), c = it % 5 == 0 ? a + (b - a) * u01(rng) : vtx();  // some degenerate
        Vec3 o = grid ? Vec3{pick(0.5f) - 2, pick(0.5f) - 2, pick(0.5f) - 2} : vtx() * 3.0f;
        Vec3 d;
        switch (it % 7) {
            case 0: d = Vec3{0, 0, 1}; break;                        // along an axis
            case 1: d = Vec3{0, -1, 0}; break;
            case 2: d = normalize_rn(a - o); break;                   // through a vertex
            case 3: d = normalize_rn((a + b) * 0.5f - o); break;      // through an edge's midpoint
            default: d = normalize_rn(a + (b - a) * u01(rng) + (c - a) * (0.5f * u01(rng)) - o);
        }
        if (!(d.x == d.x) || (d.x == 0 && d.y == 0 && d.z == 0)) continue;
        const Ray r{o, 0.0f, d, std::numeric_limits<float>::infinity()};
        const RayTriPre p = make_ray_tri_pre(r);
        float t0 = -1, u0 = -1, v0 = -1, t1 = -1, u1 = -1, v1 = -1;
        const bool h0 = ray_triangle_form<false>(r, p, a, b, c, r.tmin, r.tmax, t0, u0, v0);
        const bool h1 = ray_triangle_form<true>(r, p, a, b, c, r.tmin, r.tmax, t1, u1, v1);
        ASSERT_EQ(h0, h1) << "iteration " << it;
        if (!h0) continue;
        ++hits;
        zeros += u0 == 0.0f || v0 == 0.0f;
        ASSERT_EQ(t0, t1) << "iteration " << it;
        ASSERT_EQ(u0, u1) << "iteration " << it;
        ASSERT_EQ(v0, v1) << "iteration " << it;
    }
    EXPECT_GT(hits, 50000);
    EXPECT_GT(zeros, 100) << "too few hits on edges for the zero cases to count";
}

// A box is never culled while it holds a triangle hit at t <= tmax: for hits on slivers near
// their edges, from origins next to the triangle out to 8x the scene's magnitude (AO rays to
// distant cameras), some nearly parallel to an axis plane, both slab forms (the subtraction
// and Aila & Laine's FMA) keep the triangle's widened box at tmax = t. This is what lets
// kernels with different box tests or trees agree hit for hit. On the exact (unwidened) boxes
// the FMA form culls 18% of these hits from origins next to the triangle.
// The device's integer span forms (GROVE_BOX_IMNMX) against the float ones the host runs:
// exact wherever the float result is >= +0 by their rule, and otherwise never a narrower
// interval, so a box the float test keeps is kept.
TEST(Traverse, IntegerSpansAreExactOrWider) {
    std::mt19937 rng(11);
    const float inf = std::numeric_limits<float>::infinity();
    const float specials[] = {0.0f, -0.0f, inf, -inf, 1e-30f, -1e-30f, 1.0f, -1.0f, 3e38f, -3e38f};
    std::uniform_real_distribution<float> wide(-1000.0f, 1000.0f);
    std::uniform_int_distribution<int> pick(0, 9);
    const auto draw = [&] { return pick(rng) < 2 ? specials[pick(rng)] : wide(rng); };
    int kept = 0, widened = 0;
    for (int it = 0; it < 400000; ++it) {
        const float a = draw(), b = draw(), c = draw(), d = draw(), e = draw(), f = draw();
        float tmin = draw(), tmax = draw();
        if (it % 2) tmin = std::fabs(tmin);  // half the rays with tmin >= +0, as every ray grove makes
        const float fb = max_f(max_f(a, b), max_f(c, tmin)), ib = span_begin_int(a, b, c, tmin);
        const float fe = min_f(min_f(d, e), min_f(f, tmax)), ie = span_end_int(d, e, f, tmax);
        ASSERT_LE(ib, fb) << a << " " << b << " " << c << " " << tmin;
        ASSERT_GE(ie, fe) << d << " " << e << " " << f << " " << tmax;
        if (!std::signbit(tmin)) {
            ASSERT_EQ(ib, fb) << a << " " << b << " " << c << " " << tmin;
        }
        if (d >= 0 && e >= 0 && f >= 0 && tmax >= 0) {
            ASSERT_EQ(ie, fe) << d << " " << e << " " << f << " " << tmax;
        }
        if (fb <= fe * box_far_scale) {
            ++kept;
            ASSERT_TRUE(ib <= ie * box_far_scale);
        } else if (ib <= ie * box_far_scale) {
            ++widened;
        }
    }
    EXPECT_GT(kept, 1000);
    // With tmin >= 0, only a negative exit of -0's ilk can widen; the test sees some at all.
    EXPECT_GT(widened, 0);
}

TEST(Traverse, BoxTestsKeepEveryHit) {
    const float scale = 100.0f;  // the scene's magnitude: vertices in [-100, 100]^3
    for (const float k : {0.01f, 1.0f, 4.0f, 8.0f}) {
        std::mt19937 rng(11);
        std::uniform_real_distribution<float> u01(0.0f, 1.0f);
        int64_t hits = 0, culled_sub = 0, culled_fma = 0;
        for (int it = 0; it < 100000; ++it) {
            const Vec3 p{(u01(rng) * 2 - 1) * scale, (u01(rng) * 2 - 1) * scale, (u01(rng) * 2 - 1) * scale};
            Vec3 a = p, b = p, c = p;
            const float len = scale * u01(rng) + 0.01f, h = len * std::pow(10.0f, -5.0f * u01(rng));
            if (it % 2) {  // axis-aligned slivers, long edge on a face of the box
                const int ax = it % 3, off = (ax + 1 + (it / 3) % 2) % 3;
                set(b, ax, get(p, ax) + len);
                set(c, ax, get(p, ax) + len * u01(rng));
                set(c, off, get(p, off) + h);
            } else {
                const Vec3 e{u01(rng) * 2 - 1, u01(rng) * 2 - 1, u01(rng) * 2 - 1};
                const Vec3 side{u01(rng) * 2 - 1, u01(rng) * 2 - 1, u01(rng) * 2 - 1};
                b = p + e * len;
                c = p + e * (len * u01(rng)) + side * h;
            }
            // Half the targets within 1e-7..1 of an edge, in barycentric terms.
            float s = u01(rng), q = u01(rng) * (1.0f - s);
            if (it % 4 < 2) {
                const float g = std::pow(10.0f, -7.0f * u01(rng));
                if (it % 8 < 4) q = g * (1.0f - s); else s = 1.0f - q - g;
            }
            const Vec3 target = a + (b - a) * s + (c - a) * q;
            Vec3 dir{u01(rng) * 2 - 1, u01(rng) * 2 - 1, u01(rng) * 2 - 1};
            if (it % 3 == 0) set(dir, (it / 3) % 3, std::pow(10.0f, -1.0f - 6.0f * u01(rng)) * (u01(rng) < 0.5f ? -1 : 1));
            const Vec3 o = target - normalize_rn(dir) * (k * scale * (0.5f + u01(rng)));
            const Ray r{o, 0.0f, normalize_rn(target - o), std::numeric_limits<float>::infinity()};
            float t, uu, vv;
            if (!ray_triangle(r, make_ray_tri_pre(r), a, b, c, r.tmin, r.tmax, t, uu, vv)) continue;
            ++hits;
            const Aabb box = widen_for_traversal(merge(merge(merge(empty_box(), a), b), c), scale);
            const RayBoxPre bp = make_ray_box_pre(r);
            float te;
            culled_sub += !ray_box_sub(bp, box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z, r.tmin, t, te);
            culled_fma += !ray_box_fma(bp, box.lo.x, box.hi.x, box.lo.y, box.hi.y, box.lo.z, box.hi.z, r.tmin, t, te);
        }
        EXPECT_GT(hits, 80000) << "origins at " << k << "x";
        EXPECT_EQ(culled_sub, 0) << "origins at " << k << "x the scene's magnitude, subtraction form";
        EXPECT_EQ(culled_fma, 0) << "origins at " << k << "x the scene's magnitude, FMA form";
    }
}

// Rays grazing the long edges of slivers, from close by and from up to 4x the scene's magnitude away:
// the float triangle test accepts points a few ulps of |v - o| outside the exact triangle, so
// every tree must store boxes that contain them (widen_for_traversal), or a tight box culls a
// ray that brute force hits. On unwidened boxes this failed for every builder.
TEST(Traverse, EdgeGrazingRaysAgreeWithBruteForce) {
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u01(0.0f, 1.0f);
    auto v3 = [&](float s) { return Vec3{(u01(rng) * 2 - 1) * s, (u01(rng) * 2 - 1) * s, (u01(rng) * 2 - 1) * s}; };
    Mesh m;
    m.name = "slivers";
    const int tris = 3000;
    for (int i = 0; i < tris; ++i) {
        // Architectural slivers: the long edge a-b along an axis (so it lies on a face of the
        // triangle's box), c off it by down to 1e-4 of the length, half of them flat in a plane
        // of constant coordinate.
        const Vec3 p = v3(100.0f);
        const int ax = i % 3;
        const float len = 100.0f * u01(rng) + 1.0f, h = len * std::pow(10.0f, -4.0f * u01(rng));
        Vec3 b = p, c = p;
        set(b, ax, get(p, ax) + len);
        set(c, ax, get(p, ax) + len * u01(rng));
        const int off = (ax + 1 + (i / 3) % 2) % 3;
        set(c, off, get(p, off) + h);
        if (i % 2) set(c, 3 - ax - off, get(p, 3 - ax - off) + h * (u01(rng) * 2 - 1));
        const uint32_t base = static_cast<uint32_t>(m.vertices.size());
        m.vertices.push_back(p);
        m.vertices.push_back(b);
        m.vertices.push_back(c);
        for (uint32_t k = 0; k < 3; ++k) m.indices.push_back(base + k);
    }
    const int64_t n = 100000;
    std::vector<Ray> rays(n);
    for (int64_t i = 0; i < n; ++i) {
        const uint32_t t = static_cast<uint32_t>(u01(rng) * tris) % tris;
        const Vec3 a = m.vertices[3 * t], b = m.vertices[3 * t + 1];
        // A point up to 8 ulps of the edge's length outside the edge (so outside the box face
        // the edge lies on), where the float test may still say hit.
        Vec3 target = a + (b - a) * u01(rng);
        const int ax = static_cast<int>(t % 3), off = (ax + 1 + (t / 3) % 2) % 3;
        set(target, off, get(target, off) - std::fabs(get(b, ax) - get(a, ax)) * u01(rng) * 0x1p-21f);
        // Mostly from close by, where ray_box's relative slack on the exit distance is
        // smallest; a quarter from up to 4x the scene's magnitude away.
        const Vec3 o =
            i % 4 == 0 ? v3(800.0f) : target + normalize_rn(v3(1.0f)) * std::pow(10.0f, 3.0f * u01(rng) - 2.0f);
        rays[i] = Ray{o, 0.0f, normalize_rn(target - o), std::numeric_limits<float>::infinity()};
    }
    // The ray of the full-size sponza_crytek run (view up, AO ray 7884705) that only the CWBVH
    // found: it misses prim 58507's box face y = 91.4644012 by 2.1e-6, and the float test
    // accepts it. Appended as the last triangle and ray. Since the shear multiplies by the
    // reciprocal the float test accepts its neighbour with dir.x one ulp up instead (missing the
    // face by 2.09e-6), so that is the ray here.
    {
        const uint32_t base = static_cast<uint32_t>(m.vertices.size());
        m.vertices.push_back({0x1.5cf6fep+6f, 0x1.6ddb8cp+6f, 0x1.25134p+4f});
        m.vertices.push_back({-0x1.91d2f2p+6f, 0x1.6b18fcp+6f, 0x1.25134p+4f});
        m.vertices.push_back({-0x1.91d2f2p+6f, 0x1.6ddb8cp+6f, 0x1.25134p+4f});
        for (uint32_t k = 0; k < 3; ++k) m.indices.push_back(base + k);
        rays.push_back({{-0x1.04282ap+4f, 0x1.6dfecep+6f, 0x1.2479dap+4f},
                        0.0f,
                        {0x1.47ea48p-1f, -0x1.0a1edep-1f, 0x1.21797cp-1f},
                        50.0f});
    }
    const int64_t nr = static_cast<int64_t>(rays.size());
    std::vector<Hit> ref(nr);
    trace_brute_force(m.view(), rays.data(), ref.data(), nr, false);
    EXPECT_EQ(ref.back().prim, tris) << "the float test no longer accepts the sponza_crytek ray";
    int64_t hits = 0;
    for (const Hit& h : ref) hits += h.prim >= 0;
    EXPECT_GT(hits, n / 4);
    for (Builder builder : {Builder::lbvh, Builder::sah, Builder::sbvh, Builder::ploc, Builder::hploc}) {
        BuildConfig cfg;
        cfg.builder = builder;
        const HostBvh bvh = build_bvh_cpu(m.view(), cfg);
        for (CpuKernel k : test::all_cpu_kernels) {
            SCOPED_TRACE(std::string(to_string(k)) + " " + to_string(builder));
            std::vector<Hit> got(nr), any(nr);
            trace_cpu(bvh.view(), rays.data(), got.data(), nr, false, k);
            EXPECT_TRUE(test::same_closest(m, rays, ref, got));
            trace_cpu(bvh.view(), rays.data(), any.data(), nr, true, k);
            EXPECT_TRUE(test::same_occlusion(ref, any));
        }
    }
}

TEST(Traverse, StandardSceneKernelsAgree) {
    if (!test::scenes_dir()) GTEST_SKIP() << "no standard scene folder";
    for (const char* name : {"conference", "sibenik"}) {
        const Scene s = load_scene(name);
        BuildConfig lb, sah, sbvh;
        sah.builder = Builder::sah;
        sbvh.builder = Builder::sbvh;
        const HostBvh b_l = build_bvh_cpu(s.mesh.view(), lb), b_s = build_bvh_cpu(s.mesh.view(), sah),
                      b_b = build_bvh_cpu(s.mesh.view(), sbvh);
        ASSERT_NO_THROW(validate_bvh(b_b.view(), s.mesh.view(), true));
        for (int v = 0; v < 2; ++v) {
            const CameraFrame cam = make_camera(s.views[v], 128, 96, s.near_t, s.far_t);
            const std::vector<Ray> primary = generate_primary_rays(cam);
            std::vector<Hit> ref(primary.size());
            trace_cpu(b_l.view(), primary.data(), ref.data(), static_cast<int64_t>(ref.size()), false);
            for (RayType type : {RayType::primary, RayType::ao, RayType::diffuse}) {
                std::vector<Ray> rays = primary;
                if (type != RayType::primary) {
                    SecondaryParams p = secondary_params(s, type, static_cast<uint32_t>(v));
                    p.samples = 4;
                    rays = generate_secondary_rays(s.mesh.view(), primary, ref, p);
                }
                const int64_t n = static_cast<int64_t>(rays.size());
                std::vector<Hit> closest(n);
                trace_cpu(b_l.view(), rays.data(), closest.data(), n, false, CpuKernel::stack);
                for (const HostBvh* b : {&b_l, &b_s, &b_b})
                    for (CpuKernel k :
                         test::all_cpu_kernels) {
                        SCOPED_TRACE(std::string(name) + " view " + std::to_string(v) + " " + to_string(type) + " " +
                                     to_string(k) + (b == &b_s ? " sah" : (b == &b_b ? " sbvh" : " lbvh")));
                        std::vector<Hit> got(n), any(n);
                        trace_cpu(b->view(), rays.data(), got.data(), n, false, k);
                        EXPECT_TRUE(test::same_closest(s.mesh, rays, closest, got));
                        trace_cpu(b->view(), rays.data(), any.data(), n, true, k);
                        EXPECT_TRUE(test::same_occlusion(closest, any));
                    }
            }
        }
    }
}

TEST(Traverse, BadRays) {
    std::vector<Ray> rays = {{{0, 0, 0}, 0, {0, 0, 0}, 1}};
    EXPECT_THROW(validate_rays(rays.data(), 1), Error);
    rays[0] = {{NAN, 0, 0}, 0, {0, 0, 1}, 1};
    EXPECT_THROW(validate_rays(rays.data(), 1), Error);
    rays[0] = {{0, 0, 0}, NAN, {0, 0, 1}, 1};
    EXPECT_THROW(validate_rays(rays.data(), 1), Error);
}

// The host's SSE test of both children is the scalar ray_box pair bit for bit: same mask,
// same entry distances (including -0 and infinities), on random boxes and rays with zero,
// tiny and huge direction components, and on flat and inverted-range boxes.
// The host SSE leaf test (four triangles a register) against the generic loop, bit for bit:
// a loader of another type takes the generic path. Rays aimed at vertices and edges reach the
// exact-zero edge functions; leaves of up to 15 triangles take several chunks.
struct GenericTriLoader {
    DirectTriLoader d;
    void operator()(int32_t i, Vec3& v0, Vec3& v1, Vec3& v2, int32_t& prim) const { d(i, v0, v1, v2, prim); }
};

TEST(Traverse, SseLeafTestMatchesTheGenericLoop) {
    Mesh grid = generate_terrain(6000, 3);
    for (const Mesh& m : {generate_hairball(8000, 2), grid, generate_soup(3000, 4)})
        for (int leaf : {1, 3, 4, 5, 8, 15}) {
            BuildConfig cfg;
            cfg.max_leaf_size = leaf;
            const HostBvh bvh = build_bvh_cpu(m.view(), cfg);
            const BvhView v = bvh.view();
            const DirectNodeLoader ln{v.nodes};
            const DirectTriLoader fast{v.tris};
            const GenericTriLoader slow{{v.tris}};
            const std::vector<Ray> rays = test::random_rays(m, 6000, 11 + leaf);
            int64_t hits = 0;
            for (size_t i = 0; i < rays.size(); ++i) {
                for (bool any : {false, true}) {
                    const Hit a = any ? trace_stack<true>(ln, fast, rays[i]) : trace_stack<false>(ln, fast, rays[i]);
                    const Hit b = any ? trace_stack<true>(ln, slow, rays[i]) : trace_stack<false>(ln, slow, rays[i]);
                    ASSERT_EQ(0, std::memcmp(&a, &b, sizeof(Hit)))
                        << m.name << " leaf " << leaf << " ray " << i << (any ? " any" : " closest") << ": t " << a.t
                        << " vs " << b.t << ", prim " << a.prim << " vs " << b.prim;
                    hits += a.prim >= 0;
                }
            }
            EXPECT_GT(hits, 1000) << m.name << " leaf " << leaf;
        }
}

// The 4-wide collapse keeps every leaf of the binary tree exactly once, each child box is the
// binary tree's box of that subtree, and it is no deeper than the binary tree.
TEST(Traverse, Bvh4CollapseKeepsEveryLeafOnce) {
    for (const Mesh& m : {generate_hairball(5000, 3), generate_terrain(3), generate_soup(7, 2)}) {
        const HostBvh b = build_bvh_cpu(m.view());
        const HostBvh4 w = collapse_bvh4(b.view());
        std::vector<int32_t> leaves2, leaves4;
        for (const BvhNode& n : b.nodes)
            for (int k = 0; k < 2; ++k)
                if (is_leaf_ref(n.child[k])) leaves2.push_back(n.child[k]);
        int64_t reached = 0;
        std::vector<int32_t> todo{0};
        while (!todo.empty()) {
            const Bvh4Node& n = w.nodes[todo.back()];
            todo.pop_back();
            ++reached;
            ASSERT_GE(n.count, 2);
            ASSERT_LE(n.count, 4);
            for (int k = n.count; k < 4; ++k) ASSERT_EQ(n.child[k], done_ref);  // what the GPU skips them by
            for (int k = 0; k < n.count; ++k) {
                if (is_leaf_ref(n.child[k]))
                    leaves4.push_back(n.child[k]);
                else
                    todo.push_back(n.child[k]);
            }
        }
        EXPECT_EQ(reached, static_cast<int64_t>(w.nodes.size()));
        std::sort(leaves2.begin(), leaves2.end());
        std::sort(leaves4.begin(), leaves4.end());
        EXPECT_EQ(leaves2, leaves4) << m.name;
        EXPECT_LE(w.depth, b.depth) << m.name;
    }
}

// The threaded trees: per octant every node of the binary tree once (the empty padding leaf
// aside), a parent before its children, the near child of the split axis first, skip links to
// the end of the subtree, and each entry's planes its box's in the octant's order.
TEST(Traverse, MtbvhThreadsEveryNodeOnce) {
    for (const Mesh& m : {generate_hairball(5000, 3), generate_terrain(3), generate_soup(7, 2), generate_soup(1, 2)}) {
        for (Builder builder : {Builder::lbvh, Builder::sbvh}) {
            BuildConfig cfg;
            cfg.builder = builder;
            const HostBvh b = build_bvh_cpu(m.view(), cfg);
            const HostMtbvh t = thread_mtbvh(b.view());
            ASSERT_EQ(t.nodes.size(), 8 * static_cast<size_t>(t.entry_count));
            std::vector<int32_t> leaves2;
            for (const BvhNode& n : b.nodes)
                for (int k = 0; k < 2; ++k)
                    if (is_leaf_ref(n.child[k]) && leaf_count(n.child[k]) > 0) leaves2.push_back(n.child[k]);
            std::sort(leaves2.begin(), leaves2.end());
            EXPECT_EQ(t.entry_count, static_cast<int32_t>(b.nodes.size() + leaves2.size() + 1)) << m.name;
            for (int o = 0; o < 8; ++o) {
                SCOPED_TRACE(m.name + " octant " + std::to_string(o));
                const MtbvhNode* e = t.nodes.data() + static_cast<size_t>(o) * t.entry_count;
                // Replays the tree in its order, near child first, and checks the entries against it.
                int32_t at = 0;
                std::vector<int32_t> leaves;
                struct Item {
                    int32_t ref;
                    Aabb box;
                    int32_t ends = -1;  // >= 0: no node, the end of that entry's subtree
                };
                const BvhNode& r = b.nodes[0];
                std::vector<Item> todo{{0, merge(child_box(r, 0), child_box(r, 1))}};
                while (!todo.empty()) {
                    const Item it = todo.back();
                    todo.pop_back();
                    if (it.ends >= 0) {
                        const int32_t want = at == t.entry_count - 1 ? done_ref : o * t.entry_count + at;
                        EXPECT_EQ(e[it.ends].ref, want) << "entry " << it.ends << "'s skip link";
                        continue;
                    }
                    ASSERT_LT(at, t.entry_count);
                    const MtbvhNode& n = e[at];
                    const Aabb& x = it.box;
                    EXPECT_EQ(n.near_x, o & 1 ? x.hi.x : x.lo.x);
                    EXPECT_EQ(n.far_x, o & 1 ? x.lo.x : x.hi.x);
                    EXPECT_EQ(n.near_y, o & 2 ? x.hi.y : x.lo.y);
                    EXPECT_EQ(n.far_y, o & 2 ? x.lo.y : x.hi.y);
                    EXPECT_EQ(n.near_z, o & 4 ? x.hi.z : x.lo.z);
                    EXPECT_EQ(n.far_z, o & 4 ? x.lo.z : x.hi.z);
                    if (is_leaf_ref(it.ref)) {
                        EXPECT_EQ(n.ref, it.ref);
                        leaves.push_back(it.ref);
                    } else {
                        ASSERT_GT(n.ref, o * t.entry_count + at);
                        todo.push_back({0, {}, at});
                        const BvhNode& bn = b.nodes[it.ref];
                        const int axis = axis_of(bn.axis_info), low = low_child_is_1(bn.axis_info) ? 1 : 0;
                        const int first = (o >> axis) & 1 ? 1 - low : low;
                        for (int k : {1 - first, first})  // the near child on top
                            if (!(is_leaf_ref(bn.child[k]) && leaf_count(bn.child[k]) == 0))
                                todo.push_back({bn.child[k], child_box(bn, k)});
                    }
                    ++at;
                }
                EXPECT_EQ(at, t.entry_count - 1);  // and the end entry
                EXPECT_EQ(e[at].ref, done_ref);
                const Ray any{
                    {0, 0, 0}, 0, {o & 1 ? -1.0f : 1.0f, o & 2 ? -1.0f : 1.0f, o & 4 ? -1.0f : 1.0f}, INFINITY};
                EXPECT_FALSE(mtbvh_box(make_ray_box_pre(any), e[at], 0.0f, INFINITY)) << "the end entry's box is hit";
                std::sort(leaves.begin(), leaves.end());
                EXPECT_EQ(leaves, leaves2);
            }
        }
    }
    EXPECT_THROW(thread_mtbvh(BvhView{}), Error);
    HostBvh loop = build_bvh_cpu(generate_soup(50, 1).view());
    loop.nodes[1].child[0] = 1;  // a node that is its own child
    EXPECT_THROW(thread_mtbvh(loop.view()), Error);
    HostBvh twice = build_bvh_cpu(generate_soup(50, 1).view());
    const int32_t inner = twice.nodes[0].child[0] >= 0 ? twice.nodes[0].child[0] : twice.nodes[0].child[1];
    ASSERT_GT(inner, 0);
    twice.nodes[0].child[0] = twice.nodes[0].child[1] = inner;  // one child in both slots
    EXPECT_THROW(thread_mtbvh(twice.view()), Error);
    HostBvh shallow = build_bvh_cpu(generate_soup(50, 1).view());
    shallow.depth = 2;  // deeper than its depth field
    EXPECT_THROW(thread_mtbvh(shallow.view()), Error);
}

// The per-node threading steps (attach_mtbvh's, and thread_mtbvh's on the CPU's threads), run here
// one node at a time in order, give thread_mtbvh's trees entry for entry on every builder's trees
// (the fused build's unused slot included), and refuse broken trees.
TEST(Traverse, MtbvhStepsEqualTheHostThreading) {
    const auto steps = [](const HostBvh& b, int32_t max_edges, HostMtbvh& out) {
        const int32_t n = static_cast<int32_t>(b.nodes.size());
        std::vector<int32_t> sizes(static_cast<size_t>(n), 0);
        for (int32_t i = 0; i < n; ++i)
            if (!mtbvh_count_step(b.nodes.data(), n, max_edges, i, sizes.data())) return false;
        out.entry_count = sizes[0] + 1;
        out.nodes.assign(8 * static_cast<size_t>(out.entry_count), MtbvhNode{});
        for (int o = 0; o < 8; ++o)
            for (int32_t i = 0; i < n; ++i)
                mtbvh_entry_step(b.nodes.data(), n, max_edges, sizes.data(), out.entry_count, o, i, out.nodes.data());
        return true;
    };
    for (const Mesh& m : {generate_hairball(3000, 5), generate_terrain(5), generate_soup(7, 2), generate_soup(1, 2)}) {
        BuildConfig lbvh, fused, sah, sbvh, ploc;
        fused.variant = LbvhVariant::fused_apetrei;
        sah.builder = Builder::sah;
        sbvh.builder = Builder::sbvh;
        ploc.builder = Builder::ploc;
        for (const BuildConfig& cfg : {lbvh, fused, sah, sbvh, ploc}) {
            SCOPED_TRACE(m.name + " " + to_string(cfg.builder) + " " + to_string(cfg.variant));
            const HostBvh b = build_bvh_cpu(m.view(), cfg);
            const HostMtbvh want = thread_mtbvh(b.view());
            HostMtbvh got;
            ASSERT_TRUE(steps(b, b.depth, got));
            ASSERT_EQ(got.entry_count, want.entry_count);
            ASSERT_EQ(got.nodes.size(), want.nodes.size());
            EXPECT_EQ(0, std::memcmp(got.nodes.data(), want.nodes.data(), sizeof(MtbvhNode) * want.nodes.size()));
        }
    }
    const Mesh m = generate_soup(60, 1);
    const HostBvh b = build_bvh_cpu(m.view());
    HostMtbvh out;
    EXPECT_FALSE(steps(b, b.depth - 3, out)) << "a depth field too small";
    HostBvh unlinked = b;
    unlinked.nodes[unlinked.nodes[0].child[0] >= 0 ? unlinked.nodes[0].child[0] : unlinked.nodes[0].child[1]].parent =
        -1;
    EXPECT_FALSE(steps(unlinked, b.depth, out)) << "a child that does not link back";
}

TEST(Traverse, ChildBoxTestMatchesScalar) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-10.0f, 10.0f);
    auto pick_dir = [&]() {
        const float choices[] = {0.0f, -0.0f, 1e-30f, -1e-30f, 1e30f};
        std::uniform_int_distribution<int> c(0, 7);
        const int k = c(rng);
        return k < 5 ? choices[k] : u(rng);
    };
    int64_t hits = 0, checked = 0;
    for (int i = 0; i < 200000; ++i) {
        BvhNode n{};
        for (int c = 0; c < 2; ++c) {
            float v[6];
            for (float& x : v) x = u(rng);
            if (i % 7 == 0) v[1] = v[0];  // a flat slab
            set_child_box(n, c,
                          Aabb{{std::min(v[0], v[1]), std::min(v[2], v[3]), std::min(v[4], v[5])},
                               {std::max(v[0], v[1]), std::max(v[2], v[3]), std::max(v[4], v[5])}});
        }
        if (i % 11 == 0) std::swap(n.c1_lo_y, n.c1_hi_y);  // an inverted (empty) range
        Ray r{};
        r.org = {u(rng), u(rng), u(rng)};
        r.dir = {pick_dir(), pick_dir(), pick_dir()};
        if (r.dir.x == 0.0f && r.dir.y == 0.0f && r.dir.z == 0.0f) r.dir.x = 1.0f;
        const RayBoxPre pre = make_ray_box_pre(r);
        const float tmin = i % 3 == 0 ? 0.0f : std::abs(u(rng));
        const float tmax = i % 5 == 0 ? INFINITY : tmin + std::abs(u(rng));
        float a0, a1, s0, s1;
        const int ma = test_children(n, pre, tmin, tmax, a0, a1);
        const int ms = test_children_scalar(n, pre, tmin, tmax, s0, s1);
        ASSERT_EQ(ma, ms) << "case " << i;
        ASSERT_EQ(0, std::memcmp(&a0, &s0, 4)) << "case " << i << ": " << a0 << " vs " << s0;
        ASSERT_EQ(0, std::memcmp(&a1, &s1, 4)) << "case " << i << ": " << a1 << " vs " << s1;
        hits += (ma & 1) + (ma >> 1);
        ++checked;
    }
    EXPECT_GT(hits, checked / 20);
}

// The 8-wide collapse passes its structural check (every primitive once, quantized boxes
// around their children) on LBVH and SAH trees of every leaf size, on tiny meshes and on a
// mesh far from the origin; the check catches a corrupted node.
TEST(Traverse, CwbvhCollapseIsValid) {
    Mesh far = generate_soup(2000, 8);
    for (Vec3& v : far.vertices) v = {v.x * 1e-3f + 1e4f, v.y * 1e-3f - 3e3f, v.z + 7.0f};
    Mesh one;
    one.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    one.indices = {0, 1, 2};
    for (const Mesh& m : {generate_hairball(5000, 3), generate_terrain(4000, 3), generate_soup(7, 2), far, one})
        for (int leaf : {1, 3, 4, 8, 15})
            for (Builder bu : {Builder::lbvh, Builder::sah}) {
                BuildConfig cfg;
                cfg.max_leaf_size = leaf;
                cfg.builder = bu;
                const HostBvh b = build_bvh_cpu(m.view(), cfg);
                const HostCwbvh w = collapse_cwbvh(b.view());
                SCOPED_TRACE(m.name + " leaf " + std::to_string(leaf) + " " + to_string(bu));
                EXPECT_NO_THROW(validate_cwbvh(w.view(), m.view()));
                // Deterministic under threads (the GPU runs the same steps and must match it).
                const HostCwbvh again = collapse_cwbvh(b.view());
                ASSERT_EQ(again.nodes.size(), w.nodes.size());
                EXPECT_EQ(0, std::memcmp(again.nodes.data(), w.nodes.data(), sizeof(CwbvhNode) * w.nodes.size()));
                EXPECT_EQ(0, std::memcmp(again.tris.data(), w.tris.data(), sizeof(PackedTri) * w.tris.size()));
                EXPECT_LE(w.depth, b.depth);
                // Leaves of more than 3 triangles take several slots (and past 8, a node of their own).
                if (m.triangle_count() > 1000 && leaf <= 4) {
                    EXPECT_LT(w.nodes.size(), b.nodes.size() / 2);
                }
            }
    const Mesh m = generate_hairball(3000, 5);
    const HostBvh b = build_bvh_cpu(m.view());
    const HostCwbvh good = collapse_cwbvh(b.view());
    auto corrupt = [&](auto change) {
        HostCwbvh w = good;
        change(w);
        return w;
    };
    EXPECT_THROW(validate_cwbvh(corrupt([](HostCwbvh& w) {
                                    w.nodes[0].qhi_x[0] = 0, w.nodes[0].qhi_x[1] = 0, w.nodes[0].qhi_x[2] = 0;
                                }).view(),
                                m.view()),
                 Error);
    EXPECT_THROW(validate_cwbvh(corrupt([](HostCwbvh& w) {
                                    std::swap(w.tris[0], w.tris[1]);
                                    w.tris[1] = w.tris[0];
                                }).view(),
                                m.view()),
                 Error);
    EXPECT_THROW(validate_cwbvh(corrupt([](HostCwbvh& w) { w.nodes[0].imask ^= 0xFF; }).view(), m.view()), Error);
    EXPECT_THROW(validate_cwbvh(corrupt([](HostCwbvh& w) { w.depth += 1; }).view(), m.view()), Error);
    EXPECT_THROW(validate_cwbvh(corrupt([](HostCwbvh& w) { w.tris.pop_back(); }).view(), m.view()), Error);
}

// The quantized plane test is conservative: whenever ray_box hits a child's true box, the
// node's test reports that child, for random boxes (flat ones too, and children on the
// node's faces) and rays with zero, tiny and huge direction components, and rays that start
// on a box face or run inside a face's plane.
TEST(Traverse, CwbvhBoxTestIsConservative) {
    std::mt19937 rng(17);
    std::uniform_real_distribution<float> u(-10.0f, 10.0f), u01(0.0f, 1.0f);
    auto pick_dir = [&]() {
        const float choices[] = {0.0f, -0.0f, 1e-30f, -1e-30f, 1e30f};
        std::uniform_int_distribution<int> c(0, 7);
        const int k = c(rng);
        return k < 5 ? choices[k] : u(rng);
    };
    int64_t true_hits = 0, extra = 0;
    for (int it = 0; it < 20000; ++it) {
        // Eight triangles' worth of child boxes, one leaf slot each (a single-triangle leaf per slot).
        Mesh m;
        const float scale = std::pow(10.0f, static_cast<float>(it % 7) - 3.0f);
        const Vec3 off{u(rng) * 100.0f, u(rng), u(rng) * 1000.0f};
        for (int t = 0; t < 8; ++t) {
            const uint32_t base = static_cast<uint32_t>(m.vertices.size());
            for (int k = 0; k < 3; ++k) {
                Vec3 v{u(rng) * scale + off.x, u(rng) * scale + off.y, u(rng) * scale + off.z};
                if (it % 5 == 0) v.z = off.z;  // flat in z
                m.vertices.push_back(v);
            }
            m.indices.insert(m.indices.end(), {base, base + 1, base + 2});
        }
        BuildConfig cfg;
        cfg.max_leaf_size = 1;
        const HostBvh b = build_bvh_cpu(m.view(), cfg);
        const HostCwbvh w = collapse_cwbvh(b.view());
        ASSERT_EQ(w.nodes.size(), 1u);
        const CwbvhNode& n = w.nodes[0];
        for (int r = 0; r < 8; ++r) {
            // Aim at a vertex of a random triangle, or start on one, or run along a face.
            const PackedTri& t = w.tris[rng() % 8];
            Ray ray{};
            ray.dir = {pick_dir(), pick_dir(), pick_dir()};
            if (ray.dir.x == 0 && ray.dir.y == 0 && ray.dir.z == 0) ray.dir.x = 1;
            const Vec3 target = r % 2 ? t.v0 : t.v1;
            const float back = r % 3 == 0 ? 0.0f : u01(rng) * 5.0f * scale;
            ray.org = {target.x - ray.dir.x * back, target.y - ray.dir.y * back, target.z - ray.dir.z * back};
            if (!is_finite(ray.org)) ray.org = target;
            ray.tmin = 0;
            ray.tmax = INFINITY;
            const RayBoxPre pre = make_ray_box_pre(ray);
            const CwbvhWords words = DirectCwbvhLoader{w.nodes.data()}(0);
            CwbvhLeaves leaves, leaves_sse;
            cwbvh_intersect_children(words, pre, cwbvh_oct_inv(ray), ray.tmin, ray.tmax, leaves);
#if GROVE_HOST_SSE
            cwbvh_intersect_children_sse(words, pre, cwbvh_oct_inv(ray), ray.tmin, ray.tmax, leaves_sse);
#else
            leaves_sse = leaves;
#endif
            for (int s = 0; s < 8; ++s) {
                if (n.meta[s] == 0) continue;
                const PackedTri& c = w.tris[n.tri_base + (n.meta[s] & 0x1F)];
                const Aabb box = merge(merge(merge(empty_box(), c.v0), c.v1), c.v2);
                float tn;
                const bool exact = ray_box(pre, box, ray.tmin, ray.tmax, tn);
                const bool reported = (leaves.mask >> s) & 1, reported_sse = (leaves_sse.mask >> s) & 1;
                if (exact) {
                    ++true_hits;
                    ASSERT_TRUE(reported) << "iteration " << it << " ray " << r << " slot " << s;
                    ASSERT_TRUE(reported_sse) << "SSE: iteration " << it << " ray " << r << " slot " << s;
                    // The entry distance, used to order and cull leaves, is never past the true one.
                    ASSERT_LE(leaves.t[s], tn * box_far_scale + 1e-30f) << "iteration " << it << " slot " << s;
                } else {
                    extra += reported;
                }
            }
        }
    }
    EXPECT_GT(true_hits, 20000);
    RecordProperty("extra_hits", static_cast<int>(extra));
}

// The nearest-first CWBVH traversal (the GPU's ylitie_cwbvh_nearest closest-hit body) against
// brute force on random scenes and against the binary stack traversal on standard scenes; and
// the while-while shape (ylitie_cwbvh_ww's body), bit for bit trace_cwbvh's answers.
TEST(Traverse, CwbvhNearestFirstAgreesWithTheReference) {
    auto check = [](const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref,
                    const std::string& what) {
        const HostCwbvh w = collapse_cwbvh(b.view());
        ASSERT_LE(w.depth, cwbvh_nearest_max_depth) << what;
        const DirectCwbvhLoader ln{w.nodes.data()};
        const DirectTriLoader lt{w.tris.data()};
        std::vector<Hit> got(rays.size()), plain(rays.size()), ww(rays.size()), plain_any(rays.size()),
            ww_any(rays.size());
        cpu::for_each_index(static_cast<int64_t>(rays.size()), [&](int64_t i) {
            got[i] = trace_cwbvh_nearest(ln, lt, rays[i]);
            plain[i] = trace_cwbvh<false>(ln, lt, rays[i]);
            ww[i] = trace_cwbvh_ww<false>(ln, lt, rays[i]);
            plain_any[i] = trace_cwbvh<true>(ln, lt, rays[i]);
            ww_any[i] = trace_cwbvh_ww<true>(ln, lt, rays[i]);
        });
        EXPECT_TRUE(test::same_closest(m, rays, ref, got)) << what;
        EXPECT_TRUE(test::same_closest(m, rays, ref, plain)) << what;
        for (size_t i = 0; i < rays.size(); ++i) {
            ASSERT_EQ(ww[i].prim, plain[i].prim) << what << ", ray " << i;
            ASSERT_EQ(ww[i].t, plain[i].t) << what << ", ray " << i;
            ASSERT_EQ(ww_any[i].prim, plain_any[i].prim) << what << ", ray " << i;
        }
        EXPECT_TRUE(test::same_occlusion(ref, ww_any)) << what;
    };
    for (uint32_t seed : {41u, 42u}) {
        for (const Mesh& m : {generate_soup(3000, seed), generate_terrain(4000, seed), generate_hairball(3000, seed)}) {
            const std::vector<Ray> rays = test::random_rays(m, 8000, seed);
            std::vector<Hit> ref(rays.size());
            trace_brute_force(m.view(), rays.data(), ref.data(), static_cast<int64_t>(rays.size()), false);
            for (int leaf : {1, 4, 15}) {
                BuildConfig cfg;
                cfg.max_leaf_size = leaf;
                check(m, build_bvh_cpu(m.view(), cfg), rays, ref, m.name + " lbvh leaf " + std::to_string(leaf));
                cfg.builder = Builder::sah;
                check(m, build_bvh_cpu(m.view(), cfg), rays, ref, m.name + " sah leaf " + std::to_string(leaf));
            }
        }
    }
    if (!test::scenes_dir()) return;
    for (const char* name : {"conference", "sponza_crytek"}) {
        const Scene s = load_scene(name);
        BuildConfig sah;
        sah.builder = Builder::sah;
        const HostBvh b = build_bvh_cpu(s.mesh.view(), sah);
        const std::vector<Ray> primary = generate_primary_rays(make_camera(s.views[0], 128, 96, s.near_t, s.far_t));
        std::vector<Hit> ph(primary.size());
        trace_cpu(b.view(), primary.data(), ph.data(), static_cast<int64_t>(ph.size()), false);
        check(s.mesh, b, primary, ph, std::string(name) + " primary");
        SecondaryParams p = secondary_params(s, RayType::diffuse, 0);
        p.samples = 4;
        const std::vector<Ray> diffuse = generate_secondary_rays(s.mesh.view(), primary, ph, p);
        std::vector<Hit> dref(diffuse.size());
        trace_cpu(b.view(), diffuse.data(), dref.data(), static_cast<int64_t>(dref.size()), false);
        check(s.mesh, b, diffuse, dref, std::string(name) + " diffuse");
    }
}

// The wide kernels refuse what they cannot trace with a message: no wide tree, and trees deeper
// than their stacks.
TEST(Traverse, CwbvhKernelsRefuseWhatTheyCannotTrace) {
    const Mesh m = generate_soup(500, 3);
    const HostBvh b = build_bvh_cpu(m.view());
    HostCwbvh w = collapse_cwbvh(b.view());
    const std::vector<Ray> rays = test::random_rays(m, 10, 1);
    std::vector<Hit> hits(rays.size());
    const int64_t n = static_cast<int64_t>(rays.size());
    EXPECT_THROW(trace_cpu_cwbvh(CwbvhView{}, rays.data(), hits.data(), n, false), Error);
    CwbvhView v = w.view();
    v.depth = cwbvh_nearest_max_depth + 1;
    EXPECT_THROW(trace_cpu_cwbvh(v, rays.data(), hits.data(), n, false, true), Error);
    EXPECT_NO_THROW(trace_cpu_cwbvh(v, rays.data(), hits.data(), n, false, false));  // octant groups: 65 levels
    EXPECT_NO_THROW(trace_cpu_cwbvh(v, rays.data(), hits.data(), n, true, true));    // any hit: octant groups
    v.depth = traversal_stack_size + 2;
    EXPECT_THROW(trace_cpu_cwbvh(v, rays.data(), hits.data(), n, false, false), Error);
    EXPECT_THROW(collapse_cwbvh(BvhView{}), Error);
}

// Trees deeper than the stack kernels take: both stackless kernels against brute force, the
// bitstack in one word and in two, and stackless_afra's refusal past 130 levels.
TEST(Traverse, StacklessKernelsTraceDeepTrees) {
    auto check = [](const Mesh& m, const HostBvh& b, int levels, int nrays, const std::string& shape) {
        ASSERT_EQ(b.depth, levels);
        ASSERT_NO_THROW(validate_bvh(b.view(), m.view()));
        const std::vector<Ray> rays = test::random_rays(m, nrays, levels);
        std::vector<Hit> ref(rays.size()), got(rays.size()), any(rays.size());
        const int64_t nr = static_cast<int64_t>(rays.size());
        trace_brute_force(m.view(), rays.data(), ref.data(), nr, false);
        for (CpuKernel k :
             {CpuKernel::stackless, CpuKernel::stackless_afra, CpuKernel::stackless_binder,
              CpuKernel::stackless_binder_packet, CpuKernel::stackless_binder_aila, CpuKernel::stackless_hachisuka}) {
            if ((k == CpuKernel::stackless_binder || k == CpuKernel::stackless_binder_packet) &&
                afra_edges_needed(levels) > binder_max_edges)
                continue;
            if (k == CpuKernel::stackless_binder_aila && binder_aila_edges_needed(levels) > binder_max_edges) continue;
            SCOPED_TRACE(std::string(to_string(k)) + ", " + shape + " of depth " + std::to_string(levels));
            trace_cpu(b.view(), rays.data(), got.data(), nr, false, k);
            EXPECT_TRUE(test::same_closest(m, rays, ref, got));
            trace_cpu(b.view(), rays.data(), any.data(), nr, true, k);
            EXPECT_TRUE(test::same_occlusion(ref, any));
        }
        // The 4-wide stack kernel (the GPU's aila_bvh4 body) takes a deeper binary tree than the
        // binary stack, up to 65 levels of its own, and refuses past them.
        SCOPED_TRACE("stack_bvh4, " + shape + " of depth " + std::to_string(levels));
        const HostBvh4 w = collapse_bvh4(b.view());
        // These shapes take at least two binary levels a step, so up to 130 levels fit its stack
        // (the GPU's deep-tree test relies on it); the refusal past that is checked below.
        EXPECT_LE(w.depth, (levels + 1) / 2 + 1);
        ASSERT_LE(w.depth, bvh4_max_depth);
        trace_cpu_bvh4(w.view(), b.tris.data(), rays.data(), got.data(), nr, false);
        EXPECT_TRUE(test::same_closest(m, rays, ref, got));
        trace_cpu_bvh4(w.view(), b.tris.data(), rays.data(), any.data(), nr, true);
        EXPECT_TRUE(test::same_occlusion(ref, any));
    };
    for (int n : {40, 64, 65, 66, 67, 100, 130}) {
        const Mesh m = generate_soup(n, 7 + n);
        check(m, test::caterpillar_bvh(m), n, 800, "caterpillar");
    }
    // Combs: both children inner at every level, so flags fill both words of the bitstack.
    for (int levels : {40, 64, 65, 66, 67, 129, 130}) {
        const Mesh m = generate_soup(2 * (levels - 1), 70 + levels);
        check(m, test::comb_bvh(m), levels, 1500, "comb");
    }
    EXPECT_EQ(afra_edges_needed(66), BitStack64::capacity);
    EXPECT_EQ(afra_edges_needed(130), BitStack128::capacity);
    const Mesh m = generate_soup(131, 3);
    const HostBvh b = test::caterpillar_bvh(m);
    const std::vector<Ray> rays = test::random_rays(m, 10, 1);
    std::vector<Hit> hits(rays.size());
    EXPECT_THROW(trace_cpu(b.view(), rays.data(), hits.data(), 10, false, CpuKernel::stackless_afra), Error);
    EXPECT_THROW(trace_cpu(b.view(), rays.data(), hits.data(), 10, false, CpuKernel::stack), Error);
    EXPECT_NO_THROW(trace_cpu(b.view(), rays.data(), hits.data(), 10, false, CpuKernel::stack_bvh4));  // 44 levels of 4
    {  // past 65 levels of its own the 4-wide stack kernel refuses too
        const Mesh m210 = generate_soup(210, 6);
        const HostBvh4 w = collapse_bvh4(test::caterpillar_bvh(m210).view());
        EXPECT_GT(w.depth, bvh4_max_depth);
        EXPECT_THROW(trace_cpu_bvh4(w.view(), nullptr, rays.data(), hits.data(), 10, false), Error);
    }
    {  // 64-bit path keys: 65 levels at most
        const Mesh m66 = generate_soup(66, 4);
        const HostBvh b66 = test::caterpillar_bvh(m66);
        try {  // the table's own limit, whichever binder kernel asked for it
            build_backtrack_keys(b66.view());
            ADD_FAILURE() << "a 66-level tree got a key table";
        } catch (const Error& e) {
            const std::string msg = e.what();
            EXPECT_NE(msg.find("backtrack key table's limit of 65 levels"), std::string::npos) << msg;
            EXPECT_NE(msg.find("stackless_binder_aila* take at most 64"), std::string::npos) << msg;
        }
        EXPECT_THROW(trace_cpu(b66.view(), rays.data(), hits.data(), 10, false, CpuKernel::stackless_binder), Error);
        // stackless_binder_aila's keys take the edge into a leaf too: 64 levels at most
        const Mesh m65 = generate_soup(65, 5);
        const HostBvh b65 = test::caterpillar_bvh(m65);
        EXPECT_EQ(binder_aila_edges_needed(64), binder_max_edges);
        EXPECT_EQ(b65.depth, 65);
        EXPECT_NO_THROW(build_backtrack_keys(b65.view()));  // the table holds 65 levels
        EXPECT_THROW(trace_cpu(b65.view(), rays.data(), hits.data(), 10, false, CpuKernel::stackless_binder_aila),
                     Error);
    }
    EXPECT_NO_THROW(trace_cpu(b.view(), rays.data(), hits.data(), 10, false, CpuKernel::stackless));
    // A hand-made view that leaves the depth unset would size the stacks for nothing.
    BvhView unset = b.view();
    unset.depth = 0;
    for (CpuKernel k : {CpuKernel::stack, CpuKernel::stackless, CpuKernel::stackless_afra, CpuKernel::stackless_binder,
                        CpuKernel::stackless_binder_aila})
        EXPECT_THROW(trace_cpu(unset, rays.data(), hits.data(), 10, false, k), Error);
}

// Binder & Keller's table: every inner node under its path key (the root 1, child slot s of key
// k at 2k + s), holding its children, so that every reference but the root's is found by its own
// key (leaves too); at most half the slots used; the root's key and keys below a leaf not found.
TEST(Traverse, BacktrackKeysFindEveryNode) {
    BuildConfig sah;
    sah.builder = Builder::sah;
    BuildConfig fused;  // its node array has an unused slot, which the table skips
    fused.variant = LbvhVariant::fused_apetrei;
    fused.max_leaf_size = 1;
    const Mesh soup = generate_soup(5000, 21), cat = generate_soup(65, 22), comb = generate_soup(128, 23);
    for (const HostBvh& b : {build_bvh_cpu(soup.view()), build_bvh_cpu(soup.view(), sah),
                             build_bvh_cpu(soup.view(), fused), test::comb_bvh(comb), test::caterpillar_bvh(cat)}) {
        const HostBacktrackKeys h = build_backtrack_keys(b.view());
        const BacktrackKeys t = h.view();
        ASSERT_GE(h.slots.size(), 2 * b.nodes.size());
        ASSERT_EQ(h.slots.size() & (h.slots.size() - 1), 0u);
        EXPECT_EQ(binder_find(t, 1), done_ref);  // the root is nobody's child
        std::vector<std::pair<int32_t, uint64_t>> stack{{0, 1}};
        size_t found = 0;
        while (!stack.empty()) {
            const auto [node, key] = stack.back();
            stack.pop_back();
            if (key > 1) ASSERT_EQ(binder_find(t, key), node) << "key " << key;
            ++found;
            for (int s = 0; s < 2; ++s) {
                const int32_t c = b.nodes[node].child[s];
                if (!is_leaf_ref(c)) {
                    stack.push_back({c, 2 * key + s});
                } else if (!(key >> 62)) {  // the leaf's key and those below it fit in 64 bits
                    ASSERT_EQ(binder_find(t, 2 * key + s), c) << "leaf key " << 2 * key + s;
                    EXPECT_EQ(binder_find(t, 4 * key + 2 * s), done_ref);  // below a leaf: nothing
                    EXPECT_EQ(binder_find(t, 4 * key + 2 * s + 1), done_ref);
                }
            }
        }
        size_t used = 0;
        for (const BkSlot& slot : h.slots) used += slot.key != 0;
        EXPECT_EQ(used, found);  // the reachable nodes, nothing else
        EXPECT_GE(found + 1, b.nodes.size());
    }
    EXPECT_TRUE(build_backtrack_keys(BvhView{}).slots.empty());
    // A broken parent link (a node claiming a parent whose children it is not among) is refused.
    HostBvh broken = build_bvh_cpu(soup.view());
    ASSERT_GT(broken.nodes.size(), 10u);
    const int32_t victim = broken.nodes[0].child[0] >= 0 ? broken.nodes[0].child[0] : broken.nodes[0].child[1];
    ASSERT_GT(victim, 0);
    const int32_t last = static_cast<int32_t>(broken.nodes.size()) - 1;
    const int32_t elsewhere = last == victim ? 1 : last;
    broken.nodes[victim].parent = encode_parent(elsewhere, 0, false);
    EXPECT_THROW(build_backtrack_keys(broken.view()), Error);
}

// Every flag cache size gives the reference's hits: with no cache every backtrack goes
// through the table.
template <int Cached>
void check_binder_cache(const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref) {
    SCOPED_TRACE("binder cache " + std::to_string(Cached) + " on " + m.name + ", depth " + std::to_string(b.depth));
    const HostBacktrackKeys keys = build_backtrack_keys(b.view());
    const DirectNodeLoader ln{b.nodes.data()};
    const DirectTriLoader lt{b.tris.data()};
    std::vector<Hit> got(rays.size()), any(rays.size());
    for (size_t i = 0; i < rays.size(); ++i) {
        got[i] = trace_stackless_binder_ww<false, Cached>(keys.view(), ln, lt, rays[i]);
        any[i] = trace_stackless_binder_ww<true, Cached>(keys.view(), ln, lt, rays[i]);
    }
    EXPECT_TRUE(test::same_closest(m, rays, ref, got));
    EXPECT_TRUE(test::same_occlusion(ref, any));
    // The Aila-step form (leaves as path nodes; a table-found child through its parent's key).
    if (binder_aila_edges_needed(b.depth) > binder_max_edges) return;
    for (size_t i = 0; i < rays.size(); ++i) {
        got[i] = trace_stackless_binder_aila<false, Cached>(keys.view(), ln, lt, rays[i]);
        any[i] = trace_stackless_binder_aila<true, Cached>(keys.view(), ln, lt, rays[i]);
    }
    EXPECT_TRUE(test::same_closest(m, rays, ref, got)) << "stackless_binder_aila";
    EXPECT_TRUE(test::same_occlusion(ref, any)) << "stackless_binder_aila";
}

// The bitstack's two words behave as one 128-bit integer.
TEST(Traverse, BitStack128ShiftsAcrossWords) {
    BitStack128 s;
    s.push(true);
    for (int i = 0; i < 100; ++i) s.push(false);
    EXPECT_FALSE(s.empty());
    EXPECT_EQ(s.drop_done(), 100);
    s.take_pending();
    EXPECT_TRUE(s.empty());
    BitStack128 t;
    t.push(true);
    t.push(true);
    for (int i = 0; i < 63; ++i) t.push(false);
    EXPECT_EQ(t.drop_done(), 63);
    t.take_pending();
    EXPECT_EQ(t.drop_done(), 1);
    t.take_pending();
    EXPECT_TRUE(t.empty());
}

// The flag cache only saves climbs: every size gives the reference's hits, in the step loop and
// in the while-while shape alike.
template <int Cached>
void check_afra_cache(const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref) {
    SCOPED_TRACE("cache " + std::to_string(Cached) + " on " + m.name + ", depth " + std::to_string(b.depth));
    const DirectNodeLoader ln{b.nodes.data()};
    const DirectTriLoader lt{b.tris.data()};
    std::vector<Hit> got(rays.size()), any(rays.size());
    std::vector<Hit> ww(rays.size()), ww_any(rays.size());
    for (size_t i = 0; i < rays.size(); ++i) {
        got[i] = trace_stackless_afra<false, BitStack128, Cached>(ln, lt, rays[i]);
        any[i] = trace_stackless_afra<true, BitStack128, Cached>(ln, lt, rays[i]);
        ww[i] = trace_stackless_afra_ww<false, BitStack128, Cached>(ln, lt, rays[i]);
        ww_any[i] = trace_stackless_afra_ww<true, BitStack128, Cached>(ln, lt, rays[i]);
    }
    EXPECT_TRUE(test::same_closest(m, rays, ref, got));
    EXPECT_TRUE(test::same_occlusion(ref, any));
    // The while-while shape (the GPU's stackless_afra_ww) does the same work in the same order:
    // bit for bit the step loop's answers.
    for (size_t i = 0; i < rays.size(); ++i) {
        ASSERT_EQ(ww[i].prim, got[i].prim) << "ray " << i;
        ASSERT_EQ(ww[i].t, got[i].t) << "ray " << i;
        ASSERT_EQ(ww_any[i].prim >= 0, any[i].prim >= 0) << "ray " << i;
    }
}

// The flag-cache tests' trees: LBVH and SAH trees of a soup, a SAH hairball, and a caterpillar
// and a comb over `deep` triangles; f(mesh, tree, rays, brute-force hits) for each.
template <class F>
void for_cache_trees(int deep, F f) {
    BuildConfig sah;
    sah.builder = Builder::sah;
    const Mesh soup = generate_soup(3000, 11), hair = generate_from_spec("hairball:3000:12"),
               cat = generate_soup(deep, 13);
    const std::vector<std::pair<const Mesh*, HostBvh>> cases = {{&soup, build_bvh_cpu(soup.view())},
                                                                {&soup, build_bvh_cpu(soup.view(), sah)},
                                                                {&hair, build_bvh_cpu(hair.view(), sah)},
                                                                {&cat, test::caterpillar_bvh(cat)},
                                                                {&cat, test::comb_bvh(cat)}};
    for (const auto& [m, b] : cases) {
        const std::vector<Ray> rays = test::random_rays(*m, 3000, 5);
        std::vector<Hit> ref(rays.size());
        trace_brute_force(m->view(), rays.data(), ref.data(), static_cast<int64_t>(rays.size()), false);
        f(*m, b, rays, ref);
    }
}

TEST(Traverse, StacklessAfraCacheSizesAgree) {
    for_cache_trees(90, [](const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref) {
        check_afra_cache<0>(m, b, rays, ref);
        check_afra_cache<1>(m, b, rays, ref);
        check_afra_cache<2>(m, b, rays, ref);
        check_afra_cache<3>(m, b, rays, ref);
        check_afra_cache<4>(m, b, rays, ref);  // the while-while GPU kernels' size
    });
}

TEST(Traverse, StacklessBinderCacheSizesAgree) {
    for_cache_trees(60, [](const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref) {
        check_binder_cache<0>(m, b, rays, ref);
        check_binder_cache<1>(m, b, rays, ref);
        check_binder_cache<3>(m, b, rays, ref);  // stackless_binder_aila's size
        check_binder_cache<4>(m, b, rays, ref);
    });
}

// stackless_binder_sp_df's control flow replayed on the host with the core's lane parts: warps
// of 32 emulated lanes sharing one ray counter, taking turns round by round. Each round is the
// kernel's: a refill of the empty lanes when fewer than 20 hold a ray, the inner loop while any
// lane still searches for its first leaves (the vote), then every lane's postponed leaves.
template <bool AnyHit>
std::vector<Hit> replay_binder_sp_df(const HostBvh& b, const HostBacktrackKeys& keys, const std::vector<Ray>& rays,
                                     int warps, int threshold) {
    struct Lane {
        int ray = -1;
        RayBoxPre bpre{};
        RayTriPre tpre{};
        Hit hit{};
        BinderSpecLane<4> s;
    };
    struct Warp {
        Lane lane[32];
        bool exhausted = false, done = false;
    };
    const DirectNodeLoader ln{b.nodes.data()};
    const DirectTriLoader lt{b.tris.data()};
    const int n = static_cast<int>(rays.size());
    std::vector<Hit> out(rays.size(), Hit{0.0f, -2, 0.0f, 0.0f});  // prim -2: never stored
    std::vector<int> stored(rays.size(), 0);
    std::vector<Warp> ws(static_cast<size_t>(warps));
    int counter = 0;
    for (bool running = true; running;) {
        running = false;
        for (Warp& w : ws) {
            if (w.done) continue;
            int busy = 0;
            for (const Lane& l : w.lane) busy += l.ray >= 0;
            if (!w.exhausted && busy < threshold) {  // warp::refill_below
                const int count = 32 - busy, base = counter;
                counter += count;
                w.exhausted = base + count >= n;
                int rank = 0;
                for (Lane& l : w.lane) {
                    if (l.ray >= 0) continue;
                    const int i = base + rank++;
                    if (i >= n) continue;
                    l.ray = i;
                    l.bpre = make_ray_box_pre(rays[i]);
                    l.tpre = make_ray_tri_pre(rays[i]);
                    l.hit = miss_hit(rays[i]);
                    l.s = BinderSpecLane<4>{};
                }
            }
            bool any_ray = false;
            for (const Lane& l : w.lane) any_ray = any_ray || l.ray >= 0;
            if (!any_ray) {
                w.done = true;
                continue;
            }
            running = true;
            for (;;) {
                for (Lane& l : w.lane)
                    if (l.ray >= 0) binder_sp_step<AnyHit>(l.s, keys.view(), ln, l.bpre, rays[l.ray].tmin, l.hit.t);
                bool searching = false;
                for (const Lane& l : w.lane) searching = searching || (l.ray >= 0 && binder_sp_searching(l.s));
                if (!searching) break;
            }
            for (Lane& l : w.lane) {
                if (l.ray < 0 || binder_sp_leaves<AnyHit>(l.s, lt, rays[l.ray], l.tpre, l.hit)) continue;
                out[l.ray] = l.hit;
                ++stored[l.ray];
                l.ray = -1;
            }
        }
    }
    for (int i = 0; i < n; ++i) EXPECT_EQ(stored[i], 1) << "ray " << i << " stored " << stored[i] << " times";
    return out;
}

// The GPU's speculative kernel, replayed: the reference's hits with one warp or several, and
// with thresholds that refill at every round (32) or only when a warp is empty (1).
TEST(Traverse, StacklessBinderSpeculativeRoundsAgree) {
    for_cache_trees(60, [](const Mesh& m, const HostBvh& b, const std::vector<Ray>& rays, const std::vector<Hit>& ref) {
        const HostBacktrackKeys keys = build_backtrack_keys(b.view());
        for (auto [warps, threshold] : {std::pair{1, 20}, std::pair{3, 20}, std::pair{2, 32}, std::pair{2, 1}}) {
            SCOPED_TRACE(m.name + ", depth " + std::to_string(b.depth) + ", " + std::to_string(warps) +
                         " warps, threshold " + std::to_string(threshold));
            EXPECT_TRUE(test::same_closest(m, rays, ref, replay_binder_sp_df<false>(b, keys, rays, warps, threshold)));
            EXPECT_TRUE(test::same_occlusion(ref, replay_binder_sp_df<true>(b, keys, rays, warps, threshold)));
        }
    });
}
