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

// Throws grove::Error if the tree is not a valid BVH over the triangles of `mesh`: every
// primitive exactly once, every child box inside its parent's box and around its triangles,
// parent pointers and split axes consistent, every node reached once. With spatial_splits
// (Builder::sbvh) a primitive may lie in several leaves, each box holding a part of it: every
// primitive at least once, each leaf box meeting its triangles, and the union of a
// primitive's leaf boxes covering the triangle (at a grid of points on it).
void validate_bvh(const BvhView& bvh, const MeshView& mesh, bool spatial_splits = false);

// stack_bvh4: the stack traversal over a 4-wide collapse of the tree (HostBvh4), four child
// boxes per SSE register; the same closest hits as `stack` but for ulp-level ties at box faces.
// ylitie_cwbvh: the compressed 8-wide tree's traversal (bvh.wide, else collapsed per call);
// ylitie_cwbvh_nearest: the same tree, closest hits with children nearest first (as on the GPU).
// stackless_afra: Afra & Szirmay-Kalos's bitstack traversal (nearer child first, parent links,
// no stack); trees of up to 130 levels.
// stackless_binder: Binder & Keller's variant of it, backtracking through a table of path keys
// (bvh.keys, else built per call) instead of the parent links; trees of up to 65 levels.
// stackless_binder_aila: the same state in Aila & Laine's while-while step, leaves as nodes of
// the path (the GPU kernel of that name); trees of up to 64 levels.
// stackless_hachisuka: the multiple threaded BVH's walk (bvh.mt, else threaded per call): one
// box a step and one index of state; the GPU kernels of that name.
// gunther_packet, stackless_binder_packet: packets of 32 consecutive rays walking the tree
// together (src/core/packet.hpp, the GPU's warp kernels of those names run in a loop), with a
// packet stack or stackless with Binder & Keller's keys.
enum class CpuKernel {
    stack,
    stackless,
    stack_bvh4,
    ylitie_cwbvh,
    ylitie_cwbvh_nearest,
    brute_force,
    stackless_afra,
    stackless_binder,
    gunther_packet,
    stackless_binder_packet,
    stackless_binder_aila,
    stackless_hachisuka
};
const char* to_string(CpuKernel k);
// The kernels that backtrack through Binder & Keller's key table (bvh.keys, else built per call).
inline bool uses_backtrack_keys(CpuKernel k) {
    return k == CpuKernel::stackless_binder || k == CpuKernel::stackless_binder_packet ||
           k == CpuKernel::stackless_binder_aila;
}
CpuKernel parse_cpu_kernel(const std::string& s);
// What an empty kernel name picks on the CPU (Accel, Python, the CLI): the 4-wide tree's stack
// kernel, 1.25-1.47x `stack` on two threads (conference, sponza_crytek; every ray type). The
// raw trace_cpu keeps `stack` as its default: it would collapse the tree on every call.
constexpr CpuKernel default_cpu_kernel = CpuKernel::stack_bvh4;

// Traces n rays. Closest hit: the nearest t in [tmin, tmax]; any hit: some hit in that range
// (prim >= 0), not necessarily the nearest. Misses have prim = -1 and t = tmax. stack_bvh4
// traverses bvh.quad when it is set, else collapses the tree on every call: to trace often,
// keep collapse_bvh4's result in bvh.quad (Accel, Python and grove bench do).
void trace_cpu(const BvhView& bvh, const Ray* rays, Hit* hits, int64_t n, bool any_hit,
               CpuKernel kernel = CpuKernel::stack);
// A 4-wide tree (Bvh4Node; the CPU's stack_bvh4 and the GPU's aila_bvh4 kernels): each node
// holds up to four child boxes, collapsed from a binary tree by opening the largest inner child
// until four are gathered. Children >= 0 are nodes of this tree, < 0 the binary tree's leaf
// references (its tris).
struct HostBvh4 {
    std::vector<Bvh4Node> nodes;
    int32_t depth = 0;
    Bvh4View view() const {
        if (nodes.empty()) return {};
        return {nodes.data(), static_cast<int32_t>(nodes.size()), depth};
    }
};
HostBvh4 collapse_bvh4(const BvhView& bvh);
// The `stack_bvh4` kernel: tris are the binary tree's (bvh.tris of the tree it was collapsed from).
void trace_cpu_bvh4(const Bvh4View& bvh4, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit);

// The multiple threaded BVH of a binary tree (MtbvhNode, MtbvhView): its nodes, leaves
// included, in depth-first order once per direction octant, near child first by the split axis.
// Eight entries of 32 bytes per node: 16x the binary tree's node memory. Threaded by per-node
// steps (the device's, src/core/mtbvh_build.hpp), O(nodes x depth). Throws grove::Error for a tree
// whose links leave the node range, do not link back or name a child twice, or that is deeper
// than its depth field.
struct HostMtbvh {
    std::vector<MtbvhNode> nodes;  // 8 * entry_count
    int32_t entry_count = 0;
    MtbvhView view() const {
        if (nodes.empty()) return {};
        return {nodes.data(), entry_count};
    }
};
HostMtbvh thread_mtbvh(const BvhView& bvh);
// The `stackless_hachisuka` kernel: tris are the binary tree's.
void trace_cpu_mtbvh(const MtbvhView& mt, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit);

// The compressed 8-wide tree of Ylitie et al. 2017 (CwbvhNode), collapsed on the host from a
// binary tree; attach_cwbvh stores it in bvh.wide, where the ylitie_cwbvh kernels find it.
HostCwbvh collapse_cwbvh(const BvhView& bvh);
void attach_cwbvh(HostBvh& bvh);
// Throws grove::Error unless every primitive of `mesh` is in exactly one leaf slot, with the
// mesh's vertices, every node is reached once, the depth is right and every quantized child
// box contains its child's triangles. With spatial_splits (the collapse of a Builder::sbvh
// tree): every primitive in at least one slot, and a leaf slot's box need only meet its
// triangles (it holds parts of them).
void validate_cwbvh(const CwbvhView& wide, const MeshView& mesh, bool spatial_splits = false);
// The `ylitie_cwbvh` kernels on the CPU: the traversal bodies the GPU kernels run (nearest:
// trace_cwbvh_nearest for closest hits; it refuses wide trees deeper than 28).
void trace_cpu_cwbvh(const CwbvhView& wide, const Ray* rays, Hit* hits, int64_t n, bool any_hit, bool nearest = false);

// Binder & Keller's backtracking table over the tree's inner nodes: every inner node's path key
// and index, at most half the slots filled. Throws grove::Error for trees of more than 65
// levels (the keys are 64-bit).
struct HostBacktrackKeys {
    std::vector<BkSlot> slots;
    int32_t shift = 64;
    BacktrackKeys view() const {
        if (slots.empty()) return {};
        return {slots.data(), static_cast<uint32_t>(slots.size() - 1), shift};
    }
};
HostBacktrackKeys build_backtrack_keys(const BvhView& bvh);

// The brute-force reference over the mesh itself (no BVH).
void trace_brute_force(const MeshView& mesh, const Ray* rays, Hit* hits, int64_t n, bool any_hit);

// Rejects rays with non-finite origins or directions, zero directions or NaN ranges.
void validate_rays(const Ray* rays, int64_t n);

}  // namespace grove
