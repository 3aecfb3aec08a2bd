// Every CUDA kernel x ray type against the CPU reference, ray for ray; GPU ray generation
// bit for bit against the CPU generators.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "grove/cuda.hpp"
#include "grove/grove.hpp"
#include "src/core/bvh4.hpp"
#include "src/core/stackless_binder.hpp"
#include "tests/test_util.hpp"

using namespace grove;

namespace {

#define REQUIRE_GPU() \
    if (!cuda::device_present()) GTEST_SKIP() << "no CUDA device"

// GROVE_TEST_RES=WxHxS sets the standard-scene ray sets (the device run uses 1024x768x32).
void test_resolution(int& w, int& h, int& s) {
    w = 256;
    h = 192;
    s = 4;
    if (const char* e = std::getenv("GROVE_TEST_RES")) std::sscanf(e, "%dx%dx%d", &w, &h, &s);
}

template <class T>
std::vector<T> download(const cuda::DeviceBuffer& b, int64_t n) {
    std::vector<T> v(n);
    if (n) GROVE_CUDA_CHECK(cudaMemcpy(v.data(), b.data(), sizeof(T) * n, cudaMemcpyDeviceToHost));
    return v;
}
template <class T>
void upload(cuda::DeviceBuffer& b, const std::vector<T>& v) {
    b.reserve(sizeof(T) * std::max<size_t>(1, v.size()));
    if (!v.empty()) GROVE_CUDA_CHECK(cudaMemcpy(b.data(), v.data(), sizeof(T) * v.size(), cudaMemcpyHostToDevice));
}

// Page-locked host memory for the hits (the full-size check downloads ~400 MB per kernel).
struct PinnedHits {
    Hit* p = nullptr;
    size_t n = 0;
    ~PinnedHits() {
        if (p) cudaFreeHost(p);
    }
    Hit* get(size_t want) {
        if (want > n) {
            if (p) GROVE_CUDA_CHECK(cudaFreeHost(p));
            p = nullptr;
            GROVE_CUDA_CHECK(cudaMallocHost(reinterpret_cast<void**>(&p), sizeof(Hit) * want));
            n = want;
        }
        return p;
    }
};

// Fills a hit buffer with all-ones bytes (t NaN, prim -1) before a trace, so that a record the
// kernel never writes fails the checks.
void poison_hits(cuda::DeviceBuffer& hits, int64_t n) {
    GROVE_CUDA_CHECK(cudaMemset(hits.data(), 0xff, sizeof(Hit) * std::max<int64_t>(1, n)));
}

// Runs every kernel on the rays; closest hits against `ref` (CPU), any hits against it too.
void check_all_kernels(const Mesh& m, const BvhView& dbvh, const std::vector<Ray>& rays, const std::vector<Hit>& ref,
                       const std::string& what) {
    cuda::DeviceBuffer dr, dh;
    upload(dr, rays);
    dh.reserve(sizeof(Hit) * std::max<size_t>(1, rays.size()));
    const int64_t n = static_cast<int64_t>(rays.size());
    static PinnedHits host;
    Hit* h = host.get(std::max<size_t>(1, rays.size()));
    for (const auto& k : cuda::kernel_names()) {
        SCOPED_TRACE(what + " kernel " + k);
        // Poisoned first: the any-hit pass would otherwise find the closest-hit pass's answers, valid ones.
        poison_hits(dh, n);
        cuda::trace(dbvh, dr.as<Ray>(), dh.as<Hit>(), n, false, k);
        if (n) GROVE_CUDA_CHECK(cudaMemcpy(h, dh.data(), sizeof(Hit) * n, cudaMemcpyDeviceToHost));
        GROVE_CUDA_CHECK(cudaDeviceSynchronize());
        // FMA contraction on the GPU moves t by a few ulps.
        EXPECT_TRUE(test::same_closest(m, rays.data(), ref.data(), h, n, 2e-5f, 1e-4f));
        poison_hits(dh, n);
        cuda::trace(dbvh, dr.as<Ray>(), dh.as<Hit>(), n, true, k);
        if (n) GROVE_CUDA_CHECK(cudaMemcpy(h, dh.data(), sizeof(Hit) * n, cudaMemcpyDeviceToHost));
        GROVE_CUDA_CHECK(cudaDeviceSynchronize());
        EXPECT_TRUE(test::same_any_hit(m, rays.data(), ref.data(), h, n));
    }
}

}  // namespace

