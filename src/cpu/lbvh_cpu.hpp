#pragma once
#include "grove/bvh.hpp"
#include "grove/mesh.hpp"

namespace grove {
HostBvh build_lbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sah_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
}  // namespace grove
