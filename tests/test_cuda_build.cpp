// The GPU LBVH and PLOC equal the CPU's node for node, with bit-identical boxes.
#include <gtest/gtest.h>

#include <cstring>

#include "grove/cuda.hpp"
#include "grove/grove.hpp"
#include "src/core/lbvh.hpp"
#include "tests/test_util.hpp"

using namespace grove;

namespace {

#define REQUIRE_GPU() \
    if (!cuda::device_present()) GTEST_SKIP() << "no CUDA device"

bool same_node(const BvhNode& a, const BvhNode& b) { return std::memcmp(&a, &b, sizeof(BvhNode)) == 0; }

// Compares the trees from the root: same references, same boxes bit for bit, same parents.
::testing::AssertionResult same_tree(const HostBvh& cpu, const HostBvh& gpu) {
    if (cpu.tris.size() != gpu.tris.size()) return ::testing::AssertionFailure() << "triangle counts differ";
    for (size_t i = 0; i < cpu.tris.size(); ++i)
        if (std::memcmp(&cpu.tris[i], &gpu.tris[i], sizeof(PackedTri)) != 0)
            return ::testing::AssertionFailure() << "triangle slot " << i << " differs";
    std::vector<int32_t> stack{0};
    int64_t visited = 0;
    while (!stack.empty()) {
        const int32_t i = stack.back();
        stack.pop_back();
        if (i >= static_cast<int32_t>(gpu.nodes.size()) || i >= static_cast<int32_t>(cpu.nodes.size()))
            return ::testing::AssertionFailure() << "node " << i << " out of range";
        if (!same_node(cpu.nodes[i], gpu.nodes[i]))
            return ::testing::AssertionFailure() << "node " << i << " differs";
        ++visited;
        for (int k = 0; k < 2; ++k)
            if (!is_leaf_ref(cpu.nodes[i].child[k])) stack.push_back(cpu.nodes[i].child[k]);
    }
    return ::testing::AssertionSuccess() << visited << " nodes";
}

// The GPU's tree of cfg against the CPU's.
void check_config(const Mesh& m, const cuda::DeviceMesh& dm, cuda::BuildWorkspace& ws, const BuildConfig& cfg) {
    BuildStats cs;
    const HostBvh cpu = build_bvh_cpu(m.view(), cfg, &cs);
    cuda::DeviceBvh d;
    const BuildStats gs = cuda::build_lbvh(dm.view(), cfg, ws, d);
    const HostBvh gpu = d.download();
    ASSERT_NO_THROW(validate_bvh(gpu.view(), m.view()));
    EXPECT_TRUE(same_tree(cpu, gpu));
    const bool fused = cfg.builder == Builder::lbvh && cfg.variant == LbvhVariant::fused_apetrei;
    if (!fused) {  // Apetrei's layout keeps unused slots
        EXPECT_EQ(cpu.nodes.size(), gpu.nodes.size());
    }
    EXPECT_EQ(cs.bvh.depth, gs.bvh.depth);
    EXPECT_EQ(cs.bvh.leaves, gs.bvh.leaves);
    EXPECT_EQ(cs.bvh.inner_nodes, gs.bvh.inner_nodes);
    EXPECT_NEAR(cs.bvh.sah_cost, gs.bvh.sah_cost, 1e-6 * cs.bvh.sah_cost);
    ASSERT_EQ(gs.stages_ms.size(), fused && m.triangle_count() > cfg.max_leaf_size ? 3u : 4u);
    if (cfg.builder != Builder::lbvh) {
        EXPECT_EQ(gs.stages_ms[2].first, "clustering");
    }
}

void check_mesh(const Mesh& m, const std::string& what) {
    cuda::DeviceMesh dm(m.view());
    cuda::BuildWorkspace ws;
    for (auto variant : {LbvhVariant::baseline, LbvhVariant::shared_memory, LbvhVariant::fused_apetrei})
        for (int bits : {30, 63})
            for (int leaf : {1, 4}) {
                BuildConfig cfg;
                cfg.variant = variant;
                cfg.morton_bits = bits;
                cfg.max_leaf_size = leaf;
                SCOPED_TRACE(what + " " + to_string(variant) + " " + std::to_string(bits) + "-bit leaf " +
                             std::to_string(leaf));
                check_config(m, dm, ws, cfg);
            }
    for (Builder builder : {Builder::ploc, Builder::hploc})
        for (int bits : {30, 63})
            for (int leaf : {1, 4})
                for (int radius : {1, 16}) {
                    BuildConfig cfg;
                    cfg.builder = builder;
                    cfg.morton_bits = bits;
                    cfg.max_leaf_size = leaf;
                    cfg.ploc_radius = radius;
                    SCOPED_TRACE(what + " " + to_string(builder) + " " + std::to_string(bits) + "-bit leaf " +
                                 std::to_string(leaf) + " r" + std::to_string(radius));
                    check_config(m, dm, ws, cfg);
                }
}

Mesh tiny(int n, bool same_centroid) {
    Mesh m;
    for (int i = 0; i < n; ++i) {
        const float x = same_centroid ? 0.0f : static_cast<float>(i);
        const uint32_t b = static_cast<uint32_t>(m.vertices.size());
        m.vertices.insert(m.vertices.end(), {{x, 0, 0}, {x + 1, 0, 0}, {x, 1, 0}});
        m.indices.insert(m.indices.end(), {b, b + 1, b + 2});
    }
    return m;
}

}  // namespace

