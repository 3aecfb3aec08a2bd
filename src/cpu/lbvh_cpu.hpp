#pragma once
#include <cstdint>
#include <vector>

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"

namespace grove {
HostBvh build_lbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sah_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_ploc_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
// Stages 1-2 of the Morton-order builders: the triangle ids sorted by Morton code (stable), as
// the GPU's radix sort gives them. Returns the scene scale (widen_for_traversal's).
float morton_sorted_ids(const MeshView& mesh, int morton_bits, std::vector<uint32_t>& ids, double* t_morton,
                        double* t_sort);
}  // namespace grove
