// Stand-ins when grove is built without the CUDA backend.
#include "grove/error.hpp"
#include "src/cpu/accel_impl.hpp"

namespace grove {

std::unique_ptr<Accel::Impl> make_cuda_accel(const Mesh&, const BuildConfig&) {
    throw Error("grove was built without the CUDA backend (configure with nvcc available and GROVE_CUDA=ON)");
}
bool cuda_backend_available() { return false; }
std::vector<std::string> cuda_kernel_names() { return {}; }

}  // namespace grove
