// Scene resolution: files, standard scenes with their views.json entries, generators.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "grove/error.hpp"
#include "grove/io.hpp"
#include "grove/scene.hpp"
#include "src/core/math.hpp"

namespace grove {
namespace fs = std::filesystem;

std::string default_scene_spec() { return "terrain:1000000"; }

std::optional<std::string> find_standard_scenes() {
    std::vector<fs::path> candidates;
    if (const char* env = std::getenv("GROVE_SCENES")) candidates.emplace_back(env);
    candidates.emplace_back("../shared/scenes");
    candidates.emplace_back("shared/scenes");
    candidates.emplace_back(fs::path(GROVE_SOURCE_DIR) / ".scenes");
    candidates.emplace_back(fs::path(GROVE_SOURCE_DIR) / "../shared/scenes");
    for (const auto& c : candidates) {
        std::error_code ec;
        if (fs::is_regular_file(c / "views.json", ec)) return fs::weakly_canonical(c, ec).string();
    }
    return std::nullopt;
}

namespace {

nlohmann::json read_views(const std::string& dir) {
    const std::string path = dir + "/views.json";
    std::ifstream f(path);
    if (!f) throw Error(path + ": cannot open");
    try {
        return nlohmann::json::parse(f);
    } catch (const std::exception& e) {
        throw Error(path + ": " + e.what());
    }
}

Vec3 vec3_of(const nlohmann::json& j) { return {j.at(0).get<float>(), j.at(1).get<float>(), j.at(2).get<float>()}; }

// Near: 1e-4 of the diagonal, rounded down to a power of ten; AO radius: 10% of it.
void fill_defaults(Scene& s) {
    const float diag = s.diagonal > 0 ? s.diagonal : 1.0f;
    s.near_t = std::pow(10.0f, std::floor(std::log10(1e-4f * diag)));
    s.far_t = 20.0f * diag;
    s.ao_radius = 0.1f * diag;
    s.views = fit_default_views(s.bounds);
}

}  // namespace

std::vector<std::string> standard_scene_names() {
    std::vector<std::string> names;
    const auto dir = find_standard_scenes();
    if (!dir) return names;
    const nlohmann::json views = read_views(*dir);  // keep it alive while iterating
    for (const auto& [name, _] : views.at("scenes").items()) names.push_back(name);
    return names;
}

std::vector<View> fit_default_views(const Aabb& b, Vec3 up, float fov_deg) {
    const Vec3 c = (b.lo + b.hi) * 0.5f;
    const float r = std::max(1e-6f, 0.5f * length(b.hi - b.lo));
    const float dist = 0.85f * r / std::tan(0.5f * fov_deg * 3.14159265f / 180.0f);
    // An orthonormal frame around `up` for the azimuths.
    Vec3 a = std::fabs(up.x) < 0.9f ? Vec3{1, 0, 0} : Vec3{0, 0, 1};
    Vec3 e1 = cross(up, a);
    e1 = e1 * (1.0f / length(e1));
    const Vec3 e2 = cross(e1, up);
    std::vector<View> views;
    const float el = 35.0f * 3.14159265f / 180.0f;
    for (int k = 0; k < 4; ++k) {
        const float az = (30.0f + 90.0f * k) * 3.14159265f / 180.0f;
        const Vec3 dir = e1 * (std::cos(el) * std::sin(az)) + e2 * (std::cos(el) * std::cos(az)) + up * std::sin(el);
        View v;
        v.name = "default" + std::to_string(k);
        v.eye = c + dir * dist;
        v.at = c;
        v.up = up;
        v.fov_deg = fov_deg;
        views.push_back(v);
    }
    return views;
}

Scene load_scene(const std::string& spec_in) {
    const std::string spec = spec_in.empty() ? default_scene_spec() : spec_in;
    Scene s;
    s.source = spec;
    if (is_generator_spec(spec)) {
        s.mesh = generate_from_spec(spec);
        s.name = spec;
    } else if (fs::exists(spec)) {
        s.mesh = load_mesh(spec);
        s.name = fs::path(spec).stem().string();
    } else {
        const auto dir = find_standard_scenes();
        if (!dir)
            throw Error("scene '" + spec + "': no such file or generator, and no standard scene folder was found "
                        "(set GROVE_SCENES)");
        const nlohmann::json views = read_views(*dir);
        const auto& scenes = views.at("scenes");
        if (!scenes.contains(spec)) {
            std::string names;
            for (const auto& [n, _] : scenes.items()) names += " " + n;
            throw Error("scene '" + spec + "': no such file, generator or standard scene (standard:" + names + ")");
        }
        const auto& j = scenes.at(spec);
        s.name = spec;
        s.mesh = load_mesh(*dir + "/" + j.at("file").get<std::string>());
        s.mesh.name = spec;
        s.bounds = mesh_bounds(s.mesh.view());
        s.diagonal = length(s.bounds.hi - s.bounds.lo);
        s.near_t = j.at("near").get<float>();
        s.far_t = j.at("far").get<float>();
        s.ao_radius = j.at("ao_radius").get<float>();
        if (views.contains("resolution")) {
            s.width = views["resolution"].at(0).get<int>();
            s.height = views["resolution"].at(1).get<int>();
        }
        for (const auto& v : j.at("views")) {
            View w;
            w.name = v.at("name").get<std::string>();
            w.eye = vec3_of(v.at("eye"));
            w.at = vec3_of(v.at("at"));
            w.up = vec3_of(v.at("up"));
            w.fov_deg = v.value("fov_deg", j.value("fov_deg", 60.0f));
            w.hit_fraction = v.value("hit_fraction", -1.0f);
            s.views.push_back(w);
        }
        validate_mesh(s.mesh.view(), spec);
        return s;
    }
    validate_mesh(s.mesh.view(), spec);
    s.bounds = mesh_bounds(s.mesh.view());
    s.diagonal = length(s.bounds.hi - s.bounds.lo);
    fill_defaults(s);
    return s;
}

}  // namespace grove
