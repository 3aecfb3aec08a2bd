// grove_agree: the full-size agreement check on the CPU. Every CPU traversal kernel against the
// stack kernel, ray for ray, at a scene's own resolution and sample count (the GPU test's
// CudaTrace.StandardScenesAtTheirViews, without a GPU): closest hits must have the same
// distance (ties: either triangle), any hits the same verdict. The first differing ray of each
// kernel is traced by brute force too, to say which side is right. Exit status 1 on any
// difference. A full-size view is 25M secondary rays per ray type: minutes on two cores.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "grove/grove.hpp"

using namespace grove;

namespace {

bool same_closest(const Hit& a, const Hit& b, float tol) {
    if (a.prim < 0 || b.prim < 0) return a.prim == b.prim;
    return std::fabs(a.t - b.t) <= tol * std::max(1.0f, std::fabs(a.t));
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"grove_agree: every CPU kernel against the stack kernel, ray for ray, at full size"};
    std::string scene = "conference", builder = "lbvh";
    std::vector<std::string> views, ray_types = {"primary", "ao", "diffuse"};
    int width = 1024, height = 768, spp = 32;
    float tol = 1e-5f;
    app.add_option("scene", scene, "standard scene, file or generator spec");
    app.add_option("--builder", builder, "lbvh, sah or sbvh");
    std::string ref_builder;
    app.add_option("--ref-builder", ref_builder,
                   "the reference: the stack kernel on this builder's tree (default: on --builder's tree); "
                   "the stack kernel on --builder's tree is then checked too");
    app.add_option("--view", views, "view names (default: all)");
    app.add_option("--rays", ray_types, "primary, ao, diffuse")->delimiter(',');
    app.add_option("--width", width);
    app.add_option("--height", height);
    app.add_option("--spp", spp, "secondary rays per primary hit");
    app.add_option("--tie-tolerance", tol, "relative distance within which two triangles tie");
    CLI11_PARSE(app, argc, argv);
    try {
        const Scene s = load_scene(scene);
        BuildConfig cfg;
        cfg.builder = parse_builder(builder);
        HostBvh b = build_bvh_cpu(s.mesh.view(), cfg);
        attach_cwbvh(b);
        HostBvh rb;
        if (!ref_builder.empty()) {
            BuildConfig rc;
            rc.builder = parse_builder(ref_builder);
            rb = build_bvh_cpu(s.mesh.view(), rc);
        }
        const HostBvh& refb = ref_builder.empty() ? b : rb;
        int64_t total_bad = 0;
        for (size_t v = 0; v < s.views.size(); ++v) {
            if (!views.empty() && std::find(views.begin(), views.end(), s.views[v].name) == views.end()) continue;
            const auto primary = generate_primary_rays(make_camera(s.views[v], width, height, s.near_t, s.far_t));
            std::vector<Hit> ph(primary.size());
            trace_cpu(refb.view(), primary.data(), ph.data(), static_cast<int64_t>(ph.size()), false);
            for (const auto& rt : ray_types) {
                const RayType type = parse_ray_type(rt);
                std::vector<Ray> rays = primary;
                if (type != RayType::primary) {
                    SecondaryParams p = secondary_params(s, type, static_cast<uint32_t>(v));
                    p.samples = spp;
                    rays = generate_secondary_rays(s.mesh.view(), primary, ph, p);
                }
                const int64_t n = static_cast<int64_t>(rays.size());
                std::vector<Hit> ref(n), got(n);
                trace_cpu(refb.view(), rays.data(), ref.data(), n, false, CpuKernel::stack);
                std::vector<CpuKernel> kernels = {CpuKernel::stackless,           CpuKernel::stackless_afra,
                                                  CpuKernel::stackless_binder,    CpuKernel::stackless_binder_aila,
                                                  CpuKernel::stack_bvh4,          CpuKernel::ylitie_cwbvh,
                                                  CpuKernel::ylitie_cwbvh_nearest};
                if (!ref_builder.empty()) kernels.insert(kernels.begin(), CpuKernel::stack);
                for (CpuKernel k : kernels) {
                    for (bool any_hit : {false, true}) {
                        trace_cpu(b.view(), rays.data(), got.data(), n, any_hit, k);
                        int64_t bad = 0, first = -1;
                        for (int64_t i = 0; i < n; ++i) {
                            const bool differs = any_hit ? (ref[i].prim >= 0) != (got[i].prim >= 0)
                                                         : !same_closest(ref[i], got[i], tol);
                            if (differs && bad++ == 0) first = i;
                        }
                        total_bad += bad;
                        std::printf("%s/%s/%s %-22s %-7s %lld of %lld rays differ", s.name.c_str(),
                                    s.views[v].name.c_str(), rt.c_str(), to_string(k), any_hit ? "any" : "closest",
                                    static_cast<long long>(bad), static_cast<long long>(n));
                        if (first >= 0) {
                            Hit bf;
                            trace_brute_force(s.mesh.view(), &rays[first], &bf, 1, false);
                            std::printf(" (ray %lld: stack t=%.9g prim %d, %s t=%.9g prim %d, brute force t=%.9g prim %d)",
                                        static_cast<long long>(first), ref[first].t, ref[first].prim, to_string(k),
                                        got[first].t, got[first].prim, bf.t, bf.prim);
                        }
                        std::printf("\n");
                        std::fflush(stdout);
                    }
                }
            }
        }
        std::printf("%s\n", total_bad ? "DIFFERENCES FOUND" : "all kernels agree");
        return total_bad ? 1 : 0;
    } catch (const Error& e) {
        std::fprintf(stderr, "grove_agree: %s\n", e.what());
        return 2;
    }
}