TEST(CudaTrace, KernelsAreRegistered) {
    REQUIRE_GPU();
    EXPECT_GE(cuda::kernel_names().size(), 2u);
    EXPECT_THROW(cuda::trace({}, nullptr, nullptr, 1, false, "no_such_kernel"), Error);
}

// The registry is host data: its default (the first name, and what "" picks) is the kernel the
// seed study measured fastest on AO and diffuse rays everywhere. No GPU needed.
TEST(CudaTrace, DefaultKernelIsDynamicFetch) {
    ASSERT_FALSE(cuda::kernel_names().empty());
    EXPECT_EQ(cuda::kernel_names().front(), "aila_dynamic_fetch");
    EXPECT_STREQ(cuda::default_kernel_name(), "aila_dynamic_fetch");
    EXPECT_EQ(kernel_names(Device::cuda).front(), "aila_dynamic_fetch");
}

// The 8-wide kernels need the attached tree, and a rebuild drops it (it described the old tree).
TEST(CudaTrace, CwbvhNeedsTheAttachedTree) {
    REQUIRE_GPU();
    const Mesh m = generate_from_spec("soup:2000:5");
    cuda::DeviceMesh dm(m.view());
    cuda::BuildWorkspace ws;
    cuda::DeviceBvh d;
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    ASSERT_TRUE(cuda::kernel_needs_cwbvh("ylitie_cwbvh"));
    EXPECT_FALSE(cuda::kernel_needs_cwbvh("core_stack"));
    cuda::DeviceBuffer dr(sizeof(Ray)), dh(sizeof(Hit));
    EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), 1, false, "ylitie_cwbvh"), Error);
    cuda::attach_cwbvh(d);
    ASSERT_TRUE(d.has_cwbvh());
    // The attached tree is the host collapse of the downloaded one, node for node.
    const HostBvh h = d.download();
    const HostCwbvh w = collapse_cwbvh(h.view());
    ASSERT_EQ(h.wide.nodes.size(), w.nodes.size());
    EXPECT_EQ(0, std::memcmp(h.wide.nodes.data(), w.nodes.data(), sizeof(CwbvhNode) * w.nodes.size()));
    ASSERT_EQ(h.wide.tris.size(), w.tris.size());
    EXPECT_EQ(0, std::memcmp(h.wide.tris.data(), w.tris.data(), sizeof(PackedTri) * w.tris.size()));
    EXPECT_EQ(h.wide.depth, w.depth);
    validate_cwbvh(h.wide.view(), m.view());
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    EXPECT_FALSE(d.has_cwbvh());
    // Likewise the stackless_binder kernels' key table: the host's table of the same tree.
    ASSERT_TRUE(cuda::kernel_needs_backtrack_keys("stackless_binder_ww"));
    EXPECT_FALSE(cuda::kernel_needs_backtrack_keys("stackless_afra_ww"));
    EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), 1, false, "stackless_binder_ww"), Error);
    cuda::attach_backtrack_keys(d);
    ASSERT_TRUE(d.has_backtrack_keys());
    // Built on the device: the host table's size, and every node under its key (the slot order
    // of a parallel build may differ).
    const HostBvh hb = d.download();
    const HostBacktrackKeys hk = build_backtrack_keys(hb.view());
    ASSERT_EQ(d.key_slot_count, hk.slots.size());
    EXPECT_EQ(d.key_shift, hk.shift);
    const std::vector<BkSlot> dev_slots = download<BkSlot>(d.key_slots, hk.slots.size());
    const BacktrackKeys dk{dev_slots.data(), d.key_slot_count - 1, d.key_shift};
    int64_t used = 0, keyed = 0;
    for (const BkSlot& s : dev_slots) used += s.key != 0;
    for (int32_t i = 0; i < static_cast<int32_t>(hb.nodes.size()); ++i) {
        const uint64_t key = binder_key_of(hb.nodes.data(), static_cast<int32_t>(hb.nodes.size()), i);
        if (key == 0) continue;
        ++keyed;
        if (key > 1) ASSERT_EQ(binder_find(dk, key), i) << i;  // under its parent's key
        for (int s = 0; s < 2; ++s)  // the node's own slot holds its children, leaves included
            if (!(key >> 63)) ASSERT_EQ(binder_find(dk, 2 * key + s), hb.nodes[i].child[s]) << i;
    }
    EXPECT_EQ(used, keyed);
    EXPECT_EQ(keyed, static_cast<int64_t>(hb.nodes.size()));  // the baseline build uses every node
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    EXPECT_FALSE(d.has_backtrack_keys());
}

