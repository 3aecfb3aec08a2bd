// `grove bench`: the protocol, the CPU runs, the table and the results JSON.
#include "tools/bench.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <thread>

#include <fmt/core.h>

#include "grove/grove.hpp"
#include "tools/bench_backend.hpp"

namespace grove::bench {

HitSummary summarize_hits(const Hit* hits, int64_t n) {
    HitSummary s;
    s.rays = n;
    for (int64_t i = 0; i < n; ++i) {
        s.hit += hits[i].prim >= 0 ? 1 : 0;
        s.checksum ^= static_cast<uint32_t>(hits[i].prim);
        s.checksum *= 1099511628211ull;
    }
    return s;
}

Summary summarize(std::vector<double> v) {
    Summary s;
    s.samples = v;
    s.n = static_cast<int>(v.size());
    if (v.empty()) return s;
    std::sort(v.begin(), v.end());
    const int n = s.n;
    s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    const double half = 1.96 * std::sqrt(static_cast<double>(n));
    const int lo = static_cast<int>(std::floor((n - half) / 2.0));       // 1-based rank
    const int hi = static_cast<int>(std::ceil(1.0 + (n + half) / 2.0));  // 1-based rank
    if (lo >= 1 && hi <= n) {
        s.ci_low = v[lo - 1];
        s.ci_high = v[hi - 1];
    } else {
        // n <= 7: the ranks fall outside 1..n, so report the range and say so.
        s.ci_low = v.front();
        s.ci_high = v.back();
        s.ci_exact = false;
    }
    return s;
}

nlohmann::ordered_json to_json(const Summary& s) {
    return {{"median", s.median}, {"ci_low", s.ci_low}, {"ci_high", s.ci_high},
            {"n", s.n},           {"ci_exact", s.ci_exact}, {"samples", s.samples}};
}

namespace {

std::string run_command(const std::string& cmd) {
    std::string out;
    if (FILE* p = popen(cmd.c_str(), "r")) {
        char buf[256];
        while (fgets(buf, sizeof buf, p)) out += buf;
        pclose(p);
    }
    while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
    return out;
}

// The commit: $GROVE_COMMIT when set (scripts/gpu-check sets it from .grove-commit, written by
// scripts/device-prep here: the device's copy of the tree may carry a stale .git), else git's
// HEAD, else "unknown". $GROVE_DIRTY likewise.
std::string source_commit() {
    if (const char* e = std::getenv("GROVE_COMMIT"); e && *e) return e;
    const std::string g = run_command("git -C '" GROVE_SOURCE_DIR "' rev-parse HEAD 2>/dev/null");
    return g.size() == 40 ? g : "unknown";
}
bool source_dirty() {
    if (const char* e = std::getenv("GROVE_COMMIT"); e && *e) {
        const char* d = std::getenv("GROVE_DIRTY");
        return d && std::string(d) == "1";
    }
    if (run_command("git -C '" GROVE_SOURCE_DIR "' rev-parse HEAD 2>/dev/null").size() == 40)
        return !run_command("git -C '" GROVE_SOURCE_DIR "' status --porcelain -uno 2>/dev/null").empty();
    return false;
}

std::string utc_now() {
    const std::time_t t = std::time(nullptr);
    char buf[64];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
    return buf;
}

std::string cpu_model() {
    std::ifstream f("/proc/cpuinfo");
    std::string line;
    while (std::getline(f, line))
        if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
    return "unknown CPU";
}


// The CPU backend with the host timer (rays and BVH in host memory).
class CpuBackend final : public Backend {
public:
    std::string name() const override { return "cpu"; }
    std::string trace_timing() const override { return "wall clock around the trace call"; }
    nlohmann::ordered_json device_meta() const override {
        return {{"name", cpu_model()}, {"kind", "cpu"}, {"threads", std::thread::hardware_concurrency()}};
    }
    BuildResult build(const Scene& s, const BuildConfig& cfg) override {
        mesh_ = s.mesh.view();
        BuildStats st;
        bvh_ = build_bvh_cpu(mesh_, cfg, &st);
        bvh4_.nodes.clear();
        mt_.nodes.clear();
        keys_.slots.clear();
        return {st.stages_ms, st.total_ms, st.bvh};
    }
    std::vector<std::string> kernels() const override { return kernel_names(Device::cpu); }
    nlohmann::ordered_json launch_meta(const std::string& kernel) const override {
        nlohmann::ordered_json j = nlohmann::ordered_json::object();
        const CpuKernel k = parse_cpu_kernel(kernel);
        if ((k == CpuKernel::ylitie_cwbvh || k == CpuKernel::ylitie_cwbvh_nearest) && !bvh_.wide.nodes.empty())
            j["cwbvh"] = {{"nodes", bvh_.wide.nodes.size()}, {"depth", bvh_.wide.depth}, {"collapse_wall_ms", collapse_ms_}};
        return j;
    }
    void prepare_rays(const Scene& s, const CameraFrame& cam, RayType type, uint32_t view_index, int samples) override {
        primary_ = generate_primary_rays(cam);
        std::vector<Hit> hits(primary_.size());
        trace_cpu(bvh_.view(), primary_.data(), hits.data(), static_cast<int64_t>(hits.size()), false);
        if (type == RayType::primary) {
            rays_ = primary_;
        } else {
            SecondaryParams p = secondary_params(s, type, view_index);
            p.samples = samples;
            rays_ = generate_secondary_rays(mesh_, primary_, hits, p);
        }
        hits_.assign(rays_.size(), Hit{});
        base_.clear();
        order_.clear();
    }
    double sort_rays(const Aabb& box) override {
        if (base_.empty()) base_ = rays_;
        order_.resize(base_.size());
        const auto t0 = std::chrono::steady_clock::now();
        grove::sort_rays(base_.data(), static_cast<int64_t>(base_.size()), box, rays_.data(), order_.data());
        return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
    void tile_rays(int width, int height) override {
        if (base_.empty()) base_ = rays_;
        order_ = tile_order(width, height);
        if (order_.size() != base_.size()) throw Error("tile_rays: the batch is not one ray per pixel");
        gather_rays(base_.data(), order_.data(), static_cast<int64_t>(base_.size()), rays_.data());
    }
    double trace_ms(const std::string& kernel, bool any_hit, bool /*fresh*/) override {
        const CpuKernel k = parse_cpu_kernel(kernel);
        if (k == CpuKernel::stack_bvh4 && bvh4_.nodes.empty()) bvh4_ = collapse_bvh4(bvh_.view());  // untimed
        if (k == CpuKernel::stackless_hachisuka && mt_.nodes.empty()) mt_ = thread_mtbvh(bvh_.view());  // untimed
        if (uses_backtrack_keys(k) && keys_.slots.empty()) keys_ = build_backtrack_keys(bvh_.view());
        if ((k == CpuKernel::ylitie_cwbvh || k == CpuKernel::ylitie_cwbvh_nearest) && bvh_.wide.nodes.empty()) {  // untimed
            const auto c0 = std::chrono::steady_clock::now();
            attach_cwbvh(bvh_);
            collapse_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - c0).count();
        }
        BvhView v = bvh_.view();
        if (uses_backtrack_keys(k)) v.keys = keys_.view();
        if (k == CpuKernel::stack_bvh4) v.quad = bvh4_.view();
        if (k == CpuKernel::stackless_hachisuka) v.mt = mt_.view();
        const auto t0 = std::chrono::steady_clock::now();
        trace_cpu(v, rays_.data(), hits_.data(), static_cast<int64_t>(rays_.size()), any_hit, k);
        return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
    HitSummary hit_summary() override {
        const int64_t n = static_cast<int64_t>(hits_.size());
        if (order_.empty()) return summarize_hits(hits_.data(), n);
        std::vector<Hit> h(hits_.size());
        unsort_hits(hits_.data(), order_.data(), n, h.data());
        return summarize_hits(h.data(), n);
    }

private:
    MeshView mesh_;
    HostBvh bvh_;
    HostBvh4 bvh4_;
    HostMtbvh mt_;            // stackless_hachisuka's threaded trees, on first use (untimed)
    HostBacktrackKeys keys_;  // stackless_binder's table, built on first use (untimed)
    double collapse_ms_ = 0;
    std::vector<Ray> primary_, rays_, base_;  // base_: the generated order, once sorted
    std::vector<int32_t> order_;
    std::vector<Hit> hits_;
};

void progress(const std::string& msg) { fmt::print(stderr, "[bench] {}\n", msg); }

// The tree options every build and trace of a run shares.
BuildConfig tree_config(const Options& opt, const std::string& builder) {
    BuildConfig cfg;
    cfg.builder = parse_builder(builder);
    cfg.max_leaf_size = opt.leaf_size;
    cfg.sbvh_alpha = opt.sbvh_alpha;
    cfg.sbvh_budget = opt.sbvh_budget;
    return cfg;
}

// What a build or trace record says of its tree beyond the builder: the PLOC radius (clustering
// builders), the leaf size, the SBVH's parameters.
void add_tree_fields(nlohmann::ordered_json& rec, const BuildConfig& cfg) {
    if (is_clustering_builder(cfg.builder)) rec["ploc_radius"] = cfg.ploc_radius;
    rec["leaf_size"] = cfg.max_leaf_size;
    if (cfg.builder == Builder::sbvh) {
        rec["sbvh_alpha"] = cfg.sbvh_alpha;
        rec["sbvh_budget"] = cfg.sbvh_budget;
    }
}

// The build configurations a run measures, in order: every builder x variant x key width x block
// count x PLOC radius, where each axis applies (variants: the LBVH's; key widths and block counts:
// the GPU-capable builders'; radii: PLOC's and H-PLOC's). The CPU-only builders are not timed on
// the GPU.
std::vector<BuildConfig> build_configs(const Options& opt, bool gpu) {
    const std::vector<int> blocks = opt.block_counts.empty() ? std::vector<int>{0} : opt.block_counts;
    std::vector<BuildConfig> out;
    for (const auto& b : opt.builders)
        for (const auto& v : opt.variants)
            for (int bits : opt.key_bits)
                for (int nb : blocks)
                    for (int radius : opt.ploc_radii) {
                        BuildConfig cfg = tree_config(opt, b);
                        cfg.variant = parse_variant(v);
                        cfg.morton_bits = bits;
                        cfg.block_count = nb;
                        cfg.ploc_radius = radius;
                        const bool cpu_only = is_cpu_builder(cfg.builder);
                        if (cpu_only && gpu) continue;
                        if (cfg.builder != Builder::lbvh && v != opt.variants.front()) continue;
                        if (cpu_only && (bits != opt.key_bits.front() || nb != blocks.front())) continue;
                        if (!is_clustering_builder(cfg.builder) && radius != opt.ploc_radii.front()) continue;
                        out.push_back(cfg);
                    }
    return out;
}

}  // namespace

void write_json_file(const std::string& path, const nlohmann::ordered_json& j) {
    const std::string tmp = path + ".tmp";
    {
        std::ofstream f(tmp);
        if (!f) throw Error(path + ": cannot open for writing");
        f << j.dump(1) << "\n";
        if (!f) throw Error(path + ": write failed");
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) throw Error(path + ": cannot replace it with " + tmp);
}

nlohmann::ordered_json run(const Options& opt_in, const RecordSink& after_record) {
    Options opt = opt_in;
    const Device dev = parse_device(opt.device);
    std::unique_ptr<Backend> be =
        dev == Device::cuda ? make_cuda_backend(!opt.ungated) : std::make_unique<CpuBackend>();
    const bool gpu = dev == Device::cuda;
    if (opt.warmup < 0) opt.warmup = gpu ? 2 : 1;
    if (opt.repeat < 0) opt.repeat = gpu ? 50 : 5;
    if (opt.repeat < 1) throw Error("--repeat must be at least 1");
    if (opt.scenes.empty()) opt.scenes = {default_scene_spec()};
    if (opt.kernels.size() == 1 && opt.kernels[0] == "all") opt.kernels = be->kernels();
    if (opt.kernels.empty()) opt.kernels = {be->kernels().front()};

    nlohmann::ordered_json out;
    out["schema"] = "grove-results";
    out["schema_version"] = 1;
    out["meta"] = {{"tool", "grove"},
                   {"tool_version", version()},
                   {"commit", source_commit()},
                   {"dirty", source_dirty()},
                   {"date", utc_now()},
                   {"host", run_command("hostname")},
                   {"backend", be->name()},
                   {"device", be->device_meta()},
                   {"protocol",
                    {{"warmup", opt.warmup},
                     {"repeat", opt.repeat},
                     {"statistic", "median, 95% CI by order statistics (Le Boudec)"},
                     {"trace_timing", be->trace_timing()}}},
                   {"complete", false}};
    out["build"] = nlohmann::ordered_json::array();
    out["trace"] = nlohmann::ordered_json::array();
    const auto record_done = [&] {
        if (after_record) after_record(out);
        if (!opt.json_path.empty()) write_json_file(opt.json_path, out);
    };

    const std::vector<BuildConfig> builds = opt.trace_only ? std::vector<BuildConfig>{} : build_configs(opt, gpu);
    for (const std::string& spec : opt.scenes) {
        progress("loading " + spec);
        const Scene s = load_scene(spec);
        const int64_t tris = s.mesh.triangle_count();
        for (const BuildConfig& cfg : builds) {
            const std::string b = to_string(cfg.builder), v = to_string(cfg.variant);
            const bool clustering = is_clustering_builder(cfg.builder);
            progress(fmt::format("{}: build {} {} {}-bit blocks={}{} ({}+{} runs)", s.name, b, v, cfg.morton_bits,
                                 cfg.block_count, clustering ? fmt::format(" radius={}", cfg.ploc_radius) : "",
                                 opt.warmup, opt.repeat));
            std::vector<std::vector<double>> stage_samples;
            std::vector<std::string> stage_names;
            std::vector<double> totals;
            BvhStats bs;
            for (int r = 0; r < opt.warmup + opt.repeat; ++r) {
                const BuildResult br = be->build(s, cfg);
                if (r < opt.warmup) continue;
                if (stage_names.empty())
                    for (const auto& st : br.stages_ms) stage_names.push_back(st.first);
                stage_samples.resize(stage_names.size());
                for (size_t k = 0; k < br.stages_ms.size(); ++k) stage_samples[k].push_back(br.stages_ms[k].second);
                totals.push_back(br.total_ms);
                bs = br.bvh;
            }
            nlohmann::ordered_json stages = nlohmann::ordered_json::object();
            for (size_t k = 0; k < stage_names.size(); ++k)
                stages[stage_names[k]] = to_json(summarize(stage_samples[k]));
            const Summary tot = summarize(totals);
            out["build"].push_back({{"scene", s.name},
                                    {"triangles", tris},
                                    {"builder", b},
                                    {"variant", cfg.builder == Builder::lbvh ? v : ""},
                                    {"key_bits", cfg.morton_bits},
                                    {"block_count", cfg.block_count},
                                    {"stages_ms", stages},
                                    {"total_ms", to_json(tot)},
                                    {"mtris_per_s", tot.median > 0 ? tris / tot.median / 1e3 : 0.0},
                                    {"sah_cost", bs.sah_cost},
                                    {"depth", bs.depth}});
            add_tree_fields(out["build"].back(), cfg);
            record_done();
        }
        if (opt.build_only) continue;

        // Traversal on each builder's tree (SAH trees come from the CPU); all views summed.
        for (const auto& trace_builder : opt.builders) {
            BuildConfig cfg = tree_config(opt, trace_builder);
            cfg.ploc_radius = opt.ploc_radii.front();
            be->build(s, cfg);
            const int w = opt.width ? opt.width : (gpu ? s.width : 256);
            const int h = opt.height ? opt.height : (gpu ? s.height : 192);
            const int nviews = opt.max_views > 0 ? std::min<int>(opt.max_views, static_cast<int>(s.views.size()))
                                                 : static_cast<int>(s.views.size());
            const Aabb scene_box = mesh_bounds(s.mesh.view());
            std::vector<std::string> view_names;
            for (int v = 0; v < nviews; ++v) view_names.push_back(s.views[v].name);
            for (const auto& rt : opt.ray_types) {
                const RayType type = parse_ray_type(rt);
                const bool any_hit = type == RayType::ao;
                for (const auto& kernel : opt.kernels)
                    for (const auto& mode : opt.modes)
                        for (const auto& order : opt.ray_orders) {
                            if (mode != "same" && mode != "fresh")
                                throw Error("unknown mode '" + mode + "' (same or fresh)");
                            if (order != "unsorted" && order != "sorted" && order != "tiled")
                                throw Error("unknown ray order '" + order + "' (unsorted, sorted or tiled)");
                            const bool sorted = order == "sorted", tiled = order == "tiled";
                            if (tiled && type != RayType::primary) continue;  // tiles order pixels: primary rays only
                            progress(fmt::format("{}: trace {} {} {}{} ({} views, {}x{})", s.name, rt, kernel, mode,
                                                 order == "unsorted" ? "" : " " + order, nviews, w, h));
                            std::vector<double> total_ms(opt.repeat, 0.0), sort_ms(opt.repeat, 0.0);
                            int64_t rays = 0, hit = 0;
                            uint64_t checksum = 1469598103934665603ull;
                            for (int v = 0; v < nviews; ++v) {
                                const CameraFrame cam = make_camera(s.views[v], w, h, s.near_t, s.far_t);
                                be->prepare_rays(s, cam, type, static_cast<uint32_t>(v), opt.samples);
                                if (tiled) be->tile_rays(w, h);
                                if (sorted) {
                                    for (int r = 0; r < opt.warmup; ++r) be->sort_rays(scene_box);
                                    for (int r = 0; r < opt.repeat; ++r) sort_ms[r] += be->sort_rays(scene_box);
                                }
                                for (int r = 0; r < opt.warmup; ++r) be->trace_ms(kernel, any_hit, mode == "fresh");
                                for (int r = 0; r < opt.repeat; ++r)
                                    total_ms[r] += be->trace_ms(kernel, any_hit, mode == "fresh");
                                const HitSummary hs = be->hit_summary();
                                rays += hs.rays;
                                hit += hs.hit;
                                checksum = checksum * 31 + hs.checksum;
                            }
                            std::vector<double> mrays;
                            for (double ms : total_ms) mrays.push_back(ms > 0 ? rays / ms / 1e3 : 0.0);
                            nlohmann::ordered_json rec = {
                                {"scene", s.name},
                                {"views", view_names},
                                {"kernel", kernel},
                                {"ray_type", rt},
                                {"mode", mode},
                                {"ray_order", order},
                                {"rays", rays},
                                {"width", w},
                                {"height", h},
                                {"samples", opt.samples},
                                {"builder", to_string(cfg.builder)},
                                {"launch", be->launch_meta(kernel)},
                                {"ms", to_json(summarize(total_ms))},
                                {"mrays_per_s", to_json(summarize(mrays))},
                                {"hit_fraction", rays ? static_cast<double>(hit) / rays : 0.0},
                                {"checksum", fmt::format("{:016x}", checksum)}};
                            if (sorted) rec["sort_ms"] = to_json(summarize(sort_ms));
                            add_tree_fields(rec, cfg);
                            out["trace"].push_back(rec);
                            record_done();
                        }
        }
        }
    }
    out["meta"]["complete"] = true;
    if (!opt.json_path.empty()) {
        write_json_file(opt.json_path, out);
        progress("wrote " + opt.json_path);
    }
    return out;
}

void print_table(const nlohmann::ordered_json& r) {
    const auto& d = r["meta"]["device"];
    fmt::print("grove bench on {} ({})\n", d.value("name", "?"), r["meta"].value("backend", "?"));
    // PLOC's and H-PLOC's radius beside the builder ("hploc/16").
    auto builder_of = [](const nlohmann::ordered_json& rec) {
        const std::string b = rec["builder"].get<std::string>();
        return rec.contains("ploc_radius") ? fmt::format("{}/{}", b, rec["ploc_radius"].get<int>()) : b;
    };
    if (!r["build"].empty()) {
        fmt::print("\n{:<22} {:>10} {:<8} {:<8} {:>4} {:>6} {:>10} {:>10} {:>9}   stages (median ms)\n", "scene", "tris",
                   "builder", "variant", "bits", "blocks", "total ms", "Mtri/s", "SAH");
        for (const auto& b : r["build"]) {
            std::string stages;
            for (const auto& [k, v] : b["stages_ms"].items()) stages += fmt::format(" {}={:.3f}", k, v["median"].get<double>());
            fmt::print("{:<22} {:>10} {:<8} {:<8} {:>4} {:>6} {:>10.3f} {:>10.1f} {:>9.2f}  {}\n",
                       b["scene"].get<std::string>(), b["triangles"].get<int64_t>(), builder_of(b),
                       b["variant"].get<std::string>(), b["key_bits"].get<int>(), b["block_count"].get<int>(),
                       b["total_ms"]["median"].get<double>(), b["mtris_per_s"].get<double>(),
                       b["sah_cost"].get<double>(), stages);
        }
    }
    if (!r["trace"].empty()) {
        fmt::print("\n{:<22} {:<8} {:<5} {:<22} {:<6} {:<8} {:>11} {:>10} {:>21} {:>6}\n", "scene", "rays", "tree",
                   "kernel", "mode", "order", "count", "Mrays/s", "95% CI", "hit");
        for (const auto& t : r["trace"]) {
            const auto& m = t["mrays_per_s"];
            fmt::print("{:<22} {:<8} {:<5} {:<22} {:<6} {:<8} {:>11} {:>10.1f} {:>21} {:>6.3f}\n",
                       t["scene"].get<std::string>(), t["ray_type"].get<std::string>(), builder_of(t),
                       t["kernel"].get<std::string>(), t["mode"].get<std::string>(), t.value("ray_order", "unsorted"),
                       t["rays"].get<int64_t>(), m["median"].get<double>(),
                       fmt::format("[{:.1f}, {:.1f}]", m["ci_low"].get<double>(), m["ci_high"].get<double>()),
                       t["hit_fraction"].get<double>());
        }
    }
}

}  // namespace grove::bench
