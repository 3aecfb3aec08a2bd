// The CUDA backend of `grove bench`: device-resident mesh, tree and rays; CUDA events
// around the build stages and around the trace launch alone.
#include <fmt/core.h>

#include <chrono>
#include <cstdlib>
#include <set>
#include <string>

#include "grove/cuda.hpp"
#include "tools/bench_backend.hpp"

namespace grove::bench {
namespace {

class CudaBackend final : public Backend {
public:
    explicit CudaBackend(bool gated) : gated_(gated) {
        if (!cuda::device_present()) throw Error("no CUDA device is present (use --device cpu)");
        info_ = cuda::device_info();
        bandwidth_ = cuda::measure_copy_bandwidth();
        flush_.reserve(2 * info_.l2_bytes + (1 << 20));
        GROVE_CUDA_CHECK(cudaStreamCreate(&stream_));
        GROVE_CUDA_CHECK(cudaEventCreate(&e0_));
        GROVE_CUDA_CHECK(cudaEventCreate(&e1_));
        gate_ = std::make_unique<cuda::StreamGate>();
        // GROVE_SYNC_CHECK=1 synchronises after every launch, which would wait out the gate.
        if (gated_ && cuda::sync_check_enabled()) {
            fmt::print(stderr,
                       "[bench] GROVE_SYNC_CHECK=1: trace timings ungated (they include the host's launch call)\n");
            gated_ = false;
        }
    }
    ~CudaBackend() override {
        if (host_hits_) cudaFreeHost(host_hits_);
        cudaEventDestroy(e0_);
        cudaEventDestroy(e1_);
        cudaStreamDestroy(stream_);
    }
    std::string name() const override { return "cuda"; }
    nlohmann::ordered_json device_meta() const override {
        return {{"name", info_.name},
                {"kind", "cuda"},
                {"sm_count", info_.sm_count},
                {"compute_capability", fmt::format("{}.{}", info_.cc_major, info_.cc_minor)},
                {"clock_mhz", info_.clock_mhz},
                {"memory_clock_mhz", info_.memory_clock_mhz},
                {"memory_bus_bits", info_.memory_bus_bits},
                {"l2_bytes", info_.l2_bytes},
                {"global_bytes", info_.global_bytes},
                {"copy_bandwidth_gb_per_s", bandwidth_ / 1e9},
                {"driver", std::getenv("GROVE_DRIVER") ? std::getenv("GROVE_DRIVER") : ""},
                {"driver_version", info_.driver_version},
                {"cuda_runtime_version", info_.runtime_version}};
    }
    BuildResult build(const Scene& s, const BuildConfig& cfg) override {
        const std::string key = fmt::format("{}:{}:{}", s.source, s.mesh.triangle_count(),
                                            static_cast<const void*>(s.mesh.vertices.data()));
        if (mesh_key_ != key) {
            mesh_ = std::make_unique<cuda::DeviceMesh>(s.mesh.view());
            mesh_key_ = key;
        }
        BuildConfig c = cfg;
        BuildStats st;
        if (is_cpu_builder(c.builder)) {
            st = {};
            HostBvh h = build_bvh_cpu(s.mesh.view(), c, &st);
            bvh_.upload(h);
        } else {
            ws_.reserve(s.mesh.triangle_count(), c);
            st = cuda::build_lbvh(mesh_->view(), c, ws_, bvh_, stream_);
        }
        return {st.stages_ms, st.total_ms, st.bvh};
    }
    std::vector<std::string> kernels() const override { return cuda::kernel_names(); }
    void prepare_rays(const Scene& s, const CameraFrame& cam, RayType type, uint32_t view, int samples) override {
        const int64_t np = static_cast<int64_t>(cam.width) * cam.height;
        primary_.reserve(sizeof(Ray) * np);
        phits_.reserve(sizeof(Hit) * np);
        cuda::generate_primary_rays(cam, primary_.as<Ray>(), stream_);
        cuda::trace(bvh_.view(), primary_.as<Ray>(), phits_.as<Hit>(), np, false, "", stream_);
        if (type == RayType::primary) {
            n_ = np;
            rays_.reserve(sizeof(Ray) * n_);
            GROVE_CUDA_CHECK(cudaMemcpyAsync(rays_.data(), primary_.data(), sizeof(Ray) * n_, cudaMemcpyDeviceToDevice, stream_));
        } else {
            SecondaryParams p = secondary_params(s, type, view);
            p.samples = samples;
            n_ = cuda::generate_secondary_rays(mesh_->view(), primary_.as<Ray>(), phits_.as<Hit>(), np, p, nullptr,
                                               scratch_, stream_);
            rays_.reserve(sizeof(Ray) * std::max<int64_t>(1, n_));
            cuda::generate_secondary_rays(mesh_->view(), primary_.as<Ray>(), phits_.as<Hit>(), np, p, rays_.as<Ray>(),
                                          scratch_, stream_);
        }
        hits_.reserve(sizeof(Hit) * std::max<int64_t>(1, n_));
        reordered_ = false;
        GROVE_CUDA_CHECK(cudaStreamSynchronize(stream_));
    }
    double sort_rays(const Aabb& box) override {
        sort_scratch_.reserve(std::max<size_t>(1, cuda::sort_rays_scratch_bytes(n_)));  // a no-op once grown
        keep_generated_batch();
        GROVE_CUDA_CHECK(cudaEventRecord(e0_, stream_));
        cuda::sort_rays(base_.as<Ray>(), n_, box, rays_.as<Ray>(), order_.as<int32_t>(), sort_scratch_, stream_);
        GROVE_CUDA_CHECK(cudaEventRecord(e1_, stream_));
        GROVE_CUDA_CHECK(cudaEventSynchronize(e1_));
        float ms = 0;
        GROVE_CUDA_CHECK(cudaEventElapsedTime(&ms, e0_, e1_));
        return ms;
    }
    void tile_rays(int width, int height) override {
        const std::vector<int32_t> order = tile_order(width, height);
        if (static_cast<int64_t>(order.size()) != n_) throw Error("tile_rays: the batch is not one ray per pixel");
        keep_generated_batch();
        if (n_) GROVE_CUDA_CHECK(cudaMemcpyAsync(order_.data(), order.data(), sizeof(int32_t) * n_, cudaMemcpyHostToDevice, stream_));
        cuda::gather_rays(base_.as<Ray>(), order_.as<int32_t>(), n_, rays_.as<Ray>(), stream_);
        GROVE_CUDA_CHECK(cudaStreamSynchronize(stream_));
    }
    double trace_ms(const std::string& kernel, bool any_hit, bool fresh) override {
        if (cuda::kernel_needs_bvh4(kernel) && !bvh_.has_bvh4()) {  // once per tree, untimed
            cuda::attach_bvh4(bvh_);
            fmt::print(stderr, "  4-wide collapse (host): {} nodes, depth {}\n", bvh_.quad_node_count, bvh_.quad_depth);
        }
        if (cuda::kernel_needs_mtbvh(kernel) && !bvh_.has_mtbvh()) {  // once per tree, untimed
            const auto t0 = std::chrono::steady_clock::now();
            cuda::attach_mtbvh(bvh_, stream_);
            thread_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            fmt::print(stderr, "  threaded trees (device): 8 x {} entries, {:.1f} MiB, {:.1f} ms\n",
                       bvh_.mt_entry_count, 8.0 * sizeof(MtbvhNode) * bvh_.mt_entry_count / (1 << 20), thread_ms_);
        }
        if (cuda::kernel_needs_cwbvh(kernel) && !bvh_.has_cwbvh()) {  // once per tree, untimed
            const auto t0 = std::chrono::steady_clock::now();
            cuda::attach_cwbvh(bvh_, stream_);
            collapse_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            fmt::print(stderr, "  8-wide collapse (device): {} nodes, depth {}, {:.1f} ms\n", bvh_.wide_node_count,
                       bvh_.wide_depth, collapse_ms_);
        }
        if (cuda::kernel_needs_backtrack_keys(kernel) && !bvh_.has_backtrack_keys()) {  // once per tree, untimed
            const auto t0 = std::chrono::steady_clock::now();
            cuda::attach_backtrack_keys(bvh_, stream_);
            fmt::print(stderr, "  backtrack keys (device): {} slots, {:.2f} ms\n", bvh_.key_slot_count,
                       std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        }
        // A kernel's first launch may load its module (CUDA's lazy loading), which waits for the
        // device and so for the gate: launch each one once ungated, untimed.
        if (gated_ && warmed_.insert(kernel + (any_hit ? "/any" : "/closest")).second) {
            cuda::trace(bvh_.view(), rays_.as<Ray>(), hits_.as<Hit>(), n_, any_hit, kernel, stream_);
            GROVE_CUDA_CHECK(cudaStreamSynchronize(stream_));
        }
        // Gated: the stream waits behind the gate until the launch is enqueued, so e0, the trace and
        // e1 run back to back (a gate that opened by its timeout would have timed the host too).
        for (int attempt = 0;; ++attempt) {
            if (fresh) GROVE_CUDA_CHECK(cudaMemsetAsync(flush_.data(), fresh_byte_++, flush_.size(), stream_));
            {
                if (gated_) gate_->hold(stream_);
                struct Release {  // the gate opens at the end of this scope, on a throw too
                    cuda::StreamGate* g;
                    ~Release() {
                        if (g) g->release();
                    }
                } release{gated_ ? gate_.get() : nullptr};
                GROVE_CUDA_CHECK(cudaEventRecord(e0_, stream_));
                last_launch_ = cuda::trace(bvh_.view(), rays_.as<Ray>(), hits_.as<Hit>(), n_, any_hit, kernel, stream_);
                GROVE_CUDA_CHECK(cudaEventRecord(e1_, stream_));
            }
            GROVE_CUDA_CHECK(cudaEventSynchronize(e1_));
            if (!gated_ || !gate_->timed_out()) break;
            if (attempt == 2) throw Error("bench: the stream gate opened by its timeout three times in a row");
        }
        float ms = 0;
        GROVE_CUDA_CHECK(cudaEventElapsedTime(&ms, e0_, e1_));
        return ms;
    }
    std::string trace_timing() const override {
        return gated_ ? "CUDA events around the trace launch, enqueued behind a blocking kernel (the host's launch "
                        "overhead is not timed)"
                      : "CUDA events around the trace call (the host's launch overhead is timed too)";
    }
    HitSummary hit_summary() override {
        if (!n_) return {};
        const size_t bytes = sizeof(Hit) * static_cast<size_t>(n_);
        if (bytes > host_hits_bytes_) {
            if (host_hits_) GROVE_CUDA_CHECK(cudaFreeHost(host_hits_));
            host_hits_ = nullptr;
            host_hits_bytes_ = 0;
            GROVE_CUDA_CHECK(cudaMallocHost(&host_hits_, bytes));
            host_hits_bytes_ = bytes;
        }
        GROVE_CUDA_CHECK(cudaMemcpyAsync(host_hits_, generated_order_hits(), bytes, cudaMemcpyDeviceToHost, stream_));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(stream_));
        return summarize_hits(static_cast<const Hit*>(host_hits_), n_);
    }
    nlohmann::ordered_json launch_meta(const std::string& kernel) const override {
        nlohmann::ordered_json j = {{"kernel", last_launch_.kernel}, {"block_size", last_launch_.block_size},
                                    {"grid_size", last_launch_.grid_size}};
        if (last_launch_.registers > 0) {  // what limits occupancy
            j["blocks_per_sm"] = last_launch_.blocks_per_sm;
            j["registers"] = last_launch_.registers;
            j["local_bytes"] = last_launch_.local_bytes;
            if (last_launch_.min_blocks_bound > 0) j["min_blocks_bound"] = last_launch_.min_blocks_bound;
        }
        if (cuda::kernel_needs_cwbvh(kernel) && bvh_.has_cwbvh())  // the 8-wide tree (its collapse is not timed)
            j["cwbvh"] = {{"nodes", bvh_.wide_node_count}, {"depth", bvh_.wide_depth}, {"collapse_wall_ms", collapse_ms_}};
        if (cuda::kernel_needs_bvh4(kernel) && bvh_.has_bvh4())
            j["bvh4"] = {{"nodes", bvh_.quad_node_count}, {"depth", bvh_.quad_depth}};
        if (cuda::kernel_needs_mtbvh(kernel) && bvh_.has_mtbvh())  // threading is not timed
            j["mtbvh"] = {{"entries", bvh_.mt_entry_count}, {"octants", 8}, {"thread_wall_ms", thread_ms_}};
        return j;
    }

private:
    // Before the first reorder of a batch: keep it as generated in base_ (each reorder starts
    // from it) and grow the buffers, outside any timing.
    void keep_generated_batch() {
        if (reordered_) return;
        base_.reserve(sizeof(Ray) * std::max<int64_t>(1, n_));
        order_.reserve(sizeof(int32_t) * std::max<int64_t>(1, n_));
        if (n_) GROVE_CUDA_CHECK(cudaMemcpyAsync(base_.data(), rays_.data(), sizeof(Ray) * n_, cudaMemcpyDeviceToDevice, stream_));
        reordered_ = true;
    }
    // The hits in the order the rays were generated (put back on the device after a reorder).
    const void* generated_order_hits() {
        if (!reordered_) return hits_.data();
        unsorted_hits_.reserve(sizeof(Hit) * n_);
        cuda::unsort_hits(hits_.as<Hit>(), order_.as<int32_t>(), n_, unsorted_hits_.as<Hit>(), stream_);
        return unsorted_hits_.data();
    }