// Likewise the 4-wide tree of the aila_bvh4 kernels: the host collapse of the same tree.
TEST(CudaTrace, Bvh4NeedsTheAttachedTree) {
    REQUIRE_GPU();
    const Mesh m = generate_from_spec("soup:2000:6");
    cuda::DeviceMesh dm(m.view());
    cuda::BuildWorkspace ws;
    cuda::DeviceBvh d;
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    ASSERT_TRUE(cuda::kernel_needs_bvh4("aila_bvh4_ww"));
    EXPECT_FALSE(cuda::kernel_needs_bvh4("aila_while_while"));
    cuda::DeviceBuffer dr(sizeof(Ray)), dh(sizeof(Hit));
    EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), 1, false, "aila_bvh4_ww"), Error);
    cuda::attach_bvh4(d);
    ASSERT_TRUE(d.has_bvh4());
    const HostBvh4 w = collapse_bvh4(d.download().view());
    ASSERT_EQ(d.quad_node_count, static_cast<int32_t>(w.nodes.size()));
    EXPECT_EQ(d.quad_depth, w.depth);
    const std::vector<Bvh4Node> got = download<Bvh4Node>(d.quad_nodes, w.nodes.size());
    EXPECT_EQ(0, std::memcmp(got.data(), w.nodes.data(), sizeof(Bvh4Node) * w.nodes.size()));
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    EXPECT_FALSE(d.has_bvh4());
    d.upload(build_bvh_cpu(m.view()));
    EXPECT_FALSE(d.has_bvh4());
}

// Likewise the threaded trees of the stackless_hachisuka kernels: thread_mtbvh's, entry for entry.
TEST(CudaTrace, MtbvhNeedsTheAttachedTrees) {
    REQUIRE_GPU();
    const Mesh m = generate_from_spec("soup:2000:7");
    cuda::DeviceMesh dm(m.view());
    cuda::BuildWorkspace ws;
    cuda::DeviceBvh d;
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    ASSERT_TRUE(cuda::kernel_needs_mtbvh("stackless_hachisuka"));
    ASSERT_TRUE(cuda::kernel_needs_mtbvh("stackless_hachisuka_df"));
    EXPECT_FALSE(cuda::kernel_needs_mtbvh("stackless_np"));
    cuda::DeviceBuffer dr(sizeof(Ray)), dh(sizeof(Hit));
    EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), 1, false, "stackless_hachisuka"), Error);
    cuda::attach_for_kernel(d, "stackless_hachisuka");
    ASSERT_TRUE(d.has_mtbvh());
    EXPECT_FALSE(d.has_bvh4());  // only what the kernel needs
    const HostMtbvh w = thread_mtbvh(d.download().view());
    ASSERT_EQ(d.mt_entry_count, w.entry_count);
    const std::vector<MtbvhNode> got = download<MtbvhNode>(d.mt_nodes, w.nodes.size());
    EXPECT_EQ(0, std::memcmp(got.data(), w.nodes.data(), sizeof(MtbvhNode) * w.nodes.size()));
    cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
    EXPECT_FALSE(d.has_mtbvh());
    cuda::attach_mtbvh(d);
    d.upload(build_bvh_cpu(m.view()));
    EXPECT_FALSE(d.has_mtbvh());
}

