// The collapse of a binary tree into the compressed 8-wide layout (Ylitie et al. 2017), as
// per-node steps that both backends run level by level: plan a wide node (which binary
// subtrees and triangle runs fill its eight slots), count its inner children and triangles,
// scan the counts, then write the node, its triangles and the next level's tasks. The
// arithmetic is exact or rounded the same way on host and device (no contraction, frexp for the
// exponents), so the CPU and GPU trees are equal node for node.
//
// Which binary subtrees fill a wide node's slots follows the paper's SAH-optimal dynamic
// program (section 3.1), computed bottom-up first (cwbvh_cost_climb). A leaf takes one slot per
// three triangles (the meta field's unary count holds at most three), a split leaf's slots each
// with the (widened) box of its triangles; a leaf given fewer slots becomes a wide node of its own.
// Slots are assigned per ray octant (the paper's section
// 3.2), greedily: the child farthest back along an octant's diagonal takes that octant's slot,
// so rays of that octant visit the children roughly front to back.
#pragma once
#include <cmath>
#include <cstdint>

#include "grove/bvh.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/math.hpp"

namespace grove {

// A wide node to fill: from binary inner node `ref` (>= 0; its two children are the first
// items) or from a wrapped leaf (`ref` < 0, a leaf reference). `node` is its index.
struct CwbvhTask {
    int32_t ref;
    uint32_t node;
};

struct CwbvhItem {
    Aabb box;
    int32_t node;   // binary inner node, or -1 for triangles
    int32_t first;  // triangles [first, first + count) of the binary tree
    int32_t count;
    int32_t wrap;  // a leaf that becomes a wide node of its own
};

// Up to eight slots in slot order; node == -1 && count == 0 is an empty slot.
struct CwbvhPlan {
    CwbvhItem slot[8];
    Aabb box;
    uint32_t inner;  // inner (and wrapped) slots: the children to allocate
    uint32_t tris;   // triangles in leaf slots
};

GROVE_HD double cwbvh_area(const Aabb& b) {
    const double dx = dsub_rn(b.hi.x, b.lo.x), dy = dsub_rn(b.hi.y, b.lo.y), dz = dsub_rn(b.hi.z, b.lo.z);
    return dadd_rn(dadd_rn(dmul_rn(dx, dy), dmul_rn(dy, dz)), dmul_rn(dz, dx));
}
// A run of a split leaf's triangles gets the boxes a binary builder stores for them
// (widen_for_traversal), with the root box's magnitude as the scene scale: at least the
// builders' (the root box holds every centroid), so the slack covers the same ray origins.
GROVE_HD Aabb cwbvh_tris_box(const BvhView& b, int32_t first, int32_t count) {
    const float scene_scale = box_magnitude(merge(child_box(b.nodes[0], 0), child_box(b.nodes[0], 1)));
    Aabb box = empty_box();
    for (int32_t i = first; i < first + count; ++i) {
        const PackedTri& t = b.tris[i];
        box = merge(box, widen_for_traversal(triangle_box(t.v0, t.v1, t.v2), scene_scale));
    }
    return box;
}

// A wide node's children before leaves split into slots: at most eight, since every item
// takes at least one of the eight slots.
struct CwbvhItems {
    CwbvhItem v[8];
    int n = 0;
    GROVE_HD void push(const CwbvhItem& it) { v[n++] = it; }
};

// ---- The SAH-optimal choice of Ylitie et al. (section 3.1), adapted to leaves of up to 15
// triangles: cost[8 * n + i - 1] is the least SAH cost of binary node n's subtree when it may
// take at most i slots of its wide parent; either one slot (n becomes a wide node of its own:
// node cost times its area, plus the best split of its children over eight slots) or its
// children's subtrees share the i slots. A leaf of c triangles takes ceil(c / 3) slots, or one
// if wrapped in a wide node of its own.
constexpr float cwbvh_node_cost = 1.0f;
constexpr float cwbvh_tri_cost = 0.3f;
constexpr float cwbvh_inf = 3.0e38f;

// Costs of child k of binary node n for budgets 0..8 (index = budget).
GROVE_HD void cwbvh_child_costs(const float* cost, const BvhNode& n, int k, float c[9]) {
    const int32_t ref = n.child[k];
    if (!is_leaf_ref(ref)) {
        c[0] = cwbvh_inf;
        for (int i = 1; i <= 8; ++i) c[i] = cost[8 * ref + i - 1];
        return;
    }
    const int32_t count = leaf_count(ref);
    if (count == 0) {  // the empty leaf of a one-leaf tree
        for (int i = 0; i <= 8; ++i) c[i] = 0.0f;
        return;
    }
    const float a = static_cast<float>(cwbvh_area(child_box(n, k)));
    const float leaf = mul_rn(mul_rn(a, static_cast<float>(count)), cwbvh_tri_cost);
    const float wrapped = add_rn(mul_rn(a, cwbvh_node_cost), leaf);
    const int need = (count + 2) / 3;
    c[0] = cwbvh_inf;
    for (int i = 1; i <= 8; ++i) c[i] = i >= need ? leaf : wrapped;
}

// The best split of budget j between the children (ca, cb): the cost, and the first k that
// reaches it.
GROVE_HD float cwbvh_split(const float ca[9], const float cb[9], int j, int& best_k) {
    float best = cwbvh_inf;
    best_k = -1;
    for (int k = 0; k <= j; ++k) {
        const float c = add_rn(ca[k], cb[j - k]);
        if (c < best) {
            best = c;
            best_k = k;
        }
    }
    return best;
}

// Node n's costs from its children's (which must be done).
GROVE_HD void cwbvh_cost_node(const BvhView& b, float* cost, int32_t node) {
    const BvhNode& n = b.nodes[node];
    float ca[9], cb[9];
    cwbvh_child_costs(cost, n, 0, ca);
    cwbvh_child_costs(cost, n, 1, cb);
    int k;
    const Aabb box = {vmin(child_box(n, 0).lo, child_box(n, 1).lo), vmax(child_box(n, 0).hi, child_box(n, 1).hi)};
    const float own = add_rn(mul_rn(static_cast<float>(cwbvh_area(box)), cwbvh_node_cost), cwbvh_split(ca, cb, 8, k));
    float prev = own;
    for (int i = 1; i <= 8; ++i) {
        const float split = cwbvh_split(ca, cb, i, k);
        float c = split < own ? split : own;
        if (prev < c) c = prev;
        cost[8 * node + i - 1] = c;
        prev = c;
    }
}

GROVE_HD int cwbvh_inner_children(const BvhNode& n) {
    return (is_leaf_ref(n.child[0]) ? 0 : 1) + (is_leaf_ref(n.child[1]) ? 0 : 1);
}

// The costs bottom-up, run for every binary node: a node whose children are leaves starts a
// climb, and a node is computed by the last of its inner children to arrive (atomic_visit's
// acq_rel makes the other child's costs visible). The values do not depend on the order.
GROVE_HD void cwbvh_cost_climb(const BvhView& b, float* cost, int32_t* arrivals, int32_t start) {
    if (cwbvh_inner_children(b.nodes[start]) != 0) return;
    int32_t node = start;
    for (;;) {
        cwbvh_cost_node(b, cost, node);
        const int32_t p = parent_index(b.nodes[node].parent);
        if (p < 0) return;
        if (atomic_visit(&arrivals[p]) + 1 < cwbvh_inner_children(b.nodes[p])) return;
        node = p;
    }
}

// The items of a wide node whose slots the children of binary node `node` share (budget 8),
// following the costs: an inner child with budget j splits further if that beats one slot,
// i.e. if its cost for j slots is below its cost for one (a wide node of its own).
GROVE_HD void cwbvh_expand(const BvhView& b, const float* cost, int32_t node, CwbvhItems& items) {
    struct Entry {
        int32_t node;
        int budget;
    };
    Entry todo[4];  // each waiting entry has a budget of at least 2, and they sum to at most 8
    int sp = 0;
    todo[sp++] = {node, 8};
    while (sp > 0) {
        const Entry e = todo[--sp];
        const BvhNode& n = b.nodes[e.node];
        float ca[9], cb[9];
        cwbvh_child_costs(cost, n, 0, ca);
        cwbvh_child_costs(cost, n, 1, cb);
        int k;
        cwbvh_split(ca, cb, e.budget, k);
        const int budgets[2] = {k, e.budget - k};
        for (int c = 1; c >= 0; --c) {  // child 0 ends up first in items
            const int32_t ref = n.child[c];
            const int j = budgets[c];
            if (is_leaf_ref(ref)) {
                if (leaf_count(ref) == 0) continue;
                CwbvhItem it{child_box(n, c), -1, leaf_first(ref), leaf_count(ref), 0};
                it.wrap = j < (it.count + 2) / 3 ? 1 : 0;
                items.push(it);
                continue;
            }
            if (j >= 2 && cost[8 * ref + j - 1] < cost[8 * ref])
                todo[sp++] = {ref, j};
            else
                items.push({child_box(n, c), ref, 0, 0, 0});
        }
    }
}

// The plan of the wide node of task t, from the costs of cwbvh_cost_climb.
GROVE_HD void cwbvh_plan(const BvhView& b, const CwbvhTask& t, CwbvhPlan& plan, const float* cost) {
    CwbvhItems items;
    if (t.ref >= 0) {
        cwbvh_expand(b, cost, t.ref, items);
    } else {
        const int32_t first = leaf_first(t.ref), count = leaf_count(t.ref);
        items.push({cwbvh_tris_box(b, first, count), -1, first, count, 0});
    }
    // One entry per slot: leaves of more than three triangles split into runs of three.
    CwbvhItem slots[8];
    int count = 0;
    for (int k = 0; k < items.n; ++k) {
        const CwbvhItem& it = items.v[k];
        if (it.node >= 0 || it.wrap || it.count <= 3) {
            slots[count++] = it;
            continue;
        }
        for (int32_t f = it.first; f < it.first + it.count; f += 3) {
            const int32_t c = it.first + it.count - f < 3 ? it.first + it.count - f : 3;
            slots[count++] = {cwbvh_tris_box(b, f, c), -1, f, c, 0};
        }
    }
    Aabb box = empty_box();
    for (int i = 0; i < count; ++i) box = merge(merge(box, slots[i].box.lo), slots[i].box.hi);
    // Octant slot assignment: the cost of child i in slot s is its centroid's offset from the
    // node's along the diagonal of octant s (slot s is first for rays whose direction is
    // negative exactly on the axes of s's bits 2, 1, 0 = x, y, z). Greedy: the cheapest free
    // (child, slot) pair next, ties to the first child, then the first slot.
    const double cx = dmul_rn(0.5, dadd_rn(box.lo.x, box.hi.x));
    const double cy = dmul_rn(0.5, dadd_rn(box.lo.y, box.hi.y));
    const double cz = dmul_rn(0.5, dadd_rn(box.lo.z, box.hi.z));
    double slot_cost[8][8];
    for (int i = 0; i < count; ++i) {
        const Aabb& bx = slots[i].box;
        const double dx = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.x, bx.hi.x)), cx);
        const double dy = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.y, bx.hi.y)), cy);
        const double dz = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.z, bx.hi.z)), cz);
        for (int s = 0; s < 8; ++s)
            slot_cost[i][s] = dadd_rn(dadd_rn((s & 4) ? -dx : dx, (s & 2) ? -dy : dy), (s & 1) ? -dz : dz);
    }
    int slot_of[8], child_in[8];
    for (int k = 0; k < 8; ++k) slot_of[k] = child_in[k] = -1;
    for (int round = 0; round < count; ++round) {
        int bi = -1, bs = -1;
        for (int i = 0; i < count; ++i) {
            if (slot_of[i] >= 0) continue;
            for (int s = 0; s < 8; ++s)
                if (child_in[s] < 0 && (bi < 0 || slot_cost[i][s] < slot_cost[bi][bs])) bi = i, bs = s;
        }
        slot_of[bi] = bs;
        child_in[bs] = bi;
    }
    plan.box = box;
    plan.inner = 0;
    plan.tris = 0;
    for (int s = 0; s < 8; ++s) {
        if (child_in[s] < 0) {
            plan.slot[s] = {empty_box(), -1, 0, 0, 0};
            continue;
        }
        plan.slot[s] = slots[child_in[s]];
        if (plan.slot[s].node >= 0 || plan.slot[s].wrap)
            ++plan.inner;
        else
            plan.tris += static_cast<uint32_t>(plan.slot[s].count);
    }
}

