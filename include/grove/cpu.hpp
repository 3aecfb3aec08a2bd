// The CPU backend: builders, BVH statistics and validation, and traversal.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"
#include "grove/types.hpp"

namespace grove {

// Builds with cfg.builder. LBVH runs the four Karras stages (or Apetrei's fused pass for
// LbvhVariant::fused_apetrei) with the same per-element code as the GPU.
HostBvh build_bvh_cpu(const MeshView& mesh, const BuildConfig& cfg = {}, BuildStats* stats = nullptr);

BvhStats compute_bvh_stats(const BvhView& bvh);

// Throws grove::Error if the tree is not a valid BVH over `prim_count` triangles of `mesh`:
// every primitive exactly once, every child box inside its parent's box and around its
// triangles, parent pointers and split axes consistent, every node reached once.
void validate_bvh(const BvhView& bvh, const MeshView& mesh);

enum class CpuKernel { stack, stackless, brute_force };
const char* to_string(CpuKernel k);
CpuKernel parse_cpu_kernel(const std::string& s);

// Traces n rays. Closest hit: the nearest t in [tmin, tmax]; any hit: some hit in that range
// (prim >= 0), not necessarily the nearest. Misses have prim = -1 and t = tmax.
void trace_cpu(const BvhView& bvh, const Ray* rays, Hit* hits, int64_t n, bool any_hit,
               CpuKernel kernel = CpuKernel::stack);
// The brute-force reference over the mesh itself (no BVH).
void trace_brute_force(const MeshView& mesh, const Ray* rays, Hit* hits, int64_t n, bool any_hit);

// Rejects rays with non-finite origins or directions, zero directions or NaN ranges.
void validate_rays(const Ray* rays, int64_t n);

}  // namespace grove