TEST(CudaTrace, RandomScenesAgainstBruteForce) {
    REQUIRE_GPU();
    for (uint32_t seed : {21u, 22u, 23u})
        for (const char* g : {"soup", "terrain", "hairball"}) {
            const std::string spec = std::string(g) + ":5000:" + std::to_string(seed);
            const Mesh m = generate_from_spec(spec);
            // Not a multiple of 32: the last warp of every kernel runs with lanes to spare.
            const std::vector<Ray> rays = test::random_rays(m, 20000 - seed, seed);
            std::vector<Hit> ref(rays.size());
            trace_brute_force(m.view(), rays.data(), ref.data(), static_cast<int64_t>(rays.size()), false);
            cuda::DeviceMesh dm(m.view());
            cuda::BuildWorkspace ws;
            cuda::DeviceBvh d;
            cuda::build_lbvh(dm.view(), BuildConfig{}, ws, d);
            cuda::attach_cwbvh(d);
            cuda::attach_backtrack_keys(d);
            cuda::attach_bvh4(d);
            cuda::attach_mtbvh(d);
            check_all_kernels(m, d.view(), rays, ref, spec + " lbvh");
            // And on the CPU's SAH tree.
            BuildConfig sah;
            sah.builder = Builder::sah;
            cuda::DeviceBvh ds;
            ds.upload(build_bvh_cpu(m.view(), sah));
            cuda::attach_cwbvh(ds);
            cuda::attach_backtrack_keys(ds);
            cuda::attach_bvh4(ds);
            cuda::attach_mtbvh(ds);
            check_all_kernels(m, ds.view(), rays, ref, spec + " sah");
            // And on the CPU's spatial-split tree (a triangle in several leaves).
            BuildConfig sb;
            sb.builder = Builder::sbvh;
            sb.sbvh_alpha = 0.0f;
            cuda::DeviceBvh dsb;
            dsb.upload(build_bvh_cpu(m.view(), sb));
            cuda::attach_cwbvh(dsb);
            cuda::attach_backtrack_keys(dsb);
            cuda::attach_bvh4(dsb);
            cuda::attach_mtbvh(dsb);
            check_all_kernels(m, dsb.view(), rays, ref, spec + " sbvh");
        }
}

