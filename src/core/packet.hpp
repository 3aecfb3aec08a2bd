// Packet traversal (Günther, Popov, Seidel, Slusallek 2007, "Realtime Ray Tracing on GPU with
// BVH-based Packet Traversal"): the rays of a packet (one warp on the GPU) walk the tree
// together. Every node the packet visits is tested by all of its rays, each against its own hit
// so far; the packet goes wherever any ray hits and takes first the child most of them reach
// first. Each ray thus meets every leaf its own traversal would, and the tie rule makes the
// results those of the per-ray kernels. Node loads, the traversal state and the control flow
// belong to the packet, so they are uniform across the warp: no divergence and one broadcast
// load per node. Coherent rays (primary rays, in rows or tiles) share most of their nodes;
// incoherent ones pay for the union of their paths.
//
//   trace_packet_stack   the paper's: a packet stack of node references; each ray keeps its
//                        own entry distances beside it, so a pop skips entries no ray needs.
//   trace_packet_binder  stackless: the packet's path as Binder & Keller's bitstack and key
//                        (stackless_binder.hpp); a backtrack finds the pending node in the key
//                        table, or in a small cache of the newest flags with each ray's entry
//                        distance. Beyond the papers: the packet form of stackless_binder.
//
// Written once over a Warp: each(f) runs f on every lane, ballot(p) gathers p over the lanes
// (lane k: bit k). The GPU's warp is its 32 threads, each holding its own lane
// (src/cuda/trace_packet.cu); the host's runs the lanes of a packet in a loop (HostPacketWarp).
#pragma once
#include <cmath>
#include <cstdint>

#include "src/core/stackless_binder.hpp"

