// BVH statistics, the structural validator, config parsing and mesh checks.
#include <atomic>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/karras.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/ploc.hpp"
#include "src/core/stackless_binder.hpp"
#include "src/cpu/coverage.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {

const char* to_string(Builder b) {
    switch (b) {
        case Builder::sah: return "sah";
        case Builder::sbvh: return "sbvh";
        case Builder::ploc: return "ploc";
        case Builder::hploc: return "hploc";
        default: return "lbvh";
    }
}
const char* to_string(LbvhVariant v) {
    switch (v) {
        case LbvhVariant::shared_memory: return "shared";
        case LbvhVariant::fused_apetrei: return "fused";
        default: return "baseline";
    }
}
Builder parse_builder(const std::string& s) {
    if (s == "lbvh" || s == "lbvh_karras") return Builder::lbvh;
    if (s == "sah" || s == "binned_sah") return Builder::sah;
    if (s == "sbvh" || s == "sbvh_stich") return Builder::sbvh;
    if (s == "ploc" || s == "ploc_meister") return Builder::ploc;
    if (s == "hploc" || s == "hploc_benthin") return Builder::hploc;
    throw Error("unknown builder '" + s + "' (expected lbvh, sah, sbvh, ploc or hploc)");
}
LbvhVariant parse_variant(const std::string& s) {
    if (s == "baseline" || s == "karras") return LbvhVariant::baseline;
    if (s == "shared" || s == "shared_memory") return LbvhVariant::shared_memory;
    if (s == "fused" || s == "apetrei") return LbvhVariant::fused_apetrei;
    throw Error("unknown LBVH variant '" + s + "' (expected baseline, shared or fused)");
}
void check_view_depth(const BvhView& bvh) {
    // node_count bounds nothing: the fused (Apetrei) layout keeps unused node slots.
    if (bvh.node_count > 0 && bvh.depth < 1)
        throw Error("BvhView.depth is " + std::to_string(bvh.depth) + " for a tree of " +
                    std::to_string(bvh.node_count) +
                    " nodes: set it to the tree's depth (the owning BVH objects' view() does)");
}

void validate_config(const BuildConfig& c) {
    if (c.morton_bits != 30 && c.morton_bits != 63) throw Error("morton_bits must be 30 or 63");
    if (c.max_leaf_size < 1 || c.max_leaf_size > max_leaf_size_limit)
        throw Error("max_leaf_size must be in 1.." + std::to_string(max_leaf_size_limit));
    if (c.sah_bins < 2 || c.sah_bins > 256) throw Error("sah_bins must be in 2..256");
    if (c.block_count < 0) throw Error("block_count must be >= 0");
    if (!(c.sbvh_alpha >= 0.0f && c.sbvh_alpha <= 1.0f)) throw Error("sbvh_alpha must be in [0, 1]");
    if (!(c.sbvh_budget >= 0.0f && c.sbvh_budget <= 16.0f)) throw Error("sbvh_budget must be in [0, 16]");
    if (c.ploc_radius < 1 || c.ploc_radius > ploc_max_radius)
        throw Error("ploc_radius must be in 1.." + std::to_string(ploc_max_radius));
}

Aabb mesh_bounds(const MeshView& m) {
    Aabb b = empty_box();
    for (int64_t i = 0; i < m.vertex_count; ++i) b = merge(b, m.vertices[i]);
    return b;
}

void validate_mesh(const MeshView& m, const std::string& what) {
    if (m.triangle_count <= 0) throw Error(what + ": the mesh has no triangles");
    if (m.triangle_count >= max_triangles)
        throw Error(what + ": " + std::to_string(m.triangle_count) + " triangles, more than the limit of " +
                    std::to_string(max_triangles - 1));
    for (int64_t i = 0; i < m.vertex_count; ++i)
        if (!is_finite(m.vertices[i]))
            throw Error(what + ": vertex " + std::to_string(i) + " is not finite (NaN or Inf)");
    for (int64_t i = 0; i < 3 * m.triangle_count; ++i)
        if (static_cast<int64_t>(m.indices[i]) >= m.vertex_count)
            throw Error(what + ": triangle " + std::to_string(i / 3) + " has vertex index " +
                        std::to_string(m.indices[i]) + ", out of range for " + std::to_string(m.vertex_count) +
                        " vertices");
}

