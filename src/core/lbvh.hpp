// Per-element bodies of the LBVH builders (Karras 2012 four stages; Apetrei 2014 fused
// single pass), shared by the CPU backend and the CUDA kernels.
#pragma once
#include <cstdint>

#include <atomic>  // the host path of atomic_visit, in .cu files too
#if defined(__CUDACC__)
#include <cuda/atomic>
#endif

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"
#include "src/core/karras.hpp"
#include "src/core/morton.hpp"

namespace grove {

// The bottom-up passes' synchronisation: the first thread to reach a node returns, the
// second continues. acq_rel makes the first thread's box (stored before its increment)
// visible to the second (which loads after its own increment). The seed had no fences here.
GROVE_HD int atomic_visit(int32_t* counter) {
#if GROVE_ON_DEVICE
    ::cuda::atomic_ref<int32_t, ::cuda::thread_scope_device> a(*counter);
    return a.fetch_add(1, ::cuda::memory_order_acq_rel);
#else
    std::atomic_ref<int32_t> a(*counter);
    return a.fetch_add(1, std::memory_order_acq_rel);
#endif
}

GROVE_HD void load_triangle(const MeshView& m, uint32_t prim, Vec3& a, Vec3& b, Vec3& c) {
    a = m.vertices[m.indices[3 * static_cast<int64_t>(prim) + 0]];
    b = m.vertices[m.indices[3 * static_cast<int64_t>(prim) + 1]];
    c = m.vertices[m.indices[3 * static_cast<int64_t>(prim) + 2]];
}

GROVE_HD Aabb prim_box(const MeshView& m, uint32_t prim) {
    Vec3 a, b, c;
    load_triangle(m, prim, a, b, c);
    return triangle_box(a, b, c);
}

// Stage 1: Morton code of triangle i (ids start as the identity).
template <class Key>
GROVE_HD void morton_step(const MeshView& m, const MortonFrame& f, Key* keys, uint32_t* ids, int64_t i) {
    keys[i] = morton_of_box<Key>(prim_box(m, static_cast<uint32_t>(i)), f);
    ids[i] = static_cast<uint32_t>(i);
}

// What a child leaves at its parent for the sibling that arrives second: its box and output
// reference in one 32-byte record (two 16-byte accesses on the GPU), plus `aux` (Apetrei: the
// far end of the child's range).
struct alignas(16) BoxSlot {
    Aabb box;
    int32_t ref;
    int32_t aux;
};

// The two children of a node in order (child 0 first), from the arriving child's box and
// reference on `side` and the record its sibling left.
struct ChildPair {
    Aabb b0, b1;
    int32_t r0, r1;
};
GROVE_HD ChildPair order_children(int side, const Aabb& box, int32_t ref, BoxSlot other) {
    return side == 0 ? ChildPair{box, other.box, ref, other.ref} : ChildPair{other.box, box, other.ref, ref};
}

// Per internal node, read by the climb in one 16-byte load next to (not after) its atomic.
struct alignas(16) KarrasInfo {
    int32_t first, last;  // key range
    int32_t up;           // (parent << 1) | side of this node at its parent; -1 at the root
    int32_t pad;
};

// Scratch of the Karras builder; n leaves (sorted order), n - 1 internal nodes.
struct KarrasArrays {
    KarrasInfo* info;    // per internal node
    int32_t* leaf_up;    // per leaf: (parent << 1) | side
    int32_t* out_index;  // per internal node: kept flag (1/0), then its exclusive scan
    BoxSlot* slot;       // 2 per internal node: left by the first arriving child
    int32_t* visits;     // per internal node, zeroed before stage 4
};

// Stage 3: internal node i. A node is kept as an output node when it covers more than
// max_leaf primitives; smaller subtrees collapse into one leaf.
template <class Key>
GROVE_HD void karras_step(const Key* keys, int n, int max_leaf, const KarrasArrays& k, int i) {
    const KarrasNode node = karras_node(keys, n, i);
    const int32_t l = karras_left_child(node), r = karras_right_child(node);
    if (l >= 0)
        k.info[l].up = 2 * i;
    else
        k.leaf_up[~l] = 2 * i;
    if (r >= 0)
        k.info[r].up = 2 * i + 1;
    else
        k.leaf_up[~r] = 2 * i + 1;
    if (i == 0) k.info[0].up = -1;
    k.info[i].first = node.first;
    k.info[i].last = node.last;
    k.out_index[i] = node.last - node.first + 1 > max_leaf ? 1 : 0;
    k.visits[i] = 0;  // stage 4's counters, zeroed here instead of by a separate memset
}

// Output reference of internal node `node` (after the out_index scan): itself when kept, else
// the leaf of its whole range.
GROVE_HD int32_t karras_output_ref(int32_t first, int32_t last, int32_t out_index, int max_leaf) {
    const int32_t size = last - first + 1;
    return size <= max_leaf ? make_leaf_ref(first, size) : out_index;
}

// Packs triangle `prim` into tris[slot]; `box` is the box the tree stores for it
// (widen_for_traversal with the scene's scale).
GROVE_HD void pack_triangle(const MeshView& m, uint32_t prim, PackedTri* tris, int64_t slot, float scene_scale,
                            Aabb& box) {
    Vec3 a, b, c;
    load_triangle(m, prim, a, b, c);
    PackedTri t;
    t.v0 = a;
    t.prim = static_cast<int32_t>(prim);
    t.v1 = b;
    t.pad1 = 0.0f;
    t.v2 = c;
    t.pad2 = 0.0f;
    tris[slot] = t;
    box = widen_for_traversal(triangle_box(a, b, c), scene_scale);
}

// A node with its parent unset (-1, the root's value); whoever completes the parent links it.
GROVE_HD BvhNode make_node(Aabb b0, Aabb b1, int32_t r0, int32_t r1) {
    BvhNode o;
    set_child_box(o, 0, b0);
    set_child_box(o, 1, b1);
    o.child[0] = r0;
    o.child[1] = r1;
    o.parent = -1;
    o.axis_info = split_axis_info(b0, b1);
    return o;
}

// Writes node `me` and the parent links of its inner children. The children were written
// before (by this thread, or by one whose release this thread acquired), so this store is
// the last word on their parent field.
GROVE_HD void write_node(BvhNode* out, int32_t me, const BvhNode& node) {
    out[me] = node;
    const int lo = low_child_is_1(node.axis_info) ? 1 : 0;
    const int axis = axis_of(node.axis_info);
    if (node.child[0] >= 0) out[node.child[0]].parent = encode_parent(me, axis, lo == 0);
    if (node.child[1] >= 0) out[node.child[1]].parent = encode_parent(me, axis, lo == 1);
}

// The stage-4 climb of sorted leaf i with its triangle's box. At each node the first arrival
// leaves its record and stops; the second reads its sibling's, merges, writes the node if
// kept, and climbs on. The node's range, parent link and output index are loaded before the
// atomic, so a level costs the atomic and the sibling's record. `visit(node, info)` is the
// node's counter increment (global, or a block's shared copy), returning the old count.
template <class Visit>
GROVE_HD void karras_climb(const KarrasArrays& k, int max_leaf, BvhNode* out, int i, Aabb box, Visit visit) {
    int32_t ref = make_leaf_ref(i, 1);
    int32_t up = k.leaf_up[i];
    while (up >= 0) {
        const int32_t node = up >> 1;
        const int side = up & 1;
        const KarrasInfo info = k.info[node];
        const int32_t oi = k.out_index[node];
        k.slot[2 * node + side] = BoxSlot{box, ref, 0};
        if (visit(node, info) == 0) return;
        const BoxSlot other = k.slot[2 * node + 1 - side];  // one record, two 16-byte loads
        const ChildPair c = order_children(side, box, ref, other);
        box = merge(c.b0, c.b1);
        ref = karras_output_ref(info.first, info.last, oi, max_leaf);
        if (!is_leaf_ref(ref)) write_node(out, oi, make_node(c.b0, c.b1, c.r0, c.r1));
        up = info.up;
    }
}

// Stage 4 (baseline): the thread of sorted leaf i packs its triangle, then climbs.
GROVE_HD void karras_bottom_up_step(const MeshView& m, const uint32_t* ids, float scene_scale, int max_leaf,
                                    const KarrasArrays& k, BvhNode* out, PackedTri* tris, int i) {
    Aabb box;
    pack_triangle(m, ids[i], tris, i, scene_scale, box);
    karras_climb(k, max_leaf, out, i, box,
                 [&](int32_t node, const KarrasInfo&) { return atomic_visit(&k.visits[node]); });
}

// The whole tree as one leaf (n <= max_leaf): child 1 is the empty leaf with a copy of the box.
GROVE_HD BvhNode single_leaf_root(Aabb box, int32_t n) {
    return make_node(box, box, make_leaf_ref(0, n), make_leaf_ref(0, 0));
}

// ---- Apetrei 2014: hierarchy and boxes in one bottom-up pass ----
// Internal nodes are named by their split index s (keys s and s+1 differ there) and written
// to output slot s + 1; the root goes to slot 0. Slots of collapsed nodes and the root's own
// slot are marked unused (both children 0: node 0 is never a child), so every slot is defined.
GROVE_HD void mark_unused_slot(BvhNode& n) {
    n.child[0] = 0;
    n.child[1] = 0;
}
GROVE_HD bool is_unused_slot(const BvhNode& n) { return n.child[0] == 0 && n.child[1] == 0; }

struct ApetreiArrays {
    BoxSlot* slot;    // 2 per split: box, output reference and range end (aux: first for a
                      // left child, last for a right) of the first arriving child
    int32_t* visits;  // per split, zeroed
};

template <class Key>
GROVE_HD void apetrei_step(const MeshView& m, const Key* keys, const uint32_t* ids, float scene_scale, int n,
                           int max_leaf, const ApetreiArrays& a, BvhNode* out, PackedTri* tris, int i) {
    Aabb box;
    pack_triangle(m, ids[i], tris, i, scene_scale, box);
    int first = i, last = i;
    int32_t ref = make_leaf_ref(i, 1);
    for (;;) {
        const ApetreiParent p = apetrei_parent(keys, n, first, last);
        const int side = p.is_right_child ? 1 : 0;
        a.slot[2 * p.split + side] = BoxSlot{box, ref, side == 0 ? first : last};
        if (atomic_visit(&a.visits[p.split]) == 0) return;
        const BoxSlot other = a.slot[2 * p.split + 1 - side];
        const ChildPair c = order_children(side, box, ref, other);
        if (side == 0)
            last = other.aux;
        else
            first = other.aux;
        box = merge(c.b0, c.b1);
        const int size = last - first + 1;
        if (first == 0 && last == n - 1) {
            write_node(out, 0, make_node(c.b0, c.b1, c.r0, c.r1));
            mark_unused_slot(out[p.split + 1]);
            return;
        }
        if (size > max_leaf) {
            ref = p.split + 1;
            write_node(out, ref, make_node(c.b0, c.b1, c.r0, c.r1));
        } else {
            ref = make_leaf_ref(first, size);
            mark_unused_slot(out[p.split + 1]);
        }
    }
}

}  // namespace grove