// Trees deeper than the stack kernels take (caterpillars): the stackless kernels trace them,
// stackless_afra* with a one- or two-word bitstack and a refusal past 130 levels,
// stackless_binder* up to 65 levels (64-bit path keys; stackless_binder_aila 64, its keys hold
// the edge into a leaf too) and a refusal past.
TEST(CudaTrace, StacklessKernelsTraceDeepTrees) {
    REQUIRE_GPU();
    for (int levels : {64, 65, 66, 67, 130, 131, -64, -65, -66, -67, -130}) {  // negative: a comb (flags in both words)
        const bool comb = levels < 0;
        levels = std::abs(levels);
        const Mesh m = generate_soup(comb ? 2 * (levels - 1) : levels, 40 + levels);
        const HostBvh b = comb ? test::comb_bvh(m) : test::caterpillar_bvh(m);
        ASSERT_EQ(b.depth, levels);
        const std::vector<Ray> rays = test::random_rays(m, 4000, levels);
        std::vector<Hit> ref(rays.size());
        const int64_t n = static_cast<int64_t>(rays.size());
        trace_brute_force(m.view(), rays.data(), ref.data(), n, false);
        cuda::DeviceBvh d;
        d.upload(b);
        cuda::DeviceBuffer dr, dh;
        upload(dr, rays);
        dh.reserve(sizeof(Hit) * rays.size());
        if (levels <= 65) cuda::attach_backtrack_keys(d);  // 64-bit path keys
        cuda::attach_bvh4(d);  // three levels to a 4-wide one here: the stack takes them all
        cuda::attach_mtbvh(d);
        ASSERT_LE(d.quad_depth, bvh4_max_depth);
        for (const char* k :
             {"aila_bvh4_ww", "aila_bvh4_ww_cull", "stackless_np", "stackless_df", "stackless_afra",
              "stackless_afra_df", "stackless_afra_ww", "stackless_afra_ww_df", "stackless_binder_ww",
              "stackless_binder_ww_df", "stackless_binder_sp_df", "stackless_binder_packet", "stackless_binder_aila",
              "stackless_binder_aila_df", "stackless_hachisuka", "stackless_hachisuka_df"}) {
            SCOPED_TRACE(std::string(k) + (comb ? ", comb" : ", caterpillar") + " of depth " + std::to_string(levels));
            const bool afra = std::string(k).rfind("stackless_afra", 0) == 0;
            const bool binder = std::string(k).rfind("stackless_binder", 0) == 0;
            const int binder_levels = std::string(k).rfind("stackless_binder_aila", 0) == 0 ? 64 : 65;
            if (binder && levels > binder_levels) {
                EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), n, false, k), Error);
                continue;
            }
            if (afra && levels > 130) {
                EXPECT_THROW(cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), n, false, k), Error);
                continue;
            }
            for (bool any_hit : {false, true}) {
                poison_hits(dh, n);
                cuda::trace(d.view(), dr.as<Ray>(), dh.as<Hit>(), n, any_hit, k);
                const std::vector<Hit> got = download<Hit>(dh, n);
                if (any_hit)
                    EXPECT_TRUE(test::same_any_hit(m, rays.data(), ref.data(), got.data(), n));
                else
                    EXPECT_TRUE(test::same_closest(m, rays.data(), ref.data(), got.data(), n, 2e-5f, 1e-4f));
            }
        }
        if (levels == 66 && !comb) {  // a hand-made view with the depth left unset: refused
            BvhView unset = d.view();
            unset.depth = 0;
            for (const char* k : {"aila_while_while", "stackless_np", "stackless_afra"})
                EXPECT_THROW(cuda::trace(unset, dr.as<Ray>(), dh.as<Hit>(), n, false, k), Error) << k;
        }
    }
}