namespace {

Aabb node_union(const BvhNode& n) { return merge(child_box(n, 0), child_box(n, 1)); }

bool single_leaf(const BvhView& b) {
    return b.node_count == 1 && is_leaf_ref(b.nodes[0].child[1]) && leaf_count(b.nodes[0].child[1]) == 0;
}

}  // namespace

BvhStats compute_bvh_stats(const BvhView& b) {
    BvhStats s;
    s.leaf_size_histogram.assign(max_leaf_size_limit + 1, 0);
    if (b.node_count == 0) return s;
    const Aabb root_box = node_union(b.nodes[0]);
    const double root_area = half_area(root_box) > 0 ? half_area(root_box) : 1.0;
    double cost = 0;
    struct Item { int32_t ref; int depth; Aabb box; };
    std::vector<Item> stack{{0, 1, root_box}};
    while (!stack.empty()) {
        const Item it = stack.back();
        stack.pop_back();
        if (is_leaf_ref(it.ref)) {
            const int c = leaf_count(it.ref);
            if (c == 0) continue;
            s.leaves++;
            s.leaf_size_histogram[c]++;
            cost += sah_intersection_cost * half_area(it.box) * c;
            if (it.depth > s.depth) s.depth = it.depth;
            continue;
        }
        s.inner_nodes++;
        cost += sah_traversal_cost * half_area(it.box);
        const BvhNode& n = b.nodes[it.ref];
        for (int k = 0; k < 2; ++k) stack.push_back({n.child[k], it.depth + 1, child_box(n, k)});
    }
    s.sah_cost = cost / root_area;
    return s;
}