// The smallest e with extent <= 255 * 2^e, from the exact binary exponent (frexp).
GROVE_HD int cwbvh_min_exponent(double extent) {
    if (!(extent > 0)) return -126;
    int k;
    const double m = frexp(extent / 255.0, &k);  // extent / 255 = m * 2^k, m in [0.5, 1)
    const int e = m == 0.5 ? k - 1 : k;
    return e < -126 ? -126 : e;
}

// Per axis the smallest power-of-two step with which 255 steps from the node's low corner
// reach every child's high plane; planes round outwards (floor / ceil), in double precision,
// so each quantized box contains its child's box. Returns false if an extent does not fit.
GROVE_HD bool cwbvh_quantize(const CwbvhPlan& plan, CwbvhNode& n) {
    uint8_t* qlo[3] = {n.qlo_x, n.qlo_y, n.qlo_z};
    uint8_t* qhi[3] = {n.qhi_x, n.qhi_y, n.qhi_z};
    uint8_t* ex[3] = {&n.ex, &n.ey, &n.ez};
    for (int a = 0; a < 3; ++a) {
        const double p = get(plan.box.lo, a);
        int e = cwbvh_min_exponent(dsub_rn(get(plan.box.hi, a), p));
        for (;; ++e) {
            if (e > 127) return false;
            const double step = ldexp(1.0, e);
            bool ok = true;
            for (int s = 0; s < 8 && ok; ++s) {
                const CwbvhItem& it = plan.slot[s];
                if (it.node < 0 && it.count == 0) continue;
                const double lo = floor(dsub_rn(get(it.box.lo, a), p) / step);
                const double hi = ceil(dsub_rn(get(it.box.hi, a), p) / step);
                if (lo < 0 || hi > 255) {
                    ok = false;
                    break;
                }
                qlo[a][s] = static_cast<uint8_t>(lo);
                qhi[a][s] = static_cast<uint8_t>(hi);
            }
            if (ok) break;
        }
        *ex[a] = static_cast<uint8_t>(e + 127);
    }
    return true;
}

