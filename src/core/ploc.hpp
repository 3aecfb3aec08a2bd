// Per-element bodies of PLOC (Meister & Bittner 2018, "Parallel Locally-Ordered Clustering for
// Bounding Volume Hierarchy Construction"), shared by the CPU backend and the CUDA kernels.
// Clusters start as the triangles in Morton order. Each round, every cluster finds the cluster
// within `radius` places on either side whose merged box has the least surface area; mutual
// pairs merge into a new node, and the survivors are compacted in order. The binary tree that
// results (single triangles at its leaves) is then laid out in the traversal format, subtrees of
// up to max_leaf triangles collapsing into leaves where the SAH says so.
//
// Every float operation is rounded explicitly (no FMA contraction on the device), so the CPU
// and the GPU build the same tree, node for node.
#pragma once
#include <cstdint>

#include "src/core/lbvh.hpp"

namespace grove {

// half_area, rounded as on the host. Never NaN (huge boxes give +inf), so the orders below are
// total.
GROVE_HD float half_area_rn(const Aabb& m) {
    const float dx = sub_rn(m.hi.x, m.lo.x), dy = sub_rn(m.hi.y, m.lo.y), dz = sub_rn(m.hi.z, m.lo.z);
    const float c = add_rn(add_rn(mul_rn(dx, dy), mul_rn(dy, dz)), mul_rn(dz, dx));
    return c == c ? c : INFINITY;
}
// Surface-area distance of two clusters: the area of merge(a, b), with plain min/max (minss/maxss
// on the host, where merge's signed-zero rule compiles to branches that the scan's random
// compares mispredict). They differ from merge only in the sign of a zero bound, which changes
// no extent's value, so costs compare exactly as before (-0 == +0) and the trees are the same.
GROVE_HD float ploc_cost(const Aabb& a, const Aabb& b) {
    const Aabb m{{min_f(a.lo.x, b.lo.x), min_f(a.lo.y, b.lo.y), min_f(a.lo.z, b.lo.z)},
                 {max_f(a.hi.x, b.hi.x), max_f(a.hi.y, b.hi.y), max_f(a.hi.z, b.hi.z)}};
    return half_area_rn(m);
}

// Ties in cost (identical boxes, flat scenes) are broken by a hash of the pair, not by index:
// an index order would chain every cluster to one end of a run of equal boxes, so only one pair
// would be mutual per round. With hashed ties a constant share of the clusters pairs up.
GROVE_HD uint32_t ploc_pair_hash(uint32_t lo, uint32_t hi) {
    uint32_t h = lo * 0x9E3779B1u ^ (hi + 0x7F4A7C15u) * 0x85EBCA77u;
    h ^= h >> 15;
    h *= 0x2C1B3C6Du;
    h ^= h >> 12;
    return h;
}

// Whether candidate j (cost c, pair hash h) beats the best so far for a fixed cluster: the least
// (cost, hash, lo, hi) of the pairs, where for a fixed cluster the smaller j has the smaller
// (lo, hi).
GROVE_HD bool ploc_better(float c, uint32_t h, int j, float best_c, uint32_t best_h, int best_j) {
    return best_j < 0 || c < best_c || (c == best_c && (h < best_h || (h == best_h && j < best_j)));
}

// ploc_better's (cost, hash) as one integer, for scans in ascending j (where the first least key
// wins, as j breaks the last ties): a cost is never negative or NaN, and -0 becomes +0, so its
// bits order as its value. One compare and two moves, where ploc_better's short circuits
// compile to branches that the scans mispredict.
GROVE_HD uint64_t ploc_key(float cost, uint32_t h) {
    return static_cast<uint64_t>(float_bits(add_rn(cost, 0.0f))) << 32 | h;
}

// Cluster i's nearest neighbour among clusters [i - radius, i + radius] of the c in order: the
// least (cost, pair hash, lo, hi) of its pairs. The least pair of all is mutual, so every round
// merges at least once. forced: pair 2k with 2k + 1 instead (the fallback for rounds that merge
// too few, see ploc_forced_round).
GROVE_HD void ploc_nn_step(const BoxSlot* cl, int c, int radius, bool forced, int32_t* nn, int i) {
    if (forced) {
        nn[i] = (i ^ 1) < c ? (i ^ 1) : -1;
        return;
    }
    const Aabb b = cl[i].box;
    const int lo = i - radius < 0 ? 0 : i - radius;
    const int hi = i + radius > c - 1 ? c - 1 : i + radius;
    int best = -1;
    uint64_t best_key = ~uint64_t{0};  // above every key: a cost's bits are at most +inf's
    for (int j = lo; j <= hi; ++j) {
        if (j == i) continue;
        const uint32_t h = ploc_pair_hash(static_cast<uint32_t>(j < i ? j : i), static_cast<uint32_t>(j < i ? i : j));
        const uint64_t key = ploc_key(ploc_cost(b, cl[j].box), h);
        best = key < best_key ? j : best;
        best_key = key < best_key ? key : best_key;
    }
    nn[i] = best;
}

// Mutual pairs merge at their lower index; the higher one leaves. keep: the cluster survives
// (merged or alone); merge: it becomes a new node.
GROVE_HD void ploc_flag_step(const int32_t* nn, int32_t* merge_flag, int32_t* keep_flag, int i) {
    const int32_t j = nn[i];
    const bool mutual = j >= 0 && nn[j] == i;
    merge_flag[i] = mutual && i < j ? 1 : 0;
    keep_flag[i] = !mutual || i < j ? 1 : 0;
}

// After exclusive scans of both flags: merged pairs become nodes node_base + merge_pos (child 0
// the lower cluster), and survivors move to keep_pos of the next round's clusters. Nodes are
// numbered downward over the rounds (node_base = nodes left - merges), so the last merge is the
// root, node 0. tree holds two child records per node.
GROVE_HD void ploc_merge_step(const BoxSlot* cl, const int32_t* nn, const int32_t* merge_flag, const int32_t* merge_pos,
                              const int32_t* keep_flag, const int32_t* keep_pos, int32_t node_base, BoxSlot* tree,
                              BoxSlot* out, int i) {
    if (!keep_flag[i]) return;
    const BoxSlot a = cl[i];
    if (!merge_flag[i]) {
        out[keep_pos[i]] = a;
        return;
    }
    const BoxSlot b = cl[nn[i]];
    const int32_t node = node_base + merge_pos[i];
    tree[2 * node] = a;
    tree[2 * node + 1] = b;
    out[keep_pos[i]] = BoxSlot{merge(a.box, b.box), node, 0};
}

// Sorted triangle i as a first-round cluster: its box as the tree will store it.
GROVE_HD void ploc_init_step(const MeshView& m, const uint32_t* ids, float scene_scale, BoxSlot* cl, int i) {
    cl[i] = BoxSlot{widen_for_traversal(prim_box(m, ids[i]), scene_scale), ~i, 0};
}

// Whether the next round pairs by index: when a round merged fewer than 1/32 of its clusters.
// Real scenes merge a fifth to a half per round; a contrived order (monotone gaps along a line)
// can chain nearest neighbours so that a round merges once, and the fallback keeps the rounds
// at O(log n) for any input.
GROVE_HD bool ploc_forced_round(int32_t merges, int32_t clusters) {
    return static_cast<int64_t>(merges) * 32 < clusters;
}

// ---- H-PLOC (Benthin, Meister, Barczak, Mehalwal, Tsakok, Kensler 2024, "H-PLOC: Hierarchical
// Parallel Locally-Ordered Clustering for Bounding Volume Hierarchy Construction") ----
// Apetrei's bottom-up climb over the radix tree of the sorted keys; a node whose range holds
// more than hploc_threshold triangles (and the root) runs PLOC on its children's clusters,
// at most hploc_threshold from each, until at most hploc_threshold remain (one at the root).
// A subtree's clusters lie at the start of its range in C; each climbing thread carries their
// count. The GPU runs each merge on a whole warp, one cluster per lane (src/cuda/ploc.cu); the
// host runs hploc_merge_local, the same rounds one cluster after another: the same merges, so
// the same tree shape, though nodes are numbered in whatever order merges happen (the layout
// above puts them in preorder).
constexpr int hploc_warp = 32;
constexpr int hploc_threshold = hploc_warp / 2;
GROVE_HD int hploc_radius(int radius) { return radius < hploc_warp - 1 ? radius : hploc_warp - 1; }

// What the first child to reach a node leaves for the second: its range's far end and its
// cluster count.
struct HplocSlot {
    int32_t bound, count;
};

// Takes the next node number: counting down from n - 2, so the root, the last merge, is node 0.
GROVE_HD int32_t hploc_take_node(int32_t* counter) {
#if GROVE_ON_DEVICE
    return atomicSub(counter, 1) - 1;
#else
    std::atomic_ref<int32_t> a(*counter);
    return a.fetch_sub(1, std::memory_order_relaxed) - 1;
#endif
}

// PLOC rounds on c[0, m) (m <= 32) until at most `target` clusters remain; returns their count.
GROVE_HD int hploc_merge_local(BoxSlot* c, int m, int target, int radius, BoxSlot* tree, int32_t* counter) {
    int32_t nn[hploc_warp];
    bool keep[hploc_warp];
    while (m > target) {
        for (int i = 0; i < m; ++i) {
            int best = -1;
            uint64_t best_key = ~uint64_t{0};
            for (int j = i - radius < 0 ? 0 : i - radius; j <= i + radius && j < m; ++j) {
                if (j == i) continue;
                const uint32_t h =
                    ploc_pair_hash(static_cast<uint32_t>(j < i ? j : i), static_cast<uint32_t>(j < i ? i : j));
                const uint64_t key = ploc_key(ploc_cost(c[i].box, c[j].box), h);
                best = key < best_key ? j : best;
                best_key = key < best_key ? key : best_key;
            }
            nn[i] = best;
        }
        for (int i = 0; i < m; ++i) {
            const int j = nn[i];
            const bool mutual = nn[j] == i;
            keep[i] = !mutual || i < j;
            if (mutual && i < j) {
                const int32_t node = hploc_take_node(counter);
                tree[2 * node] = c[i];
                tree[2 * node + 1] = c[j];
                c[i] = BoxSlot{merge(c[i].box, c[j].box), node, 0};
            }
        }
        int k = 0;
        for (int i = 0; i < m; ++i)
            if (keep[i]) c[k++] = c[i];
        m = k;
    }
    return m;
}

// The climb of sorted triangle i on the host (and the reference of the GPU's warp kernel):
// C[i] starts as its cluster; the thread that completes a node merges there when it must.
template <class Key>
GROVE_HD void hploc_climb_local(const Key* keys, int n, int radius, BoxSlot* C, HplocSlot* slot, int32_t* visits,
                                BoxSlot* tree, int32_t* counter, int i) {
    int L = i, R = i, count = 1;
    while (!(L == 0 && R == n - 1)) {
        const ApetreiParent p = apetrei_parent(keys, n, L, R);
        const int side = p.is_right_child ? 1 : 0;
        slot[2 * p.split + side] = HplocSlot{side == 0 ? L : R, count};
        if (atomic_visit(&visits[p.split]) == 0) return;
        const HplocSlot other = slot[2 * p.split + 1 - side];
        const int cl = side == 0 ? count : other.count, cr = side == 0 ? other.count : count;
        if (side == 0)
            R = other.bound;
        else
            L = other.bound;
        count = cl + cr;
        const bool root = L == 0 && R == n - 1;
        if (R - L + 1 > hploc_threshold || root) {
            BoxSlot c[hploc_warp];
            for (int j = 0; j < cl; ++j) c[j] = C[L + j];
            for (int j = 0; j < cr; ++j) c[cl + j] = C[p.split + 1 + j];
            count = hploc_merge_local(c, count, root ? 1 : hploc_threshold, radius, tree, counter);
            for (int j = 0; j < count; ++j) C[L + j] = c[j];
        }
    }
}

// ---- layout: a cluster tree (n - 1 nodes, two child records each, root 0) in the traversal
// format, output nodes in depth-first preorder (child 0 first, so it sits next to its parent).
// The order depends only on the tree's shape, not on how its nodes were numbered, so builders
// that number nodes in whatever order their merges happen (H-PLOC's atomics) lay out alike.
struct PlocLayout {
    const BoxSlot* tree;
    int32_t* up;          // per node: (parent << 1) | side; -1 at the root
    int32_t* leaf_up;     // per sorted triangle: (parent << 1) | side
    int32_t* count;       // per node: triangles below
    float* cost;          // per node: SAH cost of the best layout below (area-weighted, unnormalised)
    int32_t* as_leaf;     // per node: 1 where one leaf beats the split (count <= max_leaf only)
    int32_t* out_leaves;  // per node: leaves below in the output (1 where as_leaf)
    int32_t* visits;      // per node: climb counters
    int32_t* kept;        // per node: 1 for an output node
};

// Node k's links to its children; clears its climb counter.
GROVE_HD void ploc_link_step(const PlocLayout& L, int k) {
    for (int s = 0; s < 2; ++s) {
        const int32_t r = L.tree[2 * k + s].ref;
        if (r >= 0)
            L.up[r] = 2 * k + s;
        else
            L.leaf_up[~r] = 2 * k + s;
    }
    if (k == 0) L.up[0] = -1;
    L.visits[k] = 0;
}

GROVE_HD int32_t ploc_child_count(const PlocLayout& L, int32_t ref) { return ref >= 0 ? L.count[ref] : 1; }
// Output inner nodes below (and at) a child: a binary tree has one fewer than its leaves.
GROVE_HD int32_t ploc_child_inner(const PlocLayout& L, int32_t ref) { return ref >= 0 ? L.out_leaves[ref] - 1 : 0; }

// Bottom-up from sorted triangle i: counts and SAH costs, with the leaf-or-split choice, in the
// atomic-flag climb of Karras's stage 4 (the second child to arrive finishes the node).
GROVE_HD void ploc_cost_climb(const PlocLayout& L, int max_leaf, int i) {
    int32_t up = L.leaf_up[i];
    while (up >= 0) {
        const int32_t k = up >> 1;
        if (atomic_visit(&L.visits[k]) == 0) return;
        const BoxSlot c0 = L.tree[2 * k], c1 = L.tree[2 * k + 1];
        const int32_t n0 = ploc_child_count(L, c0.ref), n1 = ploc_child_count(L, c1.ref);
        const float k0 = c0.ref >= 0 ? L.cost[c0.ref] : mul_rn(sah_intersection_cost, half_area_rn(c0.box));
        const float k1 = c1.ref >= 0 ? L.cost[c1.ref] : mul_rn(sah_intersection_cost, half_area_rn(c1.box));
        const float area = half_area_rn(merge(c0.box, c1.box));
        const int32_t n = n0 + n1;
        const float split = add_rn(add_rn(mul_rn(sah_traversal_cost, area), k0), k1);
        const float leaf = mul_rn(mul_rn(sah_intersection_cost, area), static_cast<float>(n));
        const bool as_leaf = n <= max_leaf && leaf <= split;
        L.count[k] = n;
        L.cost[k] = as_leaf ? leaf : split;
        L.as_leaf[k] = as_leaf ? 1 : 0;
        L.out_leaves[k] =
            as_leaf ? 1 : (c0.ref >= 0 ? L.out_leaves[c0.ref] : 1) + (c1.ref >= 0 ? L.out_leaves[c1.ref] : 1);
        up = L.up[k];
    }
}

// Node k is an output node unless it, or an ancestor within a subtree of up to max_leaf
// triangles, became a leaf. Larger nodes always split, so the walk is short.
GROVE_HD void ploc_keep_step(const PlocLayout& L, int max_leaf, int k) {
    int32_t x = k;
    int32_t kept = 1;
    while (x >= 0 && L.count[x] <= max_leaf) {
        if (L.as_leaf[x]) {
            kept = 0;
            break;
        }
        x = L.up[x] >> 1;  // the root's up is -1: x = -1 ends the walk
    }
    L.kept[k] = kept;
}

// Where the subtree reached through `up` (its (parent << 1) | side) lands: its first leaf slot
// (leaves in depth-first order, so every subtree's triangles are contiguous) and, for a kept
// node, its preorder index among the output nodes.
struct PlocPlace {
    int32_t first, index;
};
GROVE_HD PlocPlace ploc_place(const PlocLayout& L, int32_t up) {
    PlocPlace p{0, 0};
    while (up >= 0) {
        const int32_t k = up >> 1;
        ++p.index;
        if (up & 1) {
            const int32_t r0 = L.tree[2 * k].ref;
            p.first += ploc_child_count(L, r0);
            p.index += ploc_child_inner(L, r0);
        }
        up = L.up[k];
    }
    return p;
}

// Sorted triangle i into its leaf slot.
GROVE_HD void ploc_pack_step(const MeshView& m, const uint32_t* ids, float scene_scale, const PlocLayout& L,
                             PackedTri* tris, int i) {
    Aabb box;
    pack_triangle(m, ids[i], tris, ploc_place(L, L.leaf_up[i]).first, scene_scale, box);
}

// Output node of kept node k, at its preorder index, with its parent link. The root's
// out_leaves - 1 is the output's node count.
GROVE_HD void ploc_write_step(const PlocLayout& L, BvhNode* out, int k) {
    if (!L.kept[k]) return;
    const int32_t up = L.up[k];
    const PlocPlace me = ploc_place(L, up);
    const int32_t r0 = L.tree[2 * k].ref, r1 = L.tree[2 * k + 1].ref;
    const int32_t inner0 = ploc_child_inner(L, r0);
    int32_t ref[2];
    ref[0] = r0 >= 0 && L.kept[r0] ? me.index + 1 : make_leaf_ref(me.first, ploc_child_count(L, r0));
    ref[1] = r1 >= 0 && L.kept[r1] ? me.index + 1 + inner0
                                   : make_leaf_ref(me.first + ploc_child_count(L, r0), ploc_child_count(L, r1));
    BvhNode node = make_node(L.tree[2 * k].box, L.tree[2 * k + 1].box, ref[0], ref[1]);
    if (up >= 0) {
        const int32_t p = up >> 1;
        const int32_t info = split_axis_info(L.tree[2 * p].box, L.tree[2 * p + 1].box);
        const int lo = low_child_is_1(info) ? 1 : 0;
        const int32_t p_index = me.index - 1 - ((up & 1) ? ploc_child_inner(L, L.tree[2 * p].ref) : 0);
        node.parent = encode_parent(p_index, axis_of(info), (up & 1) == lo);
    }
    out[me.index] = node;
}

}  // namespace grove
