// Binder & Keller 2016 ("Efficient Stackless Hierarchy Traversal on GPUs with Backtracking in
// Constant Time"), on the binary tree: Áfra's bitstack traversal (stackless_afra.hpp), but a
// backtrack finds the pending node through its path key in a hash table instead of climbing
// the parent links. The current node's key is kept next to the bitstack: descending to child
// slot s makes it 2k + s, and the pending sibling k levels up is (key >> k) ^ 1. So a
// backtrack that misses the register flag cache costs one table probe (rarely two), not a
// chain of dependent parent loads.
//
// Deviations from the paper: open addressing with linear probing (load factor <= 1/2) instead
// of its perfect hash, and no re-test of a table-found node's box against the hit found since
// (the visit that follows tests its children). Keys are 64-bit: trees of up to 65 levels.
#pragma once
#include <cstdint>

#include <atomic>
#if defined(__CUDACC__)
#include <cuda/atomic>
#endif

#include <string>

#include "grove/error.hpp"
#include "src/core/stackless_afra.hpp"

namespace grove {

// Inner-to-inner edges a 64-bit key can hold below the root's leading 1.
constexpr int binder_max_edges = 63;

// The host side's checks of a tree for the table (build_backtrack_keys, attach_backtrack_keys,
// the kernels' launch), one message each.
inline void check_binder_depth(int32_t depth, const char* who) {
    if (afra_edges_needed(depth) > binder_max_edges)
        throw Error("BVH depth " + std::to_string(depth) + " exceeds " + who + "'s limit of " +
                    std::to_string(binder_max_edges + 2) + " (64-bit path keys); use stackless_afra");
}
// The key table's own limit (attach_backtrack_keys, build_backtrack_keys): the tree's, whichever
// stackless_binder kernel asked for the table (stackless_binder_aila* take one level fewer).
inline void check_backtrack_table_depth(int32_t depth) {
    if (afra_edges_needed(depth) > binder_max_edges)
        throw Error("BVH depth " + std::to_string(depth) + " exceeds the backtrack key table's limit of " +
                    std::to_string(binder_max_edges + 2) +
                    " levels (64-bit path keys; stackless_binder_aila* take at most " +
                    std::to_string(binder_max_edges + 1) + "); use stackless_afra");
}
inline void fail_broken_binder_tree(const char* who) {
    throw Error(std::string(who) + ": a parent link is broken, or the tree is deeper than its depth field says");
}

GROVE_HD uint32_t binder_slot_of(uint64_t key, int32_t shift) {
    return static_cast<uint32_t>((key * 0x9E3779B97F4A7C15ull) >> shift);
}

GROVE_HD BkSlot load_bk_slot(const BkSlot* p) {
#if GROVE_ON_DEVICE
    const uint4 v = __ldg(reinterpret_cast<const uint4*>(p));
    BkSlot s;
    s.key = (static_cast<uint64_t>(v.y) << 32) | v.x;
    s.child[0] = static_cast<int32_t>(v.z);
    s.child[1] = static_cast<int32_t>(v.w);
    return s;
#else
    return *p;
#endif
}

// The reference (inner node or leaf) with this path key, found under its parent's key; done_ref
// for the root's key, or when the table lacks the parent (then the ray ends: a wrong table,
// which the tests would catch, must not hang a kernel). `loads` counts the slots read (the
// warp model's; null in the kernels).
GROVE_HD int32_t binder_find(const BacktrackKeys& t, uint64_t key, int* loads = nullptr) {
    const uint64_t parent = key >> 1;
    if (parent == 0) return done_ref;
    uint32_t i = binder_slot_of(parent, t.shift);
    for (uint32_t probes = 0; probes <= t.mask; ++probes, i = (i + 1) & t.mask) {
        if (loads) ++*loads;
        const BkSlot s = load_bk_slot(t.slots + i);
        if (s.key == parent) return s.child[key & 1u];
        if (s.key == 0) return done_ref;
    }
    return done_ref;
}

// Inner node i's path key, climbing its parent links to the root. 0 when the climb takes more
// than binder_max_edges steps (a tree deeper than its keys hold) or meets a link that is out of
// range or not its parent's child, or reaches a root other than node 0.
GROVE_HD uint64_t binder_key_of(const BvhNode* nodes, int32_t node_count, int32_t i) {
    uint64_t low = 0;  // the path's slot bits below the leading 1, newest lowest
    for (int len = 0; len <= binder_max_edges; ++len) {
        const int32_t link = nodes[i].parent;
        if (link < 0) return i == 0 ? (uint64_t{1} << len) | low : 0;
        const int32_t p = parent_index(link);
        if (p < 0 || p >= node_count) return 0;
        const int slot = nodes[p].child[1] == i ? 1 : (nodes[p].child[0] == i ? 0 : -1);
        if (slot < 0) return 0;
        low |= static_cast<uint64_t>(slot) << len;
        i = p;
    }
    return 0;
}

// Inserts one inner node's key and child references (one per element, any number at once: a
// CAS claims each slot). The table is at most half full, so a free slot is near. Returns false
// for key 0 or a key that is already there (two nodes on one path: a broken tree).
GROVE_HD bool binder_insert(BkSlot* slots, uint32_t mask, int32_t shift, uint64_t key, int32_t child0, int32_t child1) {
    if (key == 0) return false;
    uint32_t i = binder_slot_of(key, shift);
    for (uint32_t probes = 0; probes <= mask; ++probes, i = (i + 1) & mask) {
#if GROVE_ON_DEVICE
        ::cuda::atomic_ref<unsigned long long, ::cuda::thread_scope_device> k(
            *reinterpret_cast<unsigned long long*>(&slots[i].key));
        unsigned long long expected = 0;
        if (k.compare_exchange_strong(expected, key, ::cuda::memory_order_relaxed)) {
#else
        std::atomic_ref<uint64_t> k(slots[i].key);
        uint64_t expected = 0;
        if (k.compare_exchange_strong(expected, key, std::memory_order_relaxed)) {
#endif
            slots[i].child[0] = child0;  // read only after the build completes
            slots[i].child[1] = child1;
            return true;
        }
        if (expected == key) return false;
    }
    return false;
}

// build_backtrack_keys's per-node step: a node on a consistent path from the root goes into the
// table, after checking that its inner children link back to it (so every node reachable from
// the root is on such a path, by induction); others (the unused slot of a fused build) are
// skipped. Returns false for a broken tree: a root that is not one, a child whose parent link
// points elsewhere, a path deeper than the keys hold, or a full table.
GROVE_HD bool binder_key_step(const BvhNode* nodes, int32_t node_count, BkSlot* slots, uint32_t mask, int32_t shift,
                              int32_t i) {
    const uint64_t key = binder_key_of(nodes, node_count, i);
    if (key == 0) return i != 0;
    for (int s = 0; s < 2; ++s) {
        const int32_t c = nodes[i].child[s];
        if (is_leaf_ref(c)) continue;
        if (c <= 0 || c >= node_count || nodes[c].parent < 0 || parent_index(nodes[c].parent) != i) return false;
    }
    return binder_insert(slots, mask, shift, key, nodes[i].child[0], nodes[i].child[1]);
}

// The table's size for a tree: a power of two at least twice the node count.
GROVE_HD int binder_table_bits(int64_t node_count) {
    int bits = 1;
    while ((int64_t{1} << bits) < 2 * node_count) ++bits;
    return bits;
}

struct BinderFlag {
    int32_t node = -1;  // -1: empty
    float t = 0.0f;
};

// The per-ray state: the bitstack, the current node and its key, and the newest pending
// flags in registers (as AfraCursor's, without the parent links the climb needed).
template <int Cached>
struct BinderCursor : FlagCache<BinderFlag, Cached> {
    BitStack64 bits;
    uint64_t key = 1;
    int32_t node = 0;
    GROVE_HD void cache(int32_t n, float t) { this->put({n, t}); }
};

// afra_visit with the key: tests c.node's children, hands back the hit leaves (nearer first)
// and descends to the nearer hit inner child, flagging the other. False: nothing entered.
template <int Cached, class NodeLoader>
GROVE_HD bool binder_visit(BinderCursor<Cached>& c, const NodeLoader& load_node, const RayBoxPre& bpre, float tmin,
                           float hit_t, int32_t& leaf0, int32_t& leaf1) {
    const BvhNode n = load_node(c.node);
    float t0, t1;
    const int mask = test_children(n, bpre, tmin, hit_t, t0, t1);
    // No branch on the mask before the links are used: the next node is a select, so the device
    // loads the links with the boxes rather than after the box test (an L1 round trip more).
    const HitChildren h = order_hit_children(n, mask, t0, t1, leaf0, leaf1);
    if (mask == 0) leaf0 = leaf1 = 0;
    const bool enter = mask != 0 && h.next >= 0;
    if (h.other >= 0) c.cache(h.other, h.other_t);  // only where mask == 3
    if (enter) {
        c.bits.push(h.other >= 0);
        c.key = shl1_or(c.key, static_cast<uint32_t>(h.next_slot));
    }
    c.node = enter ? h.next : c.node;
    return enter;
}

// On to the newest pending node that the hit so far does not cull (cached flags carry their
// entry distance; a table-found node is entered untested). False: the ray is done.
template <bool AnyHit, int Cached>
GROVE_HD bool binder_backtrack(BinderCursor<Cached>& c, const BacktrackKeys& keys, float hit_t,
                               int* loads = nullptr) {
    for (;;) {
        if (c.bits.empty()) return false;
        const bool cached = Cached > 0 && c.flag[0].node >= 0;  // the newest flag is the lowest set bit
        c.key = (c.key >> c.bits.drop_done()) ^ 1u;
        c.bits.take_pending();
        if (cached) {
            const BinderFlag f = c.take();
            if (!AnyHit && !within_hit(f.t, hit_t)) continue;
            c.node = f.node;
            return true;
        }
        c.node = binder_find(keys, c.key, loads);
        return is_inner_ref(c.node);  // a pending node here is inner; anything else: a wrong table
    }
}

// One while-while round: inner nodes (backtracking where nothing is entered) until a visit
// hands back leaves, then the leaves. `entered` false: backtrack first. False: the ray is done.
template <bool AnyHit, int Cached, class NodeLoader, class TriLoader>
GROVE_HD bool binder_ww_round(BinderCursor<Cached>& c, const BacktrackKeys& keys, const NodeLoader& load_node,
                              const TriLoader& load_tri, const Ray& ray, const RayBoxPre& bpre, const RayTriPre& tpre,
                              Hit& hit, bool& entered) {
    int32_t leaf0, leaf1;
    for (;;) {
        if (!entered && !binder_backtrack<AnyHit>(c, keys, hit.t)) return false;
        entered = binder_visit(c, load_node, bpre, ray.tmin, hit.t, leaf0, leaf1);
        if (leaf0 < 0) break;
    }
    if (intersect_leaf<AnyHit>(leaf0, load_tri, ray, tpre, hit) && AnyHit) return false;
    if (leaf1 < 0 && intersect_leaf<AnyHit>(leaf1, load_tri, ray, tpre, hit) && AnyHit) return false;
    return true;
}

template <bool AnyHit, int Cached = 4, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stackless_binder_ww(const BacktrackKeys& keys, const NodeLoader& load_node,
                                       const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    BinderCursor<Cached> c;
    bool entered = true;
    while (binder_ww_round<AnyHit>(c, keys, load_node, load_tri, ray, bpre, tpre, hit, entered)) {
    }
    return hit;
}

// ---- The same state in Aila & Laine's while-while step (stackless_binder_aila) ----
// binder_visit hands back up to two leaves a visit and enters inner nodes only: on sm_90 that is
// about 110 SASS instructions per visit, against the Aila step's 61, and the H100 traced
// stackless_binder_ww at 0.56-0.70 of aila_while_while in the same shape (2026-12-23). Here a
// leaf is a node of the path like an inner one, as in Aila's loop (inner steps until the node
// is a leaf, then leaves until it is inner): a step pushes one bit and one key slot and flags
// the farther hit child, leaf or inner. A backtrack past the flag cache finds the pending child
// under its parent's key: one table probe, which holds the child's reference. The edge into a leaf
// takes a key slot too, so trees of up to 64 levels.

// Edges on a path of a tree of `depth` levels (root 1, leaves counted), leaf edges included.
GROVE_HD int binder_aila_edges_needed(int depth) { return depth > 1 ? depth - 1 : 0; }
inline void check_binder_aila_depth(int32_t depth, const char* who) {
    if (binder_aila_edges_needed(depth) > binder_max_edges)
        throw Error("BVH depth " + std::to_string(depth) + " exceeds " + who + "'s limit of " +
                    std::to_string(binder_max_edges + 1) + " (64-bit path keys); use stackless_afra");
}

// A pending child reference (inner or leaf). The root is never a child, so 0 marks an empty
// entry (-1 could be read as a leaf reference).
struct BinderRefFlag {
    int32_t node = 0;
    float t = 0.0f;
};
template <int Cached>
struct BinderRefCursor : FlagCache<BinderRefFlag, Cached> {
    BitStack64 bits;
    uint64_t key = 1;
    int32_t node = 0;  // the current reference: inner, leaf or done_ref
};

// One inner step: test c.node's children against [tmin, hit_t]; go on to the nearer hit child
// (ties: child 0, as trace_stack), flagging the farther one when both are hit. False: neither
// is hit (backtrack next).
template <int Cached, class NodeLoader>
GROVE_HD bool binder_aila_step(BinderRefCursor<Cached>& c, const NodeLoader& load_node, const RayBoxPre& bpre,
                               float tmin, float hit_t) {
    const BvhNode n = load_node(c.node);
    float t0, t1;
#if GROVE_ON_DEVICE
    // The two hits as predicates, not a mask (as trace_aila.cu's branchless step).
    const bool h0 = ray_box(bpre, n.c0_lo_x, n.c0_hi_x, n.c0_lo_y, n.c0_hi_y, n.c0_lo_z, n.c0_hi_z, tmin, hit_t, t0);
    const bool h1 = ray_box(bpre, n.c1_lo_x, n.c1_hi_x, n.c1_lo_y, n.c1_hi_y, n.c1_lo_z, n.c1_hi_z, tmin, hit_t, t1);
#else
    const int mask = test_children(n, bpre, tmin, hit_t, t0, t1);
    const bool h0 = (mask & 1) != 0, h1 = (mask & 2) != 0;
#endif
#if GROVE_ON_DEVICE
    // A missed child's distance as +inf, as trace_aila.cu's step: two selects and one compare.
    // It differs from the form below only for a child hit at an entry of +inf, where no finite
    // triangle hit can lie.
    const float e0 = h0 ? t0 : INFINITY, e1 = h1 ? t1 : INFINITY;
    const bool near1 = e1 < e0;
#else
    const bool near1 = h1 && (!h0 || t1 < t0);
#endif
    const bool both = h0 && h1;
    c.put_if(both, {near1 ? n.child[0] : n.child[1], near1 ? t0 : t1});
    // Pushed whether or not a child is hit: after a miss the backtrack's drop_done takes the
    // empty edge off with the rest (its bit is 0, its key slot goes with the shift), so the
    // step needs no branch before the backtrack's.
    c.bits.push(both);
    c.key = shl1_or(c.key, near1 ? 1u : 0u);
    c.node = near1 ? n.child[1] : n.child[0];
    return h0 || h1;
}

// On to the newest pending child that the hit so far does not cull (cached flags carry their
// entry distance; one found through the table is taken untested); done_ref when none is
// left, or when the table lacks a key (a wrong table must not hang a kernel). `loads` counts
// the table slots read (the warp model's; null in the kernels).
template <bool AnyHit, int Cached>
GROVE_HD void binder_aila_backtrack(BinderRefCursor<Cached>& c, const BacktrackKeys& keys, float hit_t,
                                    int* loads = nullptr) {
    // The common case first, outside the loop (ptxas then keeps it free of the loop's register
    // moves: about 35 SASS instead of 50): the newest flag is cached and not culled.
    if (Cached > 0 && c.flag[0].node != 0) {
        c.key = (c.key >> c.bits.drop_done()) ^ 1u;
        c.bits.take_pending();
        const BinderRefFlag f = c.take();
        if (AnyHit || within_hit(f.t, hit_t)) {
            c.node = f.node;
            return;
        }
    }
    for (;;) {
        if (c.bits.empty()) {
            c.node = done_ref;
            return;
        }
        const bool cached = Cached > 0 && c.flag[0].node != 0;  // the newest flag is the lowest set bit
        c.key = (c.key >> c.bits.drop_done()) ^ 1u;
        c.bits.take_pending();
        if (cached) {
            const BinderRefFlag f = c.take();
            if (!AnyHit && !within_hit(f.t, hit_t)) continue;
            c.node = f.node;
            return;
        }
        c.node = binder_find(keys, c.key, loads);
        return;
    }
}

// One pass: inner steps until the node is a leaf (or done), then leaves until it is inner (or
// done). The ray is done when c.node is done_ref.
// One loop, the backtrack a short branch in it. Steps that enter a child in an inner loop of
// their own compile to 63 SASS instead of 69 (no register copies on the back edge), but a lane
// that misses then waits there for its warp: 8% (primary) to 17% (diffuse) slower on an H100
// (2026-12-24). Flags without their entry distances (no culling on the way back) took 4% more
// steps for 3 fewer SASS a step: a wash on primary rays, up to 3.5% slower on the others.
template <bool AnyHit, int Cached, class NodeLoader, class TriLoader>
GROVE_HD void binder_aila_pass(BinderRefCursor<Cached>& c, const BacktrackKeys& keys, const NodeLoader& load_node,
                               const TriLoader& load_tri, const Ray& ray, const RayBoxPre& bpre, const RayTriPre& tpre,
                               Hit& hit) {
    while (is_inner_ref(c.node))
        if (!binder_aila_step(c, load_node, bpre, ray.tmin, hit.t)) binder_aila_backtrack<AnyHit>(c, keys, hit.t);
    while (c.node < 0) {
        if (intersect_leaf<AnyHit>(c.node, load_tri, ray, tpre, hit) && AnyHit) {
            c.node = done_ref;
            return;
        }
        binder_aila_backtrack<AnyHit>(c, keys, hit.t);
    }
}

// 3 flags by default: under ptxas's own register choice (sm_90) 4 kept two of the ray's
// reciprocals in local memory, reloaded every step; with 3 the kernel takes 64 registers and no
// spills. -DGROVE_BINDER_AILA_CACHE=N builds another size (the device variants bac2, bac4).
#ifndef GROVE_BINDER_AILA_CACHE
#define GROVE_BINDER_AILA_CACHE 3
#endif
constexpr int binder_aila_cached = GROVE_BINDER_AILA_CACHE;

template <bool AnyHit, int Cached = binder_aila_cached, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stackless_binder_aila(const BacktrackKeys& keys, const NodeLoader& load_node,
                                         const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    BinderRefCursor<Cached> c;
    while (c.node != done_ref) binder_aila_pass<AnyHit>(c, keys, load_node, load_tri, ray, bpre, tpre, hit);
    return hit;
}

// Speculative while-while rounds (the GPU's stackless_binder_sp_df, after Aila & Laine's
// speculative traversal), one lane's parts; the warp's votes and refills are the kernel's (the
// host test replays them over emulated warps). A lane whose visit hands back leaves postpones
// them (a0, a1; a0 < 0: held) and keeps traversing while another lane of its warp still looks
// for its first leaves; a second pair (b0, b1) makes it wait. A stale hit distance only culls
// less, so the ray still tests every leaf it must.
template <int Cached>
struct BinderSpecLane {
    BinderCursor<Cached> c;
    bool entered = true;  // false: backtrack before the next visit
    bool walking = true;  // false: the cursor has nothing left
    int32_t a0 = 0, a1 = 0, b0 = 0, b1 = 0;
};

// Still looking for its first leaves: the warp's inner loop runs while any lane is.
template <int Cached>
GROVE_HD bool binder_sp_searching(const BinderSpecLane<Cached>& s) {
    return s.walking && s.a0 >= 0;
}

// One iteration of the warp's inner loop for this lane: a backtrack and a visit, unless the lane
// is done walking or holds two pairs of leaves.
// `loads` counts the table probes (the warp model's; null in the kernel).
template <bool AnyHit, int Cached, class NodeLoader>
GROVE_HD void binder_sp_step(BinderSpecLane<Cached>& s, const BacktrackKeys& keys, const NodeLoader& load_node,
                             const RayBoxPre& bpre, float tmin, float hit_t, int* loads = nullptr) {
    if (!s.walking || s.b0 < 0) return;
    if (!s.entered && !binder_backtrack<AnyHit>(s.c, keys, hit_t, loads)) {
        s.walking = false;
        return;
    }
    int32_t l0, l1;
    s.entered = binder_visit(s.c, load_node, bpre, tmin, hit_t, l0, l1);
    if (l0 >= 0) return;
    if (s.a0 >= 0) {
        s.a0 = l0;
        s.a1 = l1;
    } else {
        s.b0 = l0;
        s.b1 = l1;
    }
}

// The postponed leaves, after the inner loop. False when the ray is done: nothing is left to
// walk, or any hit found a hit.
template <bool AnyHit, int Cached, class TriLoader>
GROVE_HD bool binder_sp_leaves(BinderSpecLane<Cached>& s, const TriLoader& load_tri, const Ray& ray,
                               const RayTriPre& tpre, Hit& hit) {
    bool found = false;
    if (s.a0 < 0)
        found = intersect_leaf<AnyHit>(s.a0, load_tri, ray, tpre, hit) ||
                (s.a1 < 0 && intersect_leaf<AnyHit>(s.a1, load_tri, ray, tpre, hit)) ||
                (s.b0 < 0 && intersect_leaf<AnyHit>(s.b0, load_tri, ray, tpre, hit)) ||
                (s.b1 < 0 && intersect_leaf<AnyHit>(s.b1, load_tri, ray, tpre, hit));
    s.a0 = s.a1 = s.b0 = s.b1 = 0;
    return s.walking && !(AnyHit && found);
}

}  // namespace grove