// The persistent and dynamic-fetch kernels take work from a global counter: traces on two
// streams at once (two BVHs, with textures for the T/TE kernels) must not share one.
TEST(CudaTrace, ConcurrentStreams) {
    REQUIRE_GPU();
    struct Job {
        Mesh m;
        std::vector<Ray> rays;
        std::vector<Hit> ref;
        std::unique_ptr<cuda::DeviceMesh> dm;
        cuda::DeviceBvh d;
        cuda::DeviceBuffer dr, dh;
        cudaStream_t s = nullptr;
    };
    std::vector<std::unique_ptr<Job>> jobs;
    for (uint32_t seed : {31u, 32u}) {
        auto j = std::make_unique<Job>();
        j->m = generate_from_spec("terrain:40000:" + std::to_string(seed));
        j->rays = test::random_rays(j->m, 200000, seed);
        const Accel a(j->m);
        j->ref = a.trace(j->rays, false);
        j->dm = std::make_unique<cuda::DeviceMesh>(j->m.view());
        cuda::BuildWorkspace ws;
        cuda::build_lbvh(j->dm->view(), BuildConfig{}, ws, j->d);
        cuda::attach_cwbvh(j->d);
        cuda::attach_backtrack_keys(j->d);
        cuda::attach_bvh4(j->d);
        cuda::attach_mtbvh(j->d);
        upload(j->dr, j->rays);
        j->dh.reserve(sizeof(Hit) * j->rays.size());
        GROVE_CUDA_CHECK(cudaStreamCreateWithFlags(&j->s, cudaStreamNonBlocking));
        jobs.push_back(std::move(j));
    }
    // Pageable uploads may still be in flight, and non-blocking streams do not wait for them.
    GROVE_CUDA_CHECK(cudaDeviceSynchronize());
    for (const auto& k : cuda::kernel_names()) {
        SCOPED_TRACE("kernel " + k);
        for (int rep = 0; rep < 3; ++rep)
            for (auto& j : jobs)
                cuda::trace(j->d.view(), j->dr.as<Ray>(), j->dh.as<Hit>(), static_cast<int64_t>(j->rays.size()), false,
                            k, j->s);
        GROVE_CUDA_CHECK(cudaDeviceSynchronize());
        for (auto& j : jobs) {
            const auto got = download<Hit>(j->dh, static_cast<int64_t>(j->rays.size()));
            EXPECT_TRUE(test::same_closest(j->m, j->rays, j->ref, got, 2e-5f, 1e-4f));
        }
    }
    for (auto& j : jobs) GROVE_CUDA_CHECK(cudaStreamDestroy(j->s));
}

// The benchmark's gate: work behind a held stream waits until release(), and a gate that is
// never released opens by its timeout and says so.
TEST(CudaTrace, StreamGateHoldsUntilReleased) {
    REQUIRE_GPU();
    cudaStream_t s = nullptr;
    GROVE_CUDA_CHECK(cudaStreamCreateWithFlags(&s, cudaStreamNonBlocking));
    cuda::DeviceBuffer b(sizeof(int));
    {
        cuda::StreamGate gate;
        gate.hold(s);
        GROVE_CUDA_CHECK(cudaMemsetAsync(b.data(), 0, sizeof(int), s));
        EXPECT_EQ(cudaStreamQuery(s), cudaErrorNotReady);
        (void)cudaGetLastError();  // not an error, but never leave it for the next check
        gate.release();
        GROVE_CUDA_CHECK(cudaStreamSynchronize(s));
        EXPECT_FALSE(gate.timed_out());
        for (int k = 0; k < 3; ++k) {  // reusable
            gate.hold(s);
            gate.release();
            GROVE_CUDA_CHECK(cudaStreamSynchronize(s));
            EXPECT_FALSE(gate.timed_out());
        }
    }
    {
        cuda::StreamGate gate(20.0);
        gate.hold(s);
        GROVE_CUDA_CHECK(cudaStreamSynchronize(s));  // never released: opens by itself
        EXPECT_TRUE(gate.timed_out());
        gate.hold(s);  // and the next hold starts afresh
        gate.release();
        GROVE_CUDA_CHECK(cudaStreamSynchronize(s));
        EXPECT_FALSE(gate.timed_out());
    }
    GROVE_CUDA_CHECK(cudaStreamDestroy(s));
}

