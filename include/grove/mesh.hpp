// Triangle meshes: an owning host mesh and a plain-data view that kernels take by value.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "grove/types.hpp"

namespace grove {

struct MeshView {
    const Vec3* vertices = nullptr;
    const uint32_t* indices = nullptr;  // 3 per triangle
    int64_t vertex_count = 0;
    int64_t triangle_count = 0;
};

struct Mesh {
    std::string name;
    std::vector<Vec3> vertices;
    std::vector<uint32_t> indices;  // 3 per triangle

    int64_t triangle_count() const { return static_cast<int64_t>(indices.size() / 3); }
    int64_t vertex_count() const { return static_cast<int64_t>(vertices.size()); }
    MeshView view() const { return {vertices.data(), indices.data(), vertex_count(), triangle_count()}; }
};

// Bounds over all vertices (empty box for an empty mesh).
Aabb mesh_bounds(const MeshView& mesh);

// Throws grove::Error naming `what` if the mesh is empty, has a non-finite vertex, an index out
// of range, or more triangles than the node layout can address. Degenerate triangles are legal.
void validate_mesh(const MeshView& mesh, const std::string& what);

}  // namespace grove
