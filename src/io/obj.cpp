// Wavefront OBJ through tinyobjloader: positions and triangles of all shapes, merged.
#include <tiny_obj_loader.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {
namespace {

std::string obj_stem(const std::string& path) {
    size_t slash = path.find_last_of("/\\");
    std::string s = slash == std::string::npos ? path : path.substr(slash + 1);
    if (s.size() >= 4) {
        std::string ext = s.substr(s.size() - 4);
        for (char& c : ext) c = (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c;
        if (ext == ".obj") s.resize(s.size() - 4);
    }
    return s;
}

std::string trim(std::string s) {
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ' || s.back() == '.')) s.pop_back();
    return s;
}

// tinyobjloader reports some broken input only as a warning (and may then drop the face); for
// a geometry loader these mean the mesh is not what the file says. Missing materials are fine.
bool warning_means_failure(const std::string& w) {
    for (std::string_view bad : {"out of bounds", "invalid vertex index", "Degenerated face"})
        if (w.find(bad) != std::string::npos) return true;
    return false;
}

}  // namespace

Mesh parse_obj(const std::string& path) {
    tinyobj::ObjReaderConfig config;
    config.triangulate = true;
    config.vertex_color = false;
    tinyobj::ObjReader reader;
    if (!reader.ParseFromFile(path, config)) {
        std::string err = trim(reader.Error());
        throw Error(path + ": OBJ parse failed" + (err.empty() ? std::string() : ": " + err));
    }
    if (warning_means_failure(reader.Warning())) throw Error(path + ": bad OBJ: " + trim(reader.Warning()));

    const tinyobj::attrib_t& attrib = reader.GetAttrib();
    Mesh mesh;
    mesh.name = obj_stem(path);
    const size_t nv = attrib.vertices.size() / 3;
    if (nv > (size_t(1) << 32)) throw Error(path + ": too many vertices");
    mesh.vertices.resize(nv);
    for (size_t i = 0; i < nv; ++i) {
        const float x = static_cast<float>(attrib.vertices[3 * i + 0]);
        const float y = static_cast<float>(attrib.vertices[3 * i + 1]);
        const float z = static_cast<float>(attrib.vertices[3 * i + 2]);
        if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
            throw Error(path + ": vertex " + std::to_string(i) + " has a non-finite coordinate");
        mesh.vertices[i] = Vec3{x, y, z};
    }

    size_t total = 0;
    for (const tinyobj::shape_t& s : reader.GetShapes()) total += s.mesh.indices.size();
    mesh.indices.reserve(total);
    size_t face = 0;  // across all shapes, in file order
    for (const tinyobj::shape_t& s : reader.GetShapes()) {
        size_t at = 0;
        for (unsigned int n : s.mesh.num_face_vertices) {
            if (n != 3 || at + 3 > s.mesh.indices.size())
                throw Error(path + ": shape '" + s.name + "' has a face of " + std::to_string(n) +
                            " vertices after triangulation");
            for (int k = 0; k < 3; ++k) {
                const int v = s.mesh.indices[at + k].vertex_index;
                if (v < 0 || static_cast<size_t>(v) >= nv)
                    throw Error(path + ": triangle " + std::to_string(face) + " has vertex index " + std::to_string(v) +
                                " out of range (" + std::to_string(nv) + " vertices)");
                mesh.indices.push_back(static_cast<uint32_t>(v));
            }
            at += 3;
            ++face;
        }
    }
    return mesh;
}

}  // namespace grove
