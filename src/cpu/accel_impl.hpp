// The backend seam behind grove::Accel: the CPU implementation lives in api.cpp, the CUDA one
// in src/cuda/accel.cu (or no_cuda.cpp, which refuses).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "grove/grove.hpp"

namespace grove {

struct Accel::Impl {
    Device device = Device::cpu;
    BuildStats stats;
    virtual ~Impl() = default;
    virtual HostBvh host_bvh() const = 0;
    virtual void trace(const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel) const = 0;
};

std::unique_ptr<Accel::Impl> make_cuda_accel(const Mesh& mesh, const BuildConfig& cfg);
bool cuda_backend_available();
std::vector<std::string> cuda_kernel_names();

}  // namespace grove