TEST(CudaTrace, RayGenerationIsBitIdentical) {
    REQUIRE_GPU();
    const Scene s = load_scene("terrain:50000");
    const Accel a(s.mesh);
    const CameraFrame cam = make_camera(s.views[1], 320, 240, s.near_t, s.far_t);
    const std::vector<Ray> cpu_primary = generate_primary_rays(cam);
    cuda::DeviceBuffer dp, dh, dout, scratch;
    dp.reserve(sizeof(Ray) * cpu_primary.size());
    cuda::generate_primary_rays(cam, dp.as<Ray>());
    const auto gpu_primary = download<Ray>(dp, static_cast<int64_t>(cpu_primary.size()));
    EXPECT_EQ(0, std::memcmp(cpu_primary.data(), gpu_primary.data(), sizeof(Ray) * cpu_primary.size()));
    const std::vector<Hit> hits = a.trace(cpu_primary, false);
    upload(dh, hits);
    cuda::DeviceMesh dm(s.mesh.view());
    for (RayType t : {RayType::ao, RayType::diffuse}) {
        const SecondaryParams p = secondary_params(s, t, 1);
        const auto cpu_sec = generate_secondary_rays(s.mesh.view(), cpu_primary, hits, p);
        const int64_t n = cuda::generate_secondary_rays(dm.view(), dp.as<Ray>(), dh.as<Hit>(),
                                                        static_cast<int64_t>(hits.size()), p, nullptr, scratch);
        ASSERT_EQ(n, static_cast<int64_t>(cpu_sec.size()));
        dout.reserve(sizeof(Ray) * n);
        cuda::generate_secondary_rays(dm.view(), dp.as<Ray>(), dh.as<Hit>(), static_cast<int64_t>(hits.size()), p,
                                      dout.as<Ray>(), scratch);
        const auto gpu_sec = download<Ray>(dout, n);
        EXPECT_EQ(0, std::memcmp(cpu_sec.data(), gpu_sec.data(), sizeof(Ray) * n)) << to_string(t);
    }
}

TEST(CudaTrace, RaySortMatchesTheCpu) {
    REQUIRE_GPU();
    const Scene s = load_scene("terrain:50000");
    const Accel a(s.mesh);
    const CameraFrame cam = make_camera(s.views[0], 160, 120, s.near_t, s.far_t);
    const std::vector<Ray> primary = generate_primary_rays(cam);
    std::vector<Ray> rays =
        generate_secondary_rays(s.mesh.view(), primary, a.trace(primary, false), secondary_params(s, RayType::ao, 0));
    const auto extra = test::random_rays(s.mesh, 5000, 9);
    rays.insert(rays.end(), extra.begin(), extra.end());
    const int64_t n = static_cast<int64_t>(rays.size());
    const Aabb box = mesh_bounds(s.mesh.view());
    std::vector<Ray> cpu_sorted(n);
    std::vector<int32_t> cpu_order(n);
    sort_rays(rays.data(), n, box, cpu_sorted.data(), cpu_order.data());
    cuda::DeviceBuffer dr, ds, dord, scratch, dh, dback;
    upload(dr, rays);
    ds.reserve(sizeof(Ray) * n);
    dord.reserve(sizeof(int32_t) * n);
    cuda::sort_rays(dr.as<Ray>(), n, box, ds.as<Ray>(), dord.as<int32_t>(), scratch);
    EXPECT_EQ(download<int32_t>(dord, n), cpu_order);
    const auto gpu_sorted = download<Ray>(ds, n);
    EXPECT_EQ(0, std::memcmp(cpu_sorted.data(), gpu_sorted.data(), sizeof(Ray) * n));
    // Traced sorted on the GPU and put back: the unsorted CPU answer.
    cuda::DeviceBvh db;
    db.upload(a.host_bvh());
    dh.reserve(sizeof(Hit) * n);
    dback.reserve(sizeof(Hit) * n);
    cuda::trace(db.view(), ds.as<Ray>(), dh.as<Hit>(), n, false, "");
    cuda::unsort_hits(dh.as<Hit>(), dord.as<int32_t>(), n, dback.as<Hit>());
    GROVE_CUDA_CHECK(cudaDeviceSynchronize());
    EXPECT_TRUE(test::same_closest(s.mesh, rays, a.trace(rays, false), download<Hit>(dback, n), 2e-5f, 1e-4f));
    // The primary rays in 8 x 4 tiles: the device's gather is the host's.
    const std::vector<int32_t> tiles = tile_order(cam.width, cam.height);
    const int64_t np = static_cast<int64_t>(primary.size());
    std::vector<Ray> cpu_tiled(np);
    gather_rays(primary.data(), tiles.data(), np, cpu_tiled.data());
    cuda::DeviceBuffer dp, dt, dtiled;
    upload(dp, primary);
    upload(dt, tiles);
    dtiled.reserve(sizeof(Ray) * np);
    cuda::gather_rays(dp.as<Ray>(), dt.as<int32_t>(), np, dtiled.as<Ray>());
    const auto gpu_tiled = download<Ray>(dtiled, np);
    EXPECT_EQ(0, std::memcmp(cpu_tiled.data(), gpu_tiled.data(), sizeof(Ray) * np));
}