// Writes the planned node at t.node with its inner children from child_base (slot order) and
// its triangles from tri_base; the children's tasks go to next[0 .. plan.inner). Returns false
// if the quantization failed (the caller reports it).
GROVE_HD bool cwbvh_write(const BvhView& b, const CwbvhTask& t, const CwbvhPlan& plan, uint32_t child_base,
                          uint32_t tri_base, CwbvhNode* nodes, PackedTri* tris, CwbvhTask* next) {
    CwbvhNode n{};
    n.px = plan.box.lo.x;
    n.py = plan.box.lo.y;
    n.pz = plan.box.lo.z;
    const bool ok = cwbvh_quantize(plan, n);
    n.child_base = child_base;
    n.tri_base = tri_base;
    uint32_t offset = 0, j = 0;
    for (int s = 0; s < 8; ++s) {
        const CwbvhItem& it = plan.slot[s];
        if (it.node >= 0 || it.wrap) {
            n.imask = static_cast<uint8_t>(n.imask | (1u << s));
            n.meta[s] = static_cast<uint8_t>((1u << 5) | (24u + s));
            next[j] = {it.node >= 0 ? it.node : make_leaf_ref(it.first, it.count), child_base + j};
            ++j;
        } else if (it.count > 0) {
            n.meta[s] = static_cast<uint8_t>((((1u << it.count) - 1u) << 5) | offset);
            for (int32_t k = 0; k < it.count; ++k) tris[tri_base + offset + k] = b.tris[it.first + k];
            offset += static_cast<uint32_t>(it.count);
        }
    }
    nodes[t.node] = n;
    return ok;
}

}  // namespace grove
