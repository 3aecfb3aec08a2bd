#include <gtest/gtest.h>

#include <cstring>
#include <random>

#include "grove/grove.hpp"
#include "tests/test_util.hpp"

using namespace grove;

namespace {

Mesh tiny_mesh(int tris, bool same_centroid = false) {
    Mesh m;
    for (int i = 0; i < tris; ++i) {
        const float x = same_centroid ? 0.0f : static_cast<float>(i);
        const uint32_t b = static_cast<uint32_t>(m.vertices.size());
        m.vertices.push_back({x, 0, 0});
        m.vertices.push_back({x + 1, 0, same_centroid ? static_cast<float>(i) * 0.0f : 0.0f});
        m.vertices.push_back({x, 1, 0});
        m.indices.insert(m.indices.end(), {b, b + 1, b + 2});
    }
    return m;
}

void build_and_validate(const Mesh& m, BuildConfig cfg) {
    BuildStats st;
    const HostBvh b = build_bvh_cpu(m.view(), cfg, &st);
    SCOPED_TRACE(std::string(to_string(cfg.builder)) + "/" + to_string(cfg.variant) + "/" +
                 std::to_string(cfg.morton_bits) + "/leaf" + std::to_string(cfg.max_leaf_size) + "/r" +
                 std::to_string(cfg.ploc_radius) + " n=" +
                 std::to_string(m.triangle_count()));
    const bool spatial = cfg.builder == Builder::sbvh;
    ASSERT_NO_THROW(validate_bvh(b.view(), m.view(), spatial));
    EXPECT_GE(st.bvh.depth, 2);
    EXPECT_GT(st.bvh.sah_cost, 0.0);
    int64_t prims = 0;
    for (size_t k = 0; k < st.bvh.leaf_size_histogram.size(); ++k) prims += k * st.bvh.leaf_size_histogram[k];
    if (spatial) {  // references: at least one per triangle, at most (1 + budget) per triangle
        EXPECT_GE(prims, m.triangle_count());
        EXPECT_LE(prims, static_cast<int64_t>((1.0 + cfg.sbvh_budget) * m.triangle_count()));
        const HostCwbvh w = collapse_cwbvh(b.view());
        ASSERT_NO_THROW(validate_cwbvh(w.view(), m.view(), true));
    } else {
        EXPECT_EQ(prims, m.triangle_count());
    }
    for (size_t k = cfg.max_leaf_size + 1; k < st.bvh.leaf_size_histogram.size(); ++k)
        EXPECT_EQ(st.bvh.leaf_size_histogram[k], 0) << "leaf larger than max_leaf_size";
}

std::vector<BuildConfig> all_configs() {
    std::vector<BuildConfig> out;
    for (int leaf : {1, 4, 15})
        for (int bits : {30, 63})
            for (auto v : {LbvhVariant::baseline, LbvhVariant::fused_apetrei}) {
                BuildConfig c;
                c.max_leaf_size = leaf;
                c.morton_bits = bits;
                c.variant = v;
                out.push_back(c);
            }
    for (int leaf : {1, 4, 8}) {
        BuildConfig c;
        c.builder = Builder::sah;
        c.max_leaf_size = leaf;
        out.push_back(c);
        c.builder = Builder::sbvh;
        out.push_back(c);
    }
    for (Builder b : {Builder::ploc, Builder::hploc})
        for (int leaf : {1, 4, 15})
            for (int radius : {1, 16}) {
                BuildConfig c;
                c.builder = b;
                c.max_leaf_size = leaf;
                c.ploc_radius = radius;
                c.morton_bits = leaf == 15 ? 63 : 30;
                out.push_back(c);
            }
    BuildConfig tight;  // spatial splits everywhere the budget allows, and a small budget
    tight.builder = Builder::sbvh;
    tight.sbvh_alpha = 0.0f;
    tight.sbvh_budget = 0.05f;
    out.push_back(tight);
    return out;
}

}  // namespace

TEST(Build, TinyMeshes) {
    for (int n : {1, 2, 3, 4, 5, 17})
        for (const auto& cfg : all_configs()) build_and_validate(tiny_mesh(n), cfg);
}

TEST(Build, IdenticalCentroids) {
    for (int n : {2, 3, 16, 100})
        for (const auto& cfg : all_configs()) build_and_validate(tiny_mesh(n, true), cfg);
}

TEST(Build, RandomScenes) {
    for (uint32_t seed : {1u, 2u, 3u}) {
        for (const Mesh& m : {generate_soup(20000, seed), generate_terrain(20000, seed), generate_hairball(20000, seed)})
            for (const auto& cfg : all_configs()) build_and_validate(m, cfg);
    }
}

TEST(Build, DegenerateTrianglesAreLegal) {
    Mesh m = generate_soup(1000, 9);
    for (int t = 0; t < 1000; t += 3) m.indices[3 * t + 1] = m.indices[3 * t];  // zero-area
    for (const auto& cfg : all_configs()) build_and_validate(m, cfg);
}

