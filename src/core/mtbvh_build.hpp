// The threaded trees' per-node steps (MtbvhNode): thread_mtbvh runs them on the CPU's threads and
// attach_mtbvh on the device, one thread per inner node (and octant). A node finds its place by climbing its parent
// links to the root: its entry count by adding itself to every ancestor's (step 1), its entry
// position in an octant's tree as the sum of the entries that come before it on the way down
// (step 2), so no pass has to wait for another node's result.
#pragma once
#include <cstdint>

#include <atomic>
#if defined(__CUDACC__)
#include <cuda/atomic>
#endif

#include "grove/bvh.hpp"
#include "src/core/traverse.hpp"

namespace grove {

// A leaf of no triangles (the padding of a one-leaf tree's root) gets no entry.
GROVE_HD bool mtbvh_is_empty_leaf(int32_t ref) { return is_leaf_ref(ref) && leaf_count(ref) == 0; }

// The entry of a box in octant o: near planes (lo where the direction is non-negative) first.
GROVE_HD MtbvhNode mtbvh_make_entry(const Aabb& b, int o, int32_t ref) {
    MtbvhNode e{};
    e.near_x = o & 1 ? b.hi.x : b.lo.x;
    e.far_x = o & 1 ? b.lo.x : b.hi.x;
    e.near_y = o & 2 ? b.hi.y : b.lo.y;
    e.far_y = o & 2 ? b.lo.y : b.hi.y;
    e.near_z = o & 4 ? b.hi.z : b.lo.z;
    e.far_z = o & 4 ? b.lo.z : b.hi.z;
    e.ref = ref;
    return e;
}

// The child slot a ray of octant o enters first: the near child of the node's split axis.
GROVE_HD int mtbvh_first_slot(const BvhNode& n, int o) {
    const int low = low_child_is_1(n.axis_info) ? 1 : 0;
    return (o >> axis_of(n.axis_info)) & 1 ? 1 - low : low;
}

// The entries under a child reference: its subtree's count for an inner node (sizes), one for a
// leaf with triangles, none for the empty leaf.
GROVE_HD int32_t mtbvh_entries(const int32_t* sizes, int32_t ref) {
    return is_leaf_ref(ref) ? (mtbvh_is_empty_leaf(ref) ? 0 : 1) : sizes[ref];
}

// The root entry's box: both children's.
GROVE_HD Aabb mtbvh_root_box(const BvhNode& root) { return merge(child_box(root, 0), child_box(root, 1)); }

// Whether inner node i hangs from node 0 by consistent links (each parent names it as a child):
// 1 if so, 0 if not (the unused slot of a fused build: no entries), -1 if the climb takes more
// than max_edges edges (a cycle, or a tree deeper than its depth field).
GROVE_HD int mtbvh_on_root_path(const BvhNode* nodes, int32_t node_count, int32_t i, int32_t max_edges) {
    for (int32_t edges = 0; edges <= max_edges; ++edges) {
        const int32_t link = nodes[i].parent;
        if (link < 0) return i == 0 ? 1 : 0;
        const int32_t p = parent_index(link);
        if (p < 0 || p >= node_count || (nodes[p].child[0] != i && nodes[p].child[1] != i)) return 0;
        i = p;
    }
    return -1;
}

// Step 1, per inner node i (sizes zeroed): adds i's own entries (itself and its leaves with
// triangles) to the entry count of i and of every ancestor. False for a broken tree: an inner
// child out of range, not linking back to i or in both slots, a root with a parent, or a path
// longer than max_edges. Where every node passes, the nodes on root paths form a tree, so the
// counts are exact and step 2 writes every entry once, in range. O(nodes x depth).
GROVE_HD bool mtbvh_count_step(const BvhNode* nodes, int32_t node_count, int32_t max_edges, int32_t i,
                               int32_t* sizes) {
    const int on = mtbvh_on_root_path(nodes, node_count, i, max_edges);
    if (on <= 0) return on == 0 && i != 0;
    int32_t own = 1;
    for (int k = 0; k < 2; ++k) {
        const int32_t c = nodes[i].child[k];
        if (is_leaf_ref(c)) {
            own += mtbvh_is_empty_leaf(c) ? 0 : 1;
            continue;
        }
        // An inner child named twice would get two places in the trees but one count.
        if (c <= 0 || c >= node_count || parent_index(nodes[c].parent) != i || nodes[i].child[1 - k] == c) return false;
    }
    for (int32_t n = i;;) {
#if GROVE_ON_DEVICE
        ::cuda::atomic_ref<int32_t, ::cuda::thread_scope_device>(sizes[n]).fetch_add(own, ::cuda::memory_order_relaxed);
#else
        std::atomic_ref<int32_t>(sizes[n]).fetch_add(own, std::memory_order_relaxed);
#endif
        if (n == 0) return true;
        n = parent_index(nodes[n].parent);
    }
}

// Inner node i's entry position in octant o's tree (from the tree's start): one for each edge
// down from the root, and the entries of the near child at each node where the path takes the
// far one. Call after step 1, for a node on a root path.
GROVE_HD int32_t mtbvh_position(const BvhNode* nodes, const int32_t* sizes, int o, int32_t i) {
    int32_t pos = 0;
    while (i != 0) {
        const int32_t p = parent_index(nodes[i].parent);
        const BvhNode& pn = nodes[p];
        const int first = mtbvh_first_slot(pn, o);
        pos += 1 + (pn.child[first] == i ? 0 : mtbvh_entries(sizes, pn.child[first]));
        i = p;
    }
    return pos;
}

// Step 2, per inner node i and octant o: writes the entries of i's children into octant o's
// tree (e, of entry_count entries, at index base = o * entry_count of all eight), and for the
// root its own entry and the end entry. Links index all eight trees; the one past the last
// node's entries is done_ref.
GROVE_HD void mtbvh_entry_step(const BvhNode* nodes, int32_t node_count, int32_t max_edges, const int32_t* sizes,
                               int32_t entry_count, int o, int32_t i, MtbvhNode* all) {
    if (mtbvh_on_root_path(nodes, node_count, i, max_edges) != 1) return;
    const int32_t base = o * entry_count, last = entry_count - 1;  // last: the end entry
    MtbvhNode* e = all + base;
    const BvhNode& n = nodes[i];
    if (i == 0) {
        e[0] = mtbvh_make_entry(mtbvh_root_box(n), o, done_ref);
        const Aabb none{{INFINITY, INFINITY, INFINITY}, {-INFINITY, -INFINITY, -INFINITY}};  // every slab misses
        e[last] = mtbvh_make_entry(none, o, done_ref);
    }
    const int first = mtbvh_first_slot(n, o);
    int32_t at = mtbvh_position(nodes, sizes, o, i) + 1;
    for (int s = 0; s < 2; ++s) {
        const int k = s == 0 ? first : 1 - first;
        const int32_t c = n.child[k];
        if (mtbvh_is_empty_leaf(c)) continue;
        const int32_t next = at + mtbvh_entries(sizes, c);
        e[at] = mtbvh_make_entry(child_box(n, k), o, is_leaf_ref(c) ? c : (next == last ? done_ref : base + next));
        at = next;
    }
}

}  // namespace grove
