// Scenes: a mesh plus camera views and ray parameters. A scene spec is a file path, a
// standard scene name (from ../shared/scenes when present) or a generator spec.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "grove/mesh.hpp"
#include "grove/types.hpp"

namespace grove {

struct View {
    std::string name;
    Vec3 eye, at, up;
    float fov_deg = 60;
    float hit_fraction = -1;  // measured by the scene's author, -1 if unknown
};

struct Scene {
    std::string name;
    std::string source;  // the spec it came from
    Mesh mesh;
    Aabb bounds;
    float diagonal = 0;
    float near_t = 0, far_t = 0;
    float ao_radius = 0;
    std::vector<View> views;
    int width = 1024, height = 768;
};

// The embedded default, used when no scene is named.
std::string default_scene_spec();

// "terrain:N[:seed]", "soup:N[:seed]" and "hairball:N[:seed]", N triangles (approximately for
// terrain and hairball), seeded and deterministic.
Mesh generate_terrain(int64_t triangles, uint32_t seed = 1);
Mesh generate_soup(int64_t triangles, uint32_t seed = 1);
Mesh generate_hairball(int64_t triangles, uint32_t seed = 1);
bool is_generator_spec(const std::string& spec);
Mesh generate_from_spec(const std::string& spec);

// The standard scene folder: $GROVE_SCENES, else ../shared/scenes next to the working
// directory or the source tree, else none.
std::optional<std::string> find_standard_scenes();
std::vector<std::string> standard_scene_names();  // empty without the folder

Scene load_scene(const std::string& spec);

// Four views around the bounds (azimuth 30, 120, 210, 300 degrees, 35 degrees up), framed
// so the bounding sphere nearly fills the image height.
std::vector<View> fit_default_views(const Aabb& bounds, Vec3 up = {0, 1, 0}, float fov_deg = 40);

}  // namespace grove