TEST(Build, LbvhVariantsAgreeOnTopology) {
    // Baseline Karras and fused Apetrei build the same radix tree, only numbered differently.
    const Mesh m = generate_hairball(5000, 4);
    BuildConfig a, b;
    b.variant = LbvhVariant::fused_apetrei;
    BuildStats sa, sb;
    const HostBvh ta = build_bvh_cpu(m.view(), a, &sa), tb = build_bvh_cpu(m.view(), b, &sb);
    EXPECT_EQ(sa.bvh.depth, sb.bvh.depth);
    EXPECT_EQ(sa.bvh.inner_nodes, sb.bvh.inner_nodes);
    EXPECT_DOUBLE_EQ(sa.bvh.sah_cost, sb.bvh.sah_cost);
    for (size_t i = 0; i < ta.tris.size(); ++i) ASSERT_EQ(ta.tris[i].prim, tb.tris[i].prim);
}

TEST(Build, SahIsBetterThanLbvh) {
    const Mesh m = generate_terrain(50000, 5);
    BuildConfig l, s;
    s.builder = Builder::sah;
    BuildStats sl, ss;
    build_bvh_cpu(m.view(), l, &sl);
    build_bvh_cpu(m.view(), s, &ss);
    EXPECT_LT(ss.bvh.sah_cost, sl.bvh.sah_cost);
}

// PLOC's and H-PLOC's clusters are nearer to the binned SAH's quality than to the LBVH's
// (Meister & Bittner 2018; Benthin et al. 2024); the same build twice gives the same tree,
// whatever the task schedule (H-PLOC numbers its nodes in merge order, the layout does not).
TEST(Build, PlocIsBetterThanLbvhAndDeterministic) {
    for (const Mesh& m : {generate_terrain(50000, 5), generate_hairball(30000, 6)})
        for (Builder builder : {Builder::ploc, Builder::hploc}) {
        SCOPED_TRACE(to_string(builder));
        BuildConfig l, p;
        p.builder = builder;
        BuildStats sl, sp, sp2;
        build_bvh_cpu(m.view(), l, &sl);
        const HostBvh a = build_bvh_cpu(m.view(), p, &sp), b = build_bvh_cpu(m.view(), p, &sp2);
        EXPECT_LT(sp.bvh.sah_cost, 0.9 * sl.bvh.sah_cost);
        ASSERT_EQ(a.nodes.size(), b.nodes.size());
        EXPECT_EQ(std::memcmp(a.nodes.data(), b.nodes.data(), sizeof(BvhNode) * a.nodes.size()), 0);
        ASSERT_EQ(a.tris.size(), b.tris.size());
        EXPECT_EQ(std::memcmp(a.tris.data(), b.tris.data(), sizeof(PackedTri) * a.tris.size()), 0);
        const std::vector<std::string> stages = {"morton", "sort", "clustering", "layout"};
        ASSERT_EQ(sp.stages_ms.size(), stages.size());
        for (size_t k = 0; k < stages.size(); ++k) EXPECT_EQ(sp.stages_ms[k].first, stages[k]);
        }
}

// Nearest neighbours that chain along a line (gaps shrinking left to right) make one mutual pair
// per round; the index-pairing fallback keeps the rounds logarithmic, so this builds at once
// instead of in n rounds.
TEST(Build, PlocChainedNeighbours) {
    Mesh m;
    const int n = 20000;
    float x = 0.0f;
    for (int i = 0; i < n; ++i) {
        x += static_cast<float>(n - i) * 0.01f;
        const uint32_t b = static_cast<uint32_t>(m.vertices.size());
        m.vertices.push_back({x, 0, 0});
        m.vertices.push_back({x + 0.001f, 0, 0});
        m.vertices.push_back({x, 0.001f, 0});
        m.indices.insert(m.indices.end(), {b, b + 1, b + 2});
    }
    for (int radius : {1, 16}) {
        BuildConfig p;
        p.builder = Builder::ploc;
        p.ploc_radius = radius;
        build_and_validate(m, p);
    }
}

