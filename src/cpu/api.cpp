// grove::Accel, rendering and small API helpers.
#include <algorithm>
#include <cmath>
#include <mutex>

#include "grove/grove.hpp"
#include "src/core/math.hpp"
#include "src/cpu/accel_impl.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {

std::string version() { return "0.1.0"; }

const char* to_string(Device d) { return d == Device::cuda ? "cuda" : "cpu"; }
Device parse_device(const std::string& s) {
    if (s == "cpu") return Device::cpu;
    if (s == "cuda" || s == "gpu") return Device::cuda;
    if (s == "auto") return default_device();
    throw Error("unknown device '" + s + "' (expected cpu, cuda or auto)");
}
bool cuda_available() { return cuda_backend_available(); }
Device default_device() { return cuda_available() ? Device::cuda : Device::cpu; }

std::vector<std::string> kernel_names(Device d) {
    if (d == Device::cuda) return cuda_kernel_names();
    return {"stack_bvh4",
            "stack",
            "stackless_hapala",
            "stackless_afra",
            "stackless_binder",
            "ylitie_cwbvh",
            "ylitie_cwbvh_nearest",
            "gunther_packet",
            "stackless_binder_packet",
            "stackless_binder_aila",
            "stackless_hachisuka"};
}

namespace {

struct CpuAccel final : Accel::Impl {
    HostBvh bvh;
    mutable std::once_flag bvh4_once;
    mutable HostBvh4 bvh4;  // collapsed on first use of stack_bvh4
    mutable std::once_flag wide_once;
    mutable HostCwbvh wide;  // collapsed on first use of ylitie_cwbvh
    mutable std::once_flag mt_once;
    mutable HostMtbvh mt;  // threaded on first use of stackless_hachisuka
    mutable std::once_flag keys_once;
    mutable HostBacktrackKeys keys;  // built on first use of stackless_binder
    HostBvh host_bvh() const override { return bvh; }
    void trace(const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel) const override {
        const CpuKernel k = kernel.empty() ? default_cpu_kernel : parse_cpu_kernel(kernel);
        BvhView v = bvh.view();
        if (k == CpuKernel::stack_bvh4) {
            std::call_once(bvh4_once, [&] { bvh4 = collapse_bvh4(v); });
            v.quad = bvh4.view();
        }
        if (k == CpuKernel::ylitie_cwbvh || k == CpuKernel::ylitie_cwbvh_nearest) {
            std::call_once(wide_once, [&] { wide = collapse_cwbvh(v); });
            v.wide = wide.view();
        }
        if (k == CpuKernel::stackless_hachisuka) {
            std::call_once(mt_once, [&] { mt = thread_mtbvh(v); });
            v.mt = mt.view();
        }
        if (uses_backtrack_keys(k)) {
            std::call_once(keys_once, [&] { keys = build_backtrack_keys(v); });
            v.keys = keys.view();
        }
        trace_cpu(v, rays, hits, n, any_hit, k);
    }
};

}  // namespace

Accel::Accel(const Mesh& mesh, const BuildConfig& cfg, Device device) {
    if (device == Device::cuda) {
        impl_ = make_cuda_accel(mesh, cfg);
    } else {
        auto a = std::make_unique<CpuAccel>();
        a->bvh = build_bvh_cpu(mesh.view(), cfg, &a->stats);
        impl_ = std::move(a);
    }
    impl_->device = device;
}
Accel::~Accel() = default;
Accel::Accel(Accel&&) noexcept = default;
Accel& Accel::operator=(Accel&&) noexcept = default;
Device Accel::device() const { return impl_->device; }
const BuildStats& Accel::stats() const { return impl_->stats; }
HostBvh Accel::host_bvh() const { return impl_->host_bvh(); }
void Accel::trace(const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel) const {
    validate_rays(rays, n);
    impl_->trace(rays, hits, n, any_hit, kernel);
}
std::vector<Hit> Accel::trace(const std::vector<Ray>& rays, bool any_hit, const std::string& kernel) const {
    std::vector<Hit> hits(rays.size());
    trace(rays.data(), hits.data(), static_cast<int64_t>(rays.size()), any_hit, kernel);
    return hits;
}

SecondaryParams secondary_params(const Scene& scene, RayType type, uint32_t view_index) {
    SecondaryParams p;
    p.samples = 32;
    p.offset = 1e-4f * scene.diagonal;
    p.tmax = type == RayType::ao ? scene.ao_radius : INFINITY;
    p.seed = view_index;
    return p;
}

RenderMode parse_render_mode(const std::string& s) {
    if (s == "primary") return RenderMode::primary;
    if (s == "ao") return RenderMode::ao;
    throw Error("unknown render mode '" + s + "' (expected primary or ao)");
}

std::vector<uint8_t> render(const Scene& scene, const Accel& accel, int view, RenderMode mode, int width, int height,
                            int ao_samples, const std::string& kernel) {
    if (view < 0 || view >= static_cast<int>(scene.views.size()))
        throw Error("view " + std::to_string(view) + " out of range: scene '" + scene.name + "' has " +
                    std::to_string(scene.views.size()) + " views");
    const CameraFrame cam = make_camera(scene.views[view], width, height, scene.near_t, scene.far_t);
    const std::vector<Ray> rays = generate_primary_rays(cam);
    const std::vector<Hit> hits = accel.trace(rays, false, kernel);
    std::vector<uint8_t> img(static_cast<size_t>(width) * height, 0);
    const MeshView m = scene.mesh.view();
    auto background = [&](int64_t p) {
        const float t = static_cast<float>(p / width) / static_cast<float>(height);
        return static_cast<uint8_t>(40 + 40 * t);
    };
    if (mode == RenderMode::primary) {
        cpu::for_each_index(static_cast<int64_t>(hits.size()), [&](int64_t p) {
            if (hits[p].prim < 0) { img[p] = background(p); return; }
            const uint32_t* ix = m.indices + 3 * static_cast<int64_t>(hits[p].prim);
            const Vec3 a = m.vertices[ix[0]], b = m.vertices[ix[1]], c = m.vertices[ix[2]];
            Vec3 n = cross(b - a, c - a);
            const float len = length(n);
            const float f = len > 0 ? std::fabs(dot(n, rays[p].dir)) / len : 0.0f;
            img[p] = static_cast<uint8_t>(std::clamp(30.0f + 225.0f * f, 0.0f, 255.0f));
        });
        return img;
    }
    SecondaryParams sp = secondary_params(scene, RayType::ao, static_cast<uint32_t>(view));
    sp.samples = ao_samples;
    std::vector<int32_t> src;
    const std::vector<Ray> ao = generate_secondary_rays(m, rays, hits, sp, &src);
    const std::vector<Hit> occ = accel.trace(ao, true, kernel);
    cpu::for_each_index(static_cast<int64_t>(hits.size()), [&](int64_t p) {
        if (hits[p].prim < 0) img[p] = background(p);
    });
    cpu::for_each_index(static_cast<int64_t>(src.size()), [&](int64_t k) {
        int open = 0;
        for (int s = 0; s < ao_samples; ++s) open += occ[k * ao_samples + s].prim < 0 ? 1 : 0;
        const float f = static_cast<float>(open) / static_cast<float>(ao_samples);
        img[src[k]] = static_cast<uint8_t>(std::clamp(255.0f * std::pow(f, 0.8f), 0.0f, 255.0f));
    });
    return img;
}

}  // namespace grove
