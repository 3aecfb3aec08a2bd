// The multiple threaded BVH (MtbvhNode): the binary tree's nodes in depth-first order once per
// direction octant, and the CPU's stackless_hachisuka over it, the body the GPU's kernels of
// that name run (src/core/mtbvh.hpp). The host threads the tree in one depth-first pass per
// octant, which also checks it; the device's per-node steps (src/core/mtbvh_build.hpp,
// attach_mtbvh) give the same entries.
#include "src/core/mtbvh.hpp"

#include <algorithm>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/mtbvh_build.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {
HostMtbvh thread_mtbvh(const BvhView& b) {
    if (!b.nodes || b.node_count <= 0) throw Error("thread_mtbvh: the tree has no nodes");
    // The inner nodes in an order that puts every parent before its children, each reached once.
    std::vector<int32_t> order;
    order.reserve(static_cast<size_t>(b.node_count));
    std::vector<char> seen(static_cast<size_t>(b.node_count), 0);
    std::vector<int32_t> todo{0};
    seen[0] = 1;
    while (!todo.empty()) {
        const int32_t n = todo.back();
        todo.pop_back();
        order.push_back(n);
        for (int k = 0; k < 2; ++k) {
            const int32_t c = b.nodes[n].child[k];
            if (is_leaf_ref(c)) continue;
            if (c <= 0 || c >= b.node_count || seen[c])
                throw Error("thread_mtbvh: node " + std::to_string(n) + " links to node " + std::to_string(c) +
                            ", which is out of range or reached twice");
            seen[c] = 1;
            todo.push_back(c);
        }
    }
    // Entries per subtree (the node and everything below it).
    std::vector<int64_t> size(static_cast<size_t>(b.node_count), 0);
    const auto entries = [&](int32_t ref) -> int64_t {
        return is_leaf_ref(ref) ? (mtbvh_is_empty_leaf(ref) ? 0 : 1) : size[ref];
    };
    for (size_t k = order.size(); k-- > 0;) {
        const BvhNode& n = b.nodes[order[k]];
        size[order[k]] = 1 + entries(n.child[0]) + entries(n.child[1]);
    }
    if (8 * (size[0] + 1) >= int64_t{done_ref})
        throw Error("thread_mtbvh: the tree's " + std::to_string(size[0]) +
                    " entries, eight times over, exceed int32 entry indices");
    HostMtbvh out;
    out.entry_count = static_cast<int32_t>(size[0] + 1);  // and the end entry
    out.nodes.resize(8 * static_cast<size_t>(out.entry_count));
    const Aabb root_box = mtbvh_root_box(b.nodes[0]);
    cpu::for_each_index(
        8,
        [&](int64_t oi) {
            const int o = static_cast<int>(oi);
            const int32_t base = o * out.entry_count;  // the links index all eight trees
            const int32_t last = out.entry_count - 1;     // the end entry
            MtbvhNode* e = out.nodes.data() + base;
            std::vector<int32_t> pos(static_cast<size_t>(b.node_count), 0);  // inner node -> its entry
            const auto link = [&](int32_t next) { return next == last ? done_ref : base + next; };
            e[0] = mtbvh_make_entry(root_box, o, done_ref);
            const Aabb none{{INFINITY, INFINITY, INFINITY}, {-INFINITY, -INFINITY, -INFINITY}};  // every slab misses
            e[last] = mtbvh_make_entry(none, o, done_ref);
            for (const int32_t n : order) {
                const BvhNode& node = b.nodes[n];
                const int first = mtbvh_first_slot(node, o);
                int32_t at = pos[n] + 1;
                for (const int k : {first, 1 - first}) {
                    const int32_t c = node.child[k];
                    if (mtbvh_is_empty_leaf(c)) continue;
                    const int32_t next = at + static_cast<int32_t>(entries(c));
                    e[at] = mtbvh_make_entry(child_box(node, k), o, is_leaf_ref(c) ? c : link(next));
                    if (!is_leaf_ref(c)) pos[c] = at;
                    at = next;
                }
            }
        },
        1);
    return out;
}

void trace_cpu_mtbvh(const MtbvhView& mt, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    if (!mt.nodes || mt.entry_count <= 0) throw Error("trace_cpu_mtbvh: the threaded trees have no entries");
    const DirectTriLoader lt{tris};
    const DirectMtbvhLoader ln{mt.nodes};
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            hits[i] = any_hit ? trace_stackless_hachisuka<true>(ln, mt.entry_count, lt, rays[i])
                              : trace_stackless_hachisuka<false>(ln, mt.entry_count, lt, rays[i]);
        },
        256);
}

}  // namespace grove
