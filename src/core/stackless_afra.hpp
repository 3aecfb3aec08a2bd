// Áfra & Szirmay-Kalos 2014 ("Stackless Multi-BVH Traversal for CPU, MIC and GPU Ray
// Tracing"), on the binary tree: stackless traversal with a bitstack and parent links.
//
// Where Hapala's state machine orders children by the ray's sign on the split axis and must
// re-test the far child after climbing back, this one visits the nearer hit child first (Aila
// and Laine's order) and keeps one bit per level of the current path: bit k set means the far
// child at the k-th inner edge above the current node was hit and is still to be visited.
// Backtracking climbs to the lowest set bit through the parent links alone, then enters that
// level's far child unless a hit found since culls it. The per-ray state is the bitstack, a
// node index and a small register cache of the newest flags (AfraCursor), with no memory
// stack: the path length is the limit (Bits::capacity edges).
#pragma once
#include <cstdint>

#include "src/core/traverse.hpp"

namespace grove {

// (x << 1) | bit for bit 0 or 1. On the device as a funnel shift for the high word and one
// shift-add for the low one; nvcc's 64-bit shift-or also masks the high word first.
GROVE_HD uint64_t shl1_or(uint64_t x, uint32_t bit) {
#if GROVE_ON_DEVICE
    const uint32_t lo = static_cast<uint32_t>(x), hi = static_cast<uint32_t>(x >> 32);
    // One IMAD: from `lo * 2u + bit` ptxas makes a shift and an OR (sm_90, CUDA 13.0).
    uint32_t lo2;
    asm("mad.lo.u32 %0, %1, 2, %2;" : "=r"(lo2) : "r"(lo), "r"(bit));
    return (static_cast<uint64_t>(__funnelshift_l(lo, hi, 1)) << 32) | lo2;
#else
    return (x << 1) | bit;
#endif
}

GROVE_HD int ctz64(uint64_t x) {  // x != 0
#if GROVE_ON_DEVICE
    // The lower nonzero half's trailing zeros as brev + clz: 7 SASS on sm_90, against __ffsll's 10.
    const uint32_t lo = static_cast<uint32_t>(x);
    const bool low = lo != 0;
    const uint32_t w = low ? lo : static_cast<uint32_t>(x >> 32);
    return __clz(__brev(w)) + (low ? 0 : 32);
#else
    return __builtin_ctzll(x);
#endif
}

// One bit per inner-to-inner edge of the current path, the newest edge in bit 0.
struct BitStack64 {
    static constexpr int capacity = 64;
    uint64_t w = 0;
    GROVE_HD bool empty() const { return w == 0; }
    GROVE_HD void push(bool pending) { w = shl1_or(w, pending ? 1u : 0u); }
    // Drops the edges with nothing pending below the newest pending one; returns how many.
    GROVE_HD int drop_done() {
        const int k = ctz64(w);
        w >>= k;
        return k;
    }
    GROVE_HD void take_pending() { w ^= 1u; }  // bit 0 is set here
};

struct BitStack128 {
    static constexpr int capacity = 128;
    uint64_t lo = 0, hi = 0;
    GROVE_HD bool empty() const { return (lo | hi) == 0; }
    GROVE_HD void push(bool pending) {
        hi = (hi << 1) | (lo >> 63);
        lo = (lo << 1) | (pending ? 1u : 0u);
    }
    GROVE_HD int drop_done() {
        const int k = lo ? ctz64(lo) : 64 + ctz64(hi);
        if (k >= 64) {
            lo = hi >> (k - 64);
            hi = 0;
        } else if (k > 0) {
            lo = (lo >> k) | (hi << (64 - k));
            hi >>= k;
        }
        return k;
    }
    GROVE_HD void take_pending() { lo ^= 1u; }
};

// Inner-to-inner edges on a path of a tree of `depth` levels (root 1, leaves counted).
GROVE_HD int afra_edges_needed(int depth) { return depth > 2 ? depth - 2 : 0; }

// The newest flagged children that are still pending (index, entry distance, parent link),
// newest first, in registers: the newest is the lowest set bit's, so backtracking to it needs
// no climb and no reload. A bounded cache, not a stack (Horn et al. 2007's short stack, with the
// bitstack and parent links instead of a restart when it runs dry): an older flag is found by
// climbing. Any size is exact; 2 entries cut conference's node loads by 25-30%.
struct AfraFlag {
    int32_t node = -1;  // -1: empty
    int32_t up = 0;
    float t = 0.0f;
};

// The cache itself, newest first (flag[k].node -1: empty); Afra's and Binder's cursors derive
// from it with their own flag types.
template <class Flag, int Cached>
struct FlagCache {
    static constexpr int size = Cached > 0 ? Cached : 1;
    Flag flag[size];