TEST(CudaBuild, TinyAndDuplicateMeshes) {
    REQUIRE_GPU();
    for (int n : {1, 2, 3, 4, 5, 300}) {
        check_mesh(tiny(n, false), "tiny" + std::to_string(n));
        check_mesh(tiny(n, true), "same-centroid" + std::to_string(n));
    }
}

TEST(CudaBuild, RandomScenes) {
    REQUIRE_GPU();
    for (uint32_t seed : {1u, 2u})
        for (const char* g : {"soup", "terrain", "hairball"}) {
            const std::string spec = std::string(g) + ":" + std::to_string(100000 + 777 * seed) + ":" + std::to_string(seed);
            check_mesh(generate_from_spec(spec), spec);
        }
}

TEST(CudaBuild, StandardScenes) {
    REQUIRE_GPU();
    if (!test::scenes_dir()) GTEST_SKIP() << "no standard scene folder";
    for (const auto& name : standard_scene_names()) {
        if (name == "san_miguel" && !std::getenv("GROVE_TEST_BIG")) continue;
        check_mesh(load_scene(name).mesh, name);
    }
}

TEST(CudaBuild, BlockCountDoesNotChangeTheTree) {
    REQUIRE_GPU();
    const Mesh m = generate_hairball(50000, 3);
    cuda::DeviceMesh dm(m.view());
    cuda::BuildWorkspace ws;
    const HostBvh cpu = build_bvh_cpu(m.view());
    for (int blocks : {1, 3, 64})
        for (auto v : {LbvhVariant::baseline, LbvhVariant::shared_memory}) {
            BuildConfig cfg;
            cfg.block_count = blocks;
            cfg.variant = v;
            cuda::DeviceBvh d;
            cuda::build_lbvh(dm.view(), cfg, ws, d);
            EXPECT_TRUE(same_tree(cpu, d.download())) << blocks << " blocks";
        }
    for (Builder b : {Builder::ploc, Builder::hploc}) {
        BuildConfig pc;
        pc.builder = b;
        const HostBvh ref = build_bvh_cpu(m.view(), pc);
        for (int blocks : {1, 5}) {
            pc.block_count = blocks;
            cuda::DeviceBvh d;
            cuda::build_lbvh(dm.view(), pc, ws, d);
            EXPECT_TRUE(same_tree(ref, d.download())) << to_string(b) << ", " << blocks << " blocks";
        }
    }
}

// One workspace through growing and shrinking meshes and key widths (as grove bench reuses it):
// a 30-bit build that grows the workspace after a 63-bit one must keep the 8-byte key buffers.
// compute-sanitizer memcheck runs this too (scripts/gpu-check racecheck).
TEST(CudaBuild, WorkspaceReuseAcrossSizesAndKeyWidths) {
    REQUIRE_GPU();
    const Mesh small = generate_hairball(20000, 4), large = generate_hairball(120000, 5);
    cuda::DeviceMesh ds(small.view()), dl(large.view());
    cuda::BuildWorkspace ws;
    const std::pair<const Mesh*, int> steps[] = {{&small, 63}, {&large, 30}, {&large, 63}, {&small, 30}, {&small, 63}};
    for (const auto& [mesh, bits] : steps) {
        BuildConfig cfg;
        cfg.morton_bits = bits;
        const cuda::DeviceMesh& dm = mesh == &small ? ds : dl;
        for (auto v : {LbvhVariant::baseline, LbvhVariant::shared_memory, LbvhVariant::fused_apetrei}) {
            cfg.variant = v;
            cuda::DeviceBvh d;
            cuda::build_lbvh(dm.view(), cfg, ws, d);
            EXPECT_TRUE(same_tree(build_bvh_cpu(mesh->view(), cfg), d.download()))
                << mesh->triangle_count() << " triangles, " << bits << "-bit, " << to_string(v);
        }
        for (Builder b : {Builder::ploc, Builder::hploc}) {  // their own scratch, grown with the mesh
            cfg.builder = b;
            cuda::DeviceBvh d;
            cuda::build_lbvh(dm.view(), cfg, ws, d);
            EXPECT_TRUE(same_tree(build_bvh_cpu(mesh->view(), cfg), d.download()))
                << mesh->triangle_count() << " triangles, " << bits << "-bit, " << to_string(b);
        }
    }
    // The LBVH's own buffers are not grown by a clustering build: an LBVH build after an H-PLOC
    // one of the same size must grow them although the shared buffers already fit.
    cuda::BuildWorkspace fresh;
    for (Builder b : {Builder::hploc, Builder::lbvh, Builder::ploc, Builder::lbvh}) {
        BuildConfig cfg;
        cfg.builder = b;
        cuda::DeviceBvh d;
        cuda::build_lbvh(dl.view(), cfg, fresh, d);
        EXPECT_TRUE(same_tree(build_bvh_cpu(large.view(), cfg), d.download())) << "fresh workspace, " << to_string(b);
    }
}

TEST(CudaBuild, OutOfMemoryIsAnError) {
    REQUIRE_GPU();
    cuda::DeviceBuffer b;
    EXPECT_THROW(b.reserve(size_t(1) << 50), Error);
    cuda::DeviceBuffer c(1024);  // the device still works afterwards
    EXPECT_EQ(c.size(), 1024u);
}
