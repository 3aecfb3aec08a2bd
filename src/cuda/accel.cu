// grove::Accel on the GPU: the mesh and tree stay on the device; rays travel per call.
#include <mutex>

#include "grove/cuda.hpp"
#include "grove/error.hpp"
#include "src/cpu/accel_impl.hpp"

namespace grove {
namespace {

struct CudaAccel final : Accel::Impl {
    cuda::DeviceMesh mesh;
    mutable cuda::DeviceBvh bvh;
    mutable cuda::DeviceBuffer rays, hits;
    mutable std::mutex wide_mutex;  // the other trees are attached on first use of a kernel that needs one

    CudaAccel(const Mesh& m, const BuildConfig& cfg) : mesh(m.view()) {
        if (is_cpu_builder(cfg.builder)) {
            // SAH and SBVH are CPU builders: build there, then upload.
            HostBvh h = build_bvh_cpu(m.view(), cfg, &stats);
            bvh.upload(h);
        } else {
            cuda::BuildWorkspace ws;
            stats = cuda::build_lbvh(mesh.view(), cfg, ws, bvh);
        }
    }
    HostBvh host_bvh() const override { return bvh.download(); }
    void trace(const Ray* r, Hit* h, int64_t n, bool any_hit, const std::string& kernel) const override {
        if (n <= 0) return;
        rays.reserve(sizeof(Ray) * n);
        hits.reserve(sizeof(Hit) * n);
        {
            std::lock_guard<std::mutex> lock(wide_mutex);
            cuda::attach_for_kernel(bvh, kernel);
        }
        GROVE_CUDA_CHECK(cudaMemcpy(rays.data(), r, sizeof(Ray) * n, cudaMemcpyHostToDevice));
        cuda::trace(bvh.view(), rays.as<Ray>(), hits.as<Hit>(), n, any_hit, kernel);
        GROVE_CUDA_CHECK(cudaMemcpy(h, hits.data(), sizeof(Hit) * n, cudaMemcpyDeviceToHost));
    }
};

}  // namespace

std::unique_ptr<Accel::Impl> make_cuda_accel(const Mesh& mesh, const BuildConfig& cfg) {
    if (!cuda::device_present()) throw Error("no CUDA device is present (use --device cpu)");
    return std::make_unique<CudaAccel>(mesh, cfg);
}
bool cuda_backend_available() { return cuda::device_present(); }
std::vector<std::string> cuda_kernel_names() { return cuda::kernel_names(); }

}  // namespace grove