    // Static indices only, so the entries stay in registers on the GPU.
    GROVE_HD void put(const Flag& f) {
        if (Cached == 0) return;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
        for (int k = size - 1; k > 0; --k) flag[k] = flag[k - 1];
        flag[0] = f;
    }
    // put(f) when p, as selects (no branch): the new entry can go straight into its register.
    GROVE_HD void put_if(bool p, const Flag& f) {
        if (Cached == 0) return;
#if GROVE_ON_DEVICE
#pragma unroll
#endif
        for (int k = size - 1; k > 0; --k) flag[k] = p ? flag[k - 1] : flag[k];
        flag[0] = p ? f : flag[0];
    }
    GROVE_HD Flag take() {
        const Flag f = flag[0];
#if GROVE_ON_DEVICE
#pragma unroll
#endif
        for (int k = 0; k + 1 < size; ++k) flag[k] = flag[k + 1];
        flag[size - 1].node = Flag{}.node;  // the flag type's empty mark
        return f;
    }
};

template <class Bits, int Cached = 2>
struct AfraCursor : FlagCache<AfraFlag, Cached> {
    Bits bits;
    int32_t node = 0;  // the next node to visit
    GROVE_HD void cache(int32_t n, int32_t up, float t) { this->put({n, up, t}); }
};

// A visited node's hit children, nearer first: the hit leaves go to leaf0, leaf1 (leaf refs are
// negative, 0 = none), `next` is the nearer hit inner child to enter (-1: none), in child slot
// `next_slot`, and `other` the farther one when both are inner (-1: none), to be flagged, entered
// at `other_t`, in slot `other_slot`.
struct HitChildren {
    int32_t next = -1, other = -1;
    int next_slot = 0, other_slot = 0;
    float other_t = 0.0f;
};
GROVE_HD HitChildren order_hit_children(const BvhNode& n, int mask, float t0, float t1, int32_t& leaf0,
                                        int32_t& leaf1) {
    HitChildren h;
    leaf0 = leaf1 = 0;
    const bool first0 = mask == 1 || (mask == 3 && t0 <= t1);
    const int32_t a = first0 ? n.child[0] : n.child[1];
    const int32_t b = first0 ? n.child[1] : n.child[0];
    if (is_leaf_ref(a)) {
        leaf0 = a;
    } else {
        h.next = a;
        h.next_slot = first0 ? 0 : 1;
    }
    if (mask == 3) {
        if (is_leaf_ref(b)) {
            if (leaf0 == 0)
                leaf0 = b;
            else
                leaf1 = b;
        } else if (h.next >= 0) {
            h.other = b;
            h.other_slot = first0 ? 1 : 0;
            h.other_t = first0 ? t1 : t0;
        } else {
            h.next = b;
            h.next_slot = first0 ? 1 : 0;
        }
    }
    return h;
}

// Visits c.node: tests its children against [tmin, hit_t]; the hit leaves go to leaf0, leaf1
// (nearer first; leaf refs are negative, 0 = none: the root is nobody's child) for the caller, and the cursor descends
// to the nearer hit inner child, flagging (and caching) the other. Returns false when nothing was entered: the caller
// then intersects the leaves and backtracks from `up`, c.node's parent link.
template <class Bits, int Cached, class NodeLoader>
GROVE_HD bool afra_visit(AfraCursor<Bits, Cached>& c, const NodeLoader& load_node, const RayBoxPre& bpre, float tmin,
                         float hit_t, int32_t& leaf0, int32_t& leaf1, int32_t& up) {
    const BvhNode n = load_node(c.node);
    float t0, t1;
    const int mask = test_children(n, bpre, tmin, hit_t, t0, t1);
    leaf0 = leaf1 = 0;
    up = n.parent;
    if (mask == 0) return false;
    const HitChildren h = order_hit_children(n, mask, t0, t1, leaf0, leaf1);
    if (h.other >= 0)  // flagged, and cached
        c.cache(h.other, encode_parent(c.node, axis_of(n.axis_info), low_child_is_1(n.axis_info) == (h.other_slot == 1)),
                h.other_t);
    if (h.next < 0) return false;
    c.bits.push(h.other >= 0);
    c.node = h.next;
    return true;
}

// From a node that entered nothing, whose parent link is `up`: on to the newest pending child
// that the hit so far (hit_t) does not cull. Returns false when none is left (the ray is done).
template <bool AnyHit, class Bits, int Cached, class NodeLoader>
GROVE_HD bool afra_backtrack(AfraCursor<Bits, Cached>& c, const NodeLoader& load_node, const RayBoxPre& bpre,
                             float tmin, float hit_t, int32_t up) {
    int32_t cur = c.node;  // invariant: `up` is cur's parent link
    for (;;) {
        if (c.bits.empty()) return false;
        if (Cached > 0 && c.flag[0].node >= 0) {  // the newest cached flag is the lowest set bit
            c.bits.drop_done();
            c.bits.take_pending();
            const AfraFlag f = c.take();
            cur = f.node;
            up = f.up;
            if (!AnyHit && !within_hit(f.t, hit_t)) continue;  // the box test's verdict with the hit found since
            c.node = cur;
            return true;
        }
        for (int k = c.bits.drop_done(); k > 0; --k) {
            cur = parent_index(up);
            up = load_node(cur).parent;
        }
        // cur's sibling is the pending child of cur's parent.
        c.bits.take_pending();
        const BvhNode p = load_node(parent_index(up));
        const int side = p.child[0] == cur ? 1 : 0;
        if (!AnyHit) {  // any hit ends at its first hit, so nothing was culled since
            float s0, s1;
            const int m = test_children(p, bpre, tmin, hit_t, s0, s1);
            if (!((m >> side) & 1)) continue;  // beyond the hit found since it was flagged
        }
        c.node = side ? p.child[1] : p.child[0];  // no runtime index: keeps p in registers
        return true;
    }
}

// One node: visit it, intersect its hit leaves (nearer first), then go on to the entered child
// or backtrack. Returns false when the ray is done.
template <bool AnyHit, class Bits, int Cached, class NodeLoader, class TriLoader>
GROVE_HD bool stackless_afra_step(AfraCursor<Bits, Cached>& c, const NodeLoader& load_node, const TriLoader& load_tri,
                                  const Ray& ray, const RayBoxPre& bpre, const RayTriPre& tpre, Hit& hit) {
    int32_t leaf0, leaf1, up;
    const bool entered = afra_visit(c, load_node, bpre, ray.tmin, hit.t, leaf0, leaf1, up);
    if (leaf0 < 0 && intersect_leaf<AnyHit>(leaf0, load_tri, ray, tpre, hit) && AnyHit) return false;
    if (leaf1 < 0 && intersect_leaf<AnyHit>(leaf1, load_tri, ray, tpre, hit) && AnyHit) return false;
    return entered || afra_backtrack<AnyHit>(c, load_node, bpre, ray.tmin, hit.t, up);
}

// One round of the while-while shape: visit (and backtrack through) inner nodes until one hands
// back leaves, then intersect them. `entered` false: backtrack from `up` before the next visit
// (it starts true, with leaf0, leaf1 and up unused). Returns false when the ray is done.
template <bool AnyHit, class Bits, int Cached, class NodeLoader, class TriLoader>
GROVE_HD bool afra_ww_round(AfraCursor<Bits, Cached>& c, const NodeLoader& load_node, const TriLoader& load_tri,
                            const Ray& ray, const RayBoxPre& bpre, const RayTriPre& tpre, Hit& hit, bool& entered,
                            int32_t& leaf0, int32_t& leaf1, int32_t& up) {
    for (;;) {
        if (!entered && !afra_backtrack<AnyHit>(c, load_node, bpre, ray.tmin, hit.t, up)) return false;
        entered = afra_visit(c, load_node, bpre, ray.tmin, hit.t, leaf0, leaf1, up);
        if (leaf0 < 0) break;
    }
    if (intersect_leaf<AnyHit>(leaf0, load_tri, ray, tpre, hit) && AnyHit) return false;
    if (leaf1 < 0 && intersect_leaf<AnyHit>(leaf1, load_tri, ray, tpre, hit) && AnyHit) return false;
    return true;
}

// The same traversal in Aila & Laine's while-while shape, round after round. Per ray it does
// exactly what trace_stackless_afra does, in the same order; on a GPU the lanes that reach a
// leaf wait at the inner loop's end, so a warp tests its leaves together instead of one lane's
// at every node.
template <bool AnyHit, class Bits, int Cached = 2, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stackless_afra_ww(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    AfraCursor<Bits, Cached> c;
    int32_t leaf0 = 0, leaf1 = 0, up = 0;
    bool entered = true;
    while (afra_ww_round<AnyHit>(c, load_node, load_tri, ray, bpre, tpre, hit, entered, leaf0, leaf1, up)) {
    }
    return hit;
}

template <bool AnyHit, class Bits, int Cached = 2, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stackless_afra(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    AfraCursor<Bits, Cached> c;
    while (stackless_afra_step<AnyHit>(c, load_node, load_tri, ray, bpre, tpre, hit)) {
    }
    return hit;
}

// The narrowest bitstack for a tree's depth, or false when even 128 edges are too few.
template <class F>
bool with_afra_bits(int depth, F&& f) {
    const int e = afra_edges_needed(depth);
    if (e <= BitStack64::capacity) {
        f(BitStack64{});
        return true;
    }
    if (e <= BitStack128::capacity) {
        f(BitStack128{});
        return true;
    }
    return false;
}

}  // namespace grove