TEST(CudaTrace, StandardScenesAtTheirViews) {
    REQUIRE_GPU();
    if (!test::scenes_dir()) GTEST_SKIP() << "no standard scene folder";
    int w, h, spp;
    test_resolution(w, h, spp);
    // GROVE_TEST_SCENES=a,b,c: only those (a device call too short for all of them).
    const char* only = std::getenv("GROVE_TEST_SCENES");
    // GROVE_TEST_TREE=sah or sbvh: the kernels trace that CPU-built tree instead of the GPU LBVH;
    // ploc: the GPU's PLOC tree (the reference stays the CPU's LBVH).
    const char* tree = std::getenv("GROVE_TEST_TREE");
    const std::string tree_name = tree ? tree : "lbvh";
    for (const auto& name : standard_scene_names()) {
        if (name == "san_miguel" && !std::getenv("GROVE_TEST_BIG")) continue;
        if (only && ("," + std::string(only) + ",").find("," + name + ",") == std::string::npos) continue;
        const Scene s = load_scene(name);
        const HostBvh cpu_bvh = build_bvh_cpu(s.mesh.view());
        cuda::DeviceMesh dm(s.mesh.view());
        cuda::BuildWorkspace ws;
        cuda::DeviceBvh d;
        BuildConfig c;
        c.builder = parse_builder(tree_name);
        if (!is_cpu_builder(c.builder)) {
            cuda::build_lbvh(dm.view(), c, ws, d);
        } else {
            const HostBvh h = build_bvh_cpu(s.mesh.view(), c);
            ASSERT_NO_THROW(validate_bvh(h.view(), s.mesh.view(), c.builder == Builder::sbvh));
            d.upload(h);
        }
        cuda::attach_cwbvh(d);
        cuda::attach_backtrack_keys(d);
        cuda::attach_bvh4(d);
        cuda::attach_mtbvh(d);
        for (size_t v = 0; v < s.views.size(); ++v) {
            const auto primary = generate_primary_rays(make_camera(s.views[v], w, h, s.near_t, s.far_t));
            std::vector<Hit> ph(primary.size());
            trace_cpu(cpu_bvh.view(), primary.data(), ph.data(), static_cast<int64_t>(ph.size()), false);
            for (RayType t : {RayType::primary, RayType::ao, RayType::diffuse}) {
                std::vector<Ray> rays = primary;
                if (t != RayType::primary) {
                    SecondaryParams p = secondary_params(s, t, static_cast<uint32_t>(v));
                    p.samples = spp;
                    rays = generate_secondary_rays(s.mesh.view(), primary, ph, p);
                }
                std::vector<Hit> ref(rays.size());
                trace_cpu(cpu_bvh.view(), rays.data(), ref.data(), static_cast<int64_t>(rays.size()), false);
                check_all_kernels(s.mesh, d.view(), rays, ref, name + "/" + s.views[v].name + "/" + to_string(t));
            }
            // Progress, so that a run cut off by a time limit says how far it got.
            std::printf("[ checked  ] %s/%s at %dx%d x %d (%s tree)\n", name.c_str(), s.views[v].name.c_str(), w, h, spp,
                        tree_name.c_str());
            std::fflush(stdout);
        }
    }
}
