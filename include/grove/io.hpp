// Mesh, ray and image files. Every reader throws grove::Error naming the file and the problem.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "grove/mesh.hpp"
#include "grove/types.hpp"

namespace grove {

// The whole file as bytes; a name ending in ".xz" is decompressed (liblzma).
std::vector<uint8_t> read_file_bytes(const std::string& path);

// PLY (binary little/big endian or ASCII; x, y, z of any numeric type; a face list property
// named vertex_indices or vertex_index; polygons are fan-triangulated), OBJ (tinyobjloader)
// and the TRII instanced format (.inst, flattened as ../shared/scenes/tools/flatten_instances.py
// does). Chosen by extension; ".xz" may follow any of them.
Mesh load_mesh(const std::string& path);
Mesh parse_ply(const std::vector<uint8_t>& bytes, const std::string& name);
Mesh parse_obj(const std::string& path);
Mesh parse_inst(const std::vector<uint8_t>& bytes, const std::string& name);
void write_ply(const Mesh& mesh, const std::string& path);  // binary little endian

// RAYS.bin: records of 8 float32 (ox oy oz tmin dx dy dz tmax). HITS.bin: t, prim, u, v.
std::vector<Ray> read_rays(const std::string& path);
void write_rays(const std::string& path, const std::vector<Ray>& rays);
std::vector<Hit> read_hits(const std::string& path);
void write_hits(const std::string& path, const std::vector<Hit>& hits);

// 8-bit PNG, 1 or 3 channels, rows top to bottom.
void write_png(const std::string& path, int width, int height, int channels, const std::vector<uint8_t>& pixels);

}  // namespace grove