void validate_bvh(const BvhView& b, const MeshView& m, bool spatial_splits) {
    auto fail = [](const std::string& msg) { throw Error("invalid BVH: " + msg); };
    if (b.node_count < 1) fail("no nodes");
    if (spatial_splits ? b.tri_count < m.triangle_count : b.tri_count != m.triangle_count)
        fail("holds " + std::to_string(b.tri_count) + " triangles, the mesh has " + std::to_string(m.triangle_count));
    if (b.nodes[0].parent != -1) fail("the root's parent is not -1");
    std::vector<uint8_t> node_seen(b.node_count, 0), slot_seen(b.tri_count, 0), prim_seen(m.triangle_count, 0);
    std::vector<std::pair<int32_t, Aabb>> parts;  // spatial_splits: (prim, leaf box) per reference
    const bool one_leaf = single_leaf(b);
    std::vector<int32_t> stack{0};
    node_seen[0] = 1;
    while (!stack.empty()) {
        const int32_t ni = stack.back();
        stack.pop_back();
        const BvhNode& n = b.nodes[ni];
        const std::string where = "node " + std::to_string(ni);
        if (n.axis_info != split_axis_info(child_box(n, 0), child_box(n, 1))) fail(where + ": split axis is wrong");
        for (int k = 0; k < 2; ++k) {
            const int32_t r = n.child[k];
            const Aabb cb = child_box(n, k);
            if (is_leaf_ref(r)) {
                const int32_t first = leaf_first(r), count = leaf_count(r);
                if (count == 0) {
                    if (!(one_leaf && k == 1)) fail(where + ": empty leaf outside a one-leaf tree");
                    continue;
                }
                if (first < 0 || first + count > b.tri_count) fail(where + ": leaf range out of bounds");
                for (int32_t t = first; t < first + count; ++t) {
                    if (slot_seen[t]++) fail("triangle slot " + std::to_string(t) + " is in two leaves");
                    const PackedTri& pt = b.tris[t];
                    if (pt.prim < 0 || pt.prim >= m.triangle_count) fail("slot " + std::to_string(t) + ": bad prim id");
                    if (prim_seen[pt.prim]++ && !spatial_splits)
                        fail("primitive " + std::to_string(pt.prim) + " appears twice");
                    prim_seen[pt.prim] = 1;
                    Vec3 a, bb, c;
                    load_triangle(m, static_cast<uint32_t>(pt.prim), a, bb, c);
                    auto same = [](Vec3 p, Vec3 q) { return p.x == q.x && p.y == q.y && p.z == q.z; };
                    if (!same(a, pt.v0) || !same(bb, pt.v1) || !same(c, pt.v2))
                        fail("slot " + std::to_string(t) + ": vertices differ from the mesh");
                    if (spatial_splits) {
                        const Aabb tb = triangle_box(a, bb, c);
                        if (!box_overlaps(cb, tb))
                            fail(where + ": leaf box does not meet primitive " + std::to_string(pt.prim));
                        parts.push_back({pt.prim, cb});
                        continue;
                    }
                    if (!box_contains(cb, triangle_box(a, bb, c)))
                        fail(where + ": leaf box does not contain primitive " + std::to_string(pt.prim));
                    // The least slack the box tests rely on (widen_for_traversal at scene scale 0).
                    if (!box_contains(cb, widen_for_traversal(triangle_box(a, bb, c), 0.0f)))
                        fail(where + ": leaf box is not widened around primitive " + std::to_string(pt.prim) +
                             " (widen_for_traversal): exact boxes let the box test cull hits");
                }
            } else {
                if (r >= b.node_count) fail(where + ": child index out of range");
                if (node_seen[r]++) fail("node " + std::to_string(r) + " is reached twice");
                const BvhNode& c = b.nodes[r];
                if (parent_index(c.parent) != ni) fail("node " + std::to_string(r) + ": parent pointer is wrong");
                if (parent_axis(c.parent) != axis_of(n.axis_info) ||
                    is_low_child(c.parent) != ((low_child_is_1(n.axis_info) ? 1 : 0) == k))
                    fail("node " + std::to_string(r) + ": parent link's axis or side is wrong");
                if (!box_contains(cb, node_union(c))) fail("node " + std::to_string(r) + " sticks out of its parent box");
                stack.push_back(r);
            }
        }
    }
    for (int32_t t = 0; t < b.tri_count; ++t)
        if (!slot_seen[t]) fail("triangle slot " + std::to_string(t) + " is in no leaf");
    if (!spatial_splits) return;
    for (int64_t p = 0; p < m.triangle_count; ++p)
        if (!prim_seen[p]) fail("primitive " + std::to_string(p) + " is in no leaf");
    // Coverage: points of a barycentric grid on each triangle lie in one of its leaf boxes.
    cpu::check_coverage(
        parts, m, [](const Aabb& box, Vec3 q) { return box_contains(box, Aabb{q, q}); }, "invalid BVH");
}

HostBacktrackKeys build_backtrack_keys(const BvhView& b) {
    check_view_depth(b);
    HostBacktrackKeys out;
    if (b.node_count < 1) return out;
    check_backtrack_table_depth(b.depth);
    const int bits = binder_table_bits(b.node_count);
    out.slots.assign(size_t{1} << bits, BkSlot{});
    out.shift = 64 - bits;
    const uint32_t mask = static_cast<uint32_t>(out.slots.size() - 1);
    // The per-node step the device runs (attach_backtrack_keys): climb, then insert.
    std::atomic<bool> bad{false};
    cpu::for_each_index(b.node_count, [&](int64_t i) {
        const int32_t node = static_cast<int32_t>(i);
        if (!binder_key_step(b.nodes, b.node_count, out.slots.data(), mask, out.shift, node)) bad = true;
    });
    if (bad) fail_broken_binder_tree("build_backtrack_keys");
    return out;
}

}  // namespace grove
