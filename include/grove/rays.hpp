// Camera and ray batches: primary rays per view, and ambient-occlusion / diffuse rays from
// primary hits, generated the same way (bit for bit) on every backend.
#pragma once
#include <cstdint>
#include <vector>

#include "grove/mesh.hpp"
#include "grove/types.hpp"

namespace grove {

struct View;

// Plain data for primary-ray generation; see ../shared/scenes/README.md for the convention.
struct CameraFrame {
    Vec3 eye;
    Vec3 x, y, z;      // right, up, backwards (the camera looks along -z)
    float sx_scale;    // tan(fov/2) * W / H
    float sy_scale;    // tan(fov/2)
    int32_t width, height;
    float tmin, tmax;  // the scene's near and far
};

CameraFrame make_camera(const View& view, int width, int height, float near_t, float far_t);

// Parameters of the secondary rays spawned at primary hits.
struct SecondaryParams {
    int32_t samples = 32;       // rays per primary hit
    float offset = 0;           // along the facing geometric normal: 1e-4 * scene diagonal
    float tmax = 0;             // ao_radius for AO, infinity for diffuse
    uint32_t seed = 0;          // mixed into the per-sample hash (the view index)
};

enum class RayType { primary, ao, diffuse };
const char* to_string(RayType t);
RayType parse_ray_type(const std::string& s);

// CPU generators. Secondary rays: for primary ray i that hit, `samples` rays in order of i.
std::vector<Ray> generate_primary_rays(const CameraFrame& cam);
std::vector<Ray> generate_secondary_rays(const MeshView& mesh, const std::vector<Ray>& primary,
                                         const std::vector<Hit>& hits, const SecondaryParams& params,
                                         std::vector<int32_t>* source_pixel = nullptr);

}  // namespace grove