    bool gated_;
    std::unique_ptr<cuda::StreamGate> gate_;  // made after the device check
    std::set<std::string> warmed_;            // kernel/any-hit pairs launched once ungated
    cuda::DeviceInfo info_;
    double bandwidth_ = 0;
    cudaStream_t stream_{};
    cudaEvent_t e0_{}, e1_{};
    std::string mesh_key_;
    std::unique_ptr<cuda::DeviceMesh> mesh_;
    cuda::BuildWorkspace ws_;
    cuda::DeviceBvh bvh_;
    double collapse_ms_ = 0;
    double thread_ms_ = 0;  // attach_mtbvh, wall clock
    cuda::DeviceBuffer primary_, phits_, rays_, hits_, scratch_, flush_;
    cuda::DeviceBuffer base_, order_, sort_scratch_, unsorted_hits_;  // the reorders'
    bool reordered_ = false;
    int64_t n_ = 0;
    int fresh_byte_ = 0;
    cuda::TraceLaunch last_launch_;
    void* host_hits_ = nullptr;  // pinned, reused by hit_summary
    size_t host_hits_bytes_ = 0;
};

}  // namespace

std::unique_ptr<Backend> make_cuda_backend(bool gated) { return std::make_unique<CudaBackend>(gated); }

}  // namespace grove::bench