// Spatial splits lower the SAH cost of small triangles among a few that span the scene (as
// walls among furniture), where object splits overlap; the same build twice gives the same
// tree (the budget does not follow the task schedule).
TEST(Build, SbvhSplitsLargeTriangles) {
    Mesh m = generate_soup(4000, 7);
    const Aabb mb = mesh_bounds(m.view());
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    auto point = [&] {
        return Vec3{mb.lo.x + u(rng) * (mb.hi.x - mb.lo.x), mb.lo.y + u(rng) * (mb.hi.y - mb.lo.y),
                    mb.lo.z + u(rng) * (mb.hi.z - mb.lo.z)};
    };
    for (int i = 0; i < 40; ++i) {
        const uint32_t k = static_cast<uint32_t>(m.vertices.size());
        m.vertices.insert(m.vertices.end(), {point(), point(), point()});
        m.indices.insert(m.indices.end(), {k, k + 1, k + 2});
    }
    BuildConfig s, sb;
    s.builder = Builder::sah;
    sb.builder = Builder::sbvh;
    BuildStats ss, st, st2;
    build_bvh_cpu(m.view(), s, &ss);
    const HostBvh b1 = build_bvh_cpu(m.view(), sb, &st), b2 = build_bvh_cpu(m.view(), sb, &st2);
    EXPECT_LT(st.bvh.sah_cost, 0.85 * ss.bvh.sah_cost);  // 0.71 when written
    EXPECT_GT(b1.tris.size(), static_cast<size_t>(m.triangle_count()));
    ASSERT_EQ(b1.tris.size(), b2.tris.size());
    ASSERT_EQ(b1.nodes.size(), b2.nodes.size());
    EXPECT_EQ(0, std::memcmp(b1.nodes.data(), b2.nodes.data(), b1.nodes.size() * sizeof(BvhNode)));
    ASSERT_NO_THROW(validate_bvh(b1.view(), m.view(), true));
    // The exact-once validator refuses it, and a lost triangle is refused.
    EXPECT_THROW(validate_bvh(b1.view(), m.view()), Error);
    std::vector<int> refs(m.triangle_count(), 0);
    for (const PackedTri& t : b1.tris) ++refs[t.prim];
    HostBvh cut = b1;
    for (BvhNode& n : cut.nodes)
        for (int k = 0; k < 2; ++k)
            if (is_leaf_ref(n.child[k]) && leaf_count(n.child[k]) >= 2) {
                const int32_t first = leaf_first(n.child[k]), last = first + leaf_count(n.child[k]) - 1;
                if (refs[cut.tris[last].prim] != 1 || cut.tris[first].prim == cut.tris[last].prim) continue;
                cut.tris[last] = cut.tris[first];  // the last slot's triangle is in no leaf now
                try {
                    validate_bvh(cut.view(), m.view(), true);
                    FAIL() << "a lost triangle was accepted";
                } catch (const Error& e) {
                    EXPECT_NE(std::string(e.what()).find("in no leaf"), std::string::npos) << e.what();
                }
                return;
            }
    FAIL() << "no leaf of two with a once-referenced triangle";
}

// The box tests (the GPU's one-FMA slab form most) rely on the leaf boxes' traversal slack:
// validate_bvh refuses a tree whose leaf box is the triangle's exact box.
TEST(Build, ValidatorRefusesExactLeafBoxes) {
    const Mesh m = tiny_mesh(8);
    BuildConfig one;
    one.max_leaf_size = 1;
    HostBvh b = build_bvh_cpu(m.view(), one);
    ASSERT_NO_THROW(validate_bvh(b.view(), m.view()));
    for (BvhNode& n : b.nodes)
        for (int k = 0; k < 2; ++k)
            if (is_leaf_ref(n.child[k]) && leaf_count(n.child[k]) == 1) {
                const PackedTri& t = b.tris[leaf_first(n.child[k])];
                set_child_box(n, k, merge(merge(Aabb{t.v0, t.v0}, t.v1), t.v2));
                try {
                    validate_bvh(b.view(), m.view());
                    FAIL() << "exact leaf box accepted";
                } catch (const Error& e) {
                    EXPECT_NE(std::string(e.what()).find("not widened"), std::string::npos) << e.what();
                }
                return;
            }
    FAIL() << "no one-triangle leaf";
}

TEST(Build, BadInput) {
    Mesh empty;
    EXPECT_THROW(build_bvh_cpu(empty.view()), Error);
    Mesh nan = tiny_mesh(3);
    nan.vertices[4].y = NAN;
    EXPECT_THROW(build_bvh_cpu(nan.view()), Error);
    Mesh inf = tiny_mesh(3);
    inf.vertices[0].x = INFINITY;
    EXPECT_THROW(build_bvh_cpu(inf.view()), Error);
    Mesh range = tiny_mesh(3);
    range.indices[5] = 1000;
    try {
        build_bvh_cpu(range.view());
        FAIL() << "no error";
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("out of range"), std::string::npos) << e.what();
    }
    BuildConfig bad;
    bad.max_leaf_size = 16;
    EXPECT_THROW(build_bvh_cpu(tiny_mesh(3).view(), bad), Error);
    bad.max_leaf_size = 4;
    bad.morton_bits = 32;
    EXPECT_THROW(build_bvh_cpu(tiny_mesh(3).view(), bad), Error);
    bad.morton_bits = 30;
    bad.builder = Builder::ploc;
    for (int r : {0, 257}) {
        bad.ploc_radius = r;
        EXPECT_THROW(build_bvh_cpu(tiny_mesh(3).view(), bad), Error);
    }
}

TEST(Build, StandardScenes) {
    const auto dir = test::scenes_dir();
    if (!dir) GTEST_SKIP() << "no standard scene folder";
    for (const char* name : {"bunny", "sponza_dabrovic", "sibenik", "conference"}) {
        const Scene s = load_scene(name);
        BuildConfig lb, fu, sah, ploc, hploc;
        fu.variant = LbvhVariant::fused_apetrei;
        sah.builder = Builder::sah;
        ploc.builder = Builder::ploc;
        hploc.builder = Builder::hploc;
        for (const auto& cfg : {lb, fu, sah, ploc, hploc}) build_and_validate(s.mesh, cfg);
    }
}
