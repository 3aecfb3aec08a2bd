// The high-level API: build an acceleration structure on a device and trace host rays.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "grove/bvh.hpp"
#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "grove/mesh.hpp"
#include "grove/rays.hpp"
#include "grove/scene.hpp"
#include "grove/types.hpp"

namespace grove {

enum class Device { cpu, cuda };
const char* to_string(Device d);
Device parse_device(const std::string& s);  // "cpu", "cuda" or "auto"
bool cuda_available();                      // built with CUDA and a GPU is present
Device default_device();                    // cuda when available, else cpu
std::string version();

// Names of the traversal kernels each device offers; the first is the default.
std::vector<std::string> kernel_names(Device d);

class Accel {
public:
    Accel(const Mesh& mesh, const BuildConfig& cfg = {}, Device device = Device::cpu);
    ~Accel();
    Accel(Accel&&) noexcept;
    Accel& operator=(Accel&&) noexcept;

    Device device() const;
    const BuildStats& stats() const;
    HostBvh host_bvh() const;  // a copy of the tree (downloaded from the GPU if needed)

    // Closest hit, or any hit when any_hit. kernel "" picks the device's default.
    void trace(const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel = "") const;
    std::vector<Hit> trace(const std::vector<Ray>& rays, bool any_hit, const std::string& kernel = "") const;

    struct Impl;

private:
    std::unique_ptr<Impl> impl_;
};

// Renders a view: primary shading (grey by facing ratio) or ambient occlusion (samples per
// pixel, the scene's ao_radius), as an 8-bit grey image.
enum class RenderMode { primary, ao };
RenderMode parse_render_mode(const std::string& s);
std::vector<uint8_t> render(const Scene& scene, const Accel& accel, int view, RenderMode mode, int width,
                            int height, int ao_samples = 32, const std::string& kernel = "");

// The secondary-ray parameters of a scene (offset 1e-4 * diagonal, AO radius).
SecondaryParams secondary_params(const Scene& scene, RayType type, uint32_t view_index);

}  // namespace grove