namespace grove {

constexpr int packet_size = 32;
constexpr int packet_cache = 4;  // flags with per-ray distances in trace_packet_binder

struct PacketLane : RayState {
    bool live = false;            // holds a ray that still looks (any hit: has found none); votes only then
    bool h0 = false, h1 = false;  // the current node's children, as this ray tests them
    float t0 = 0.0f, t1 = 0.0f;
};
// Per ray, the entry distances of the packet's stack entries (NaN: this ray missed that
// child, so no distance passes `within_hit`, not even with hit.t infinite): traversal_stack_size
// floats outside the lane, which a runtime-indexed array member would move to local memory
// with it (ptxas, sm_90).
struct PacketStackLane : PacketLane {
    float* st = nullptr;
};
// Per ray, the entry distances of trace_packet_binder's cached flags, newest first.
struct PacketBinderLane : PacketLane {
    float ct[packet_cache];
};

GROVE_HD void packet_init(PacketLane& l, const Ray& r, bool valid) {
    init_ray(l, r);
    l.live = valid;
}

// The host's packet: the lanes run one after the other.
template <class Lane>
struct HostPacketWarp {
    Lane* lanes;
    int count;  // 1..32
    template <class F>
    void each(F&& f) {
        for (int k = 0; k < count; ++k) f(lanes[k]);
    }
    template <class P>
    uint32_t ballot(P&& p) const {
        uint32_t b = 0;
        for (int k = 0; k < count; ++k)
            if (p(lanes[k])) b |= 1u << k;
        return b;
    }
};

GROVE_HD float packet_no_entry() { return NAN; }

// This ray's test of the packet's node.
GROVE_HD void packet_test(PacketLane& l, const BvhNode& n) {
    const int mask = test_children(n, l.bpre, l.ray.tmin, l.hit.t, l.t0, l.t1);
    l.h0 = (mask & 1) && l.live;
    l.h1 = (mask & 2) && l.live;
}
// This ray's entry distance into child `slot` (NaN where it missed it).
GROVE_HD float packet_entry(const PacketLane& l, int slot) {
    return slot ? (l.h1 ? l.t1 : packet_no_entry()) : (l.h0 ? l.t0 : packet_no_entry());
}

GROVE_HD int packet_popc(uint32_t x) {
#if GROVE_ON_DEVICE
    return __popc(x);
#else
    return __builtin_popcount(x);
#endif
}

// The packet's verdict on a node: which children some ray hits (bit k: child k), and whether
// child 1 goes first (most of the rays that hit a child reach child 1 first; ties: child 0,
// as trace_stack).
struct PacketChoice {
    uint32_t b0, b1;  // the rays that hit child 0, child 1
    bool first1;
    GROVE_HD int mask() const { return (b0 ? 1 : 0) | (b1 ? 2 : 0); }
};
#ifndef GROVE_PACKET_ORDER
#define GROVE_PACKET_ORDER 0
#endif
// The packet's direction signs (bit a: most of its rays point down axis a), for the split-axis
// order (GROVE_PACKET_ORDER 1: Günther et al.'s, near child first along the node's split axis).
template <class Warp>
GROVE_HD uint32_t packet_signs(Warp& w) {
    const uint32_t live = w.ballot([](const PacketLane& l) { return l.live; });
    const int half = packet_popc(live);
    uint32_t s = 0;
    for (int a = 0; a < 3; ++a)
        if (2 * packet_popc(w.ballot([a](const PacketLane& l) { return l.live && l.ray.dir[a] < 0.0f; })) > half)
            s |= 1u << a;
    return s;
}
template <class Warp>
GROVE_HD PacketChoice packet_vote(Warp& w, const BvhNode& n, uint32_t signs) {
    const uint32_t b0 = w.ballot([](const PacketLane& l) { return l.h0; });
    const uint32_t b1 = w.ballot([](const PacketLane& l) { return l.h1; });
    PacketChoice c{b0, b1, b0 == 0};
#if GROVE_PACKET_ORDER == 1
    if (b0 & b1) c.first1 = low_child_is_1(n.axis_info) != (((signs >> axis_of(n.axis_info)) & 1) != 0);
#else
    (void)n;
    (void)signs;
    if (b0 & b1) {
        const uint32_t pref1 = w.ballot([](const PacketLane& l) { return l.h1 && (!l.h0 || l.t1 < l.t0); });
        c.first1 = 2 * packet_popc(pref1) > packet_popc(b0 | b1);
    }
#endif
    return c;
}

// Every live ray intersects the leaf. False when no ray is left looking (any hit only).
template <bool AnyHit, class Warp, class TriLoader>
GROVE_HD bool packet_leaf(Warp& w, int32_t ref, const TriLoader& load_tri) {
    w.each([&](PacketLane& l) {
        if (l.live && intersect_leaf<AnyHit>(ref, load_tri, l.ray, l.tpre, l.hit) && AnyHit) l.live = false;
    });
    return !AnyHit || w.ballot([](const PacketLane& l) { return l.live; }) != 0;
}

template <bool AnyHit, class Warp, class NodeLoader, class TriLoader>
GROVE_HD void trace_packet_stack(Warp& w, const NodeLoader& load_node, const TriLoader& load_tri) {
    int32_t stack[traversal_stack_size];  // the packet's: the same in every lane
    int sp = 0;
    int32_t node = 0;
    const uint32_t signs = GROVE_PACKET_ORDER == 1 ? packet_signs(w) : 0u;
    for (;;) {
        if (!is_leaf_ref(node)) {
            const BvhNode n = load_node(node);
            w.each([&](PacketLane& l) { packet_test(l, n); });
            const PacketChoice c = packet_vote(w, n, signs);
            if (c.b0 | c.b1) {
                if (c.b0 && c.b1) {
                    const int later = c.first1 ? 0 : 1;
                    w.each([&](PacketStackLane& l) { l.st[sp] = packet_entry(l, later); });
                    stack[sp++] = later ? n.child[1] : n.child[0];
                }
                node = c.first1 ? n.child[1] : n.child[0];
                continue;
            }
        } else if (!packet_leaf<AnyHit>(w, node, load_tri)) {
            return;
        }
        // The newest entry that some ray still needs (its entry within its hit so far).
        for (;;) {
            if (sp == 0) return;
            --sp;
            if (w.ballot([&](const PacketStackLane& l) { return l.live && within_hit(l.st[sp], l.hit.t); })) break;
        }
        node = stack[sp];
    }
}

template <bool AnyHit, class Warp, class NodeLoader, class TriLoader>
GROVE_HD void trace_packet_binder(Warp& w, const BacktrackKeys& keys, const NodeLoader& load_node,
                                  const TriLoader& load_tri) {
    BitStack64 bits;  // the packet's path, as BinderCursor's
    uint64_t key = 1;
    int32_t node = 0;
    const uint32_t signs = GROVE_PACKET_ORDER == 1 ? packet_signs(w) : 0u;
    int32_t cached[packet_cache];  // the newest flags' nodes (-1: none); the lanes hold their distances
#if GROVE_ON_DEVICE
#pragma unroll
#endif
    for (int k = 0; k < packet_cache; ++k) cached[k] = -1;
    for (;;) {
        const BvhNode n = load_node(node);
        w.each([&](PacketLane& l) { packet_test(l, n); });
        const PacketChoice c = packet_vote(w, n, signs);
        int32_t leaf0 = 0, leaf1 = 0;
        HitChildren h;
        if (c.b0 | c.b1)
            h = order_hit_children(n, c.mask(), c.first1 ? 1.0f : 0.0f, c.first1 ? 0.0f : 1.0f, leaf0, leaf1);
        if (h.other >= 0) {  // flagged; cached with each ray's entry distance (static indices only)
#if GROVE_ON_DEVICE
#pragma unroll
#endif
            for (int k = packet_cache - 1; k > 0; --k) cached[k] = cached[k - 1];
            cached[0] = h.other;
            const int slot = h.other_slot;
            w.each([&](PacketBinderLane& l) {
#if GROVE_ON_DEVICE
#pragma unroll
#endif
                for (int k = packet_cache - 1; k > 0; --k) l.ct[k] = l.ct[k - 1];
                l.ct[0] = packet_entry(l, slot);
            });
        }
        if (leaf0 < 0 && !packet_leaf<AnyHit>(w, leaf0, load_tri)) return;
        if (leaf1 < 0 && !packet_leaf<AnyHit>(w, leaf1, load_tri)) return;
        if (h.next >= 0) {
            bits.push(h.other >= 0);
            key = shl1_or(key, static_cast<uint32_t>(h.next_slot));
            node = h.next;
            continue;
        }
        // Backtrack: the newest pending node that some ray still needs (cached flags carry the
        // rays' entry distances; a node found in the table is entered untested).
        for (;;) {
            if (bits.empty()) return;
            key = (key >> bits.drop_done()) ^ 1u;
            bits.take_pending();
            if (cached[0] >= 0) {
                node = cached[0];
#if GROVE_ON_DEVICE
#pragma unroll
#endif
                for (int k = 0; k + 1 < packet_cache; ++k) cached[k] = cached[k + 1];
                cached[packet_cache - 1] = -1;
                const uint32_t need =
                    w.ballot([](const PacketBinderLane& l) { return l.live && within_hit(l.ct[0], l.hit.t); });
                w.each([](PacketBinderLane& l) {
#if GROVE_ON_DEVICE
#pragma unroll
#endif
                    for (int k = 0; k + 1 < packet_cache; ++k) l.ct[k] = l.ct[k + 1];
                });
                if (need) break;
                continue;
            }
            node = binder_find(keys, key);
            if (!is_inner_ref(node)) return;  // a table without the key (the tests catch it): end, not hang
            break;
        }
    }
}

// Rays [first, first + count) as one packet on the host (count <= 32).
template <bool AnyHit, class NodeLoader, class TriLoader>
void trace_host_packet(const BacktrackKeys* keys, const NodeLoader& load_node, const TriLoader& load_tri,
                       const Ray* rays, Hit* hits, int count) {
    if (keys) {
        PacketBinderLane lanes[packet_size];
        for (int k = 0; k < count; ++k) packet_init(lanes[k], rays[k], true);
        HostPacketWarp<PacketBinderLane> w{lanes, count};
        trace_packet_binder<AnyHit>(w, *keys, load_node, load_tri);
        for (int k = 0; k < count; ++k) hits[k] = lanes[k].hit;
    } else {
        PacketStackLane lanes[packet_size];
        float st[packet_size][traversal_stack_size];
        for (int k = 0; k < count; ++k) {
            packet_init(lanes[k], rays[k], true);
            lanes[k].st = st[k];
        }
        HostPacketWarp<PacketStackLane> w{lanes, count};
        trace_packet_stack<AnyHit>(w, load_node, load_tri);
        for (int k = 0; k < count; ++k) hits[k] = lanes[k].hit;
    }
}

}  // namespace grove
