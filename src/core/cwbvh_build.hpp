// The collapse of a binary tree into the compressed 8-wide layout (Ylitie et al. 2017), as
// per-node steps that both backends run level by level: plan a wide node (which binary
// subtrees and triangle runs fill its eight slots), count its inner children and triangles,
// scan the counts, then write the node, its triangles and the next level's tasks. The
// arithmetic is exact or rounded the same way on host and device (no contraction, frexp for the
// exponents), so the CPU and GPU trees are equal node for node.
//
// The plan is greedy where the paper's is an SAH-optimal dynamic program: from a binary node's
// two children it opens the inner child of largest surface area while the children fit in
// eight slots. A leaf takes one slot per three triangles (the meta field's unary count holds at
// most three), a split leaf's slots each with the tight box of its triangles; a leaf too big to
// fit becomes a wide node of its own. Slots are assigned per ray octant (the paper's section
// 3.2), greedily: the child farthest back along an octant's diagonal takes that octant's slot,
// so rays of that octant visit the children roughly front to back.
#pragma once
#include <cmath>
#include <cstdint>

#include "grove/bvh.hpp"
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
    int32_t wrap;   // a leaf that becomes a wide node of its own
};

// Up to eight slots in slot order; node == -1 && count == 0 is an empty slot.
struct CwbvhPlan {
    CwbvhItem slot[8];
    Aabb box;
    uint32_t inner;  // inner (and wrapped) slots: the children to allocate
    uint32_t tris;   // triangles in leaf slots
};

GROVE_HD int cwbvh_item_slots(const CwbvhItem& it) {
    return it.node >= 0 || it.wrap ? 1 : (it.count + 2) / 3;
}
GROVE_HD int cwbvh_child_slots(const BvhNode& n, int k) {
    const int32_t ref = n.child[k];
    return is_leaf_ref(ref) ? (leaf_count(ref) + 2) / 3 : 1;
}
GROVE_HD double cwbvh_area(const Aabb& b) {
    const double dx = dsub_rn(b.hi.x, b.lo.x), dy = dsub_rn(b.hi.y, b.lo.y), dz = dsub_rn(b.hi.z, b.lo.z);
    return dadd_rn(dadd_rn(dmul_rn(dx, dy), dmul_rn(dy, dz)), dmul_rn(dz, dx));
}
GROVE_HD Aabb cwbvh_tris_box(const BvhView& b, int32_t first, int32_t count) {
    Aabb box = empty_box();
    for (int32_t i = first; i < first + count; ++i) {
        const PackedTri& t = b.tris[i];
        box = merge(merge(merge(box, t.v0), t.v1), t.v2);
    }
    return box;
}

// Items holds at most ten entries: two children, or up to eight after opening.
struct CwbvhItems {
    CwbvhItem v[10];
    int n = 0;
    GROVE_HD void push(const CwbvhItem& it) { v[n++] = it; }
    GROVE_HD void erase_at(int i) {
        for (int k = i; k + 1 < n; ++k) v[k] = v[k + 1];
        --n;
    }
    GROVE_HD int slots() const {
        int s = 0;
        for (int k = 0; k < n; ++k) s += cwbvh_item_slots(v[k]);
        return s;
    }
};

GROVE_HD void cwbvh_add_child(CwbvhItems& items, const BvhNode& n, int k) {
    const int32_t ref = n.child[k];
    if (!is_leaf_ref(ref)) {
        items.push({child_box(n, k), ref, 0, 0, 0});
    } else if (leaf_count(ref) > 0) {  // the empty leaf of a one-leaf tree takes no slot
        items.push({child_box(n, k), -1, leaf_first(ref), leaf_count(ref), 0});
    }
}

GROVE_HD void cwbvh_plan(const BvhView& b, const CwbvhTask& t, CwbvhPlan& plan) {
    CwbvhItems items;
    if (t.ref >= 0) {
        const BvhNode& n = b.nodes[t.ref];
        cwbvh_add_child(items, n, 0);
        cwbvh_add_child(items, n, 1);
    } else {
        const int32_t first = leaf_first(t.ref), count = leaf_count(t.ref);
        items.push({cwbvh_tris_box(b, first, count), -1, first, count, 0});
    }
    // Wrap the largest leaves until the children fit (two children of 15 triangles need 10).
    while (items.slots() > 8) {
        int big = 0;
        for (int k = 1; k < items.n; ++k)
            if (cwbvh_item_slots(items.v[k]) > cwbvh_item_slots(items.v[big])) big = k;
        items.v[big].wrap = 1;
    }
    // Open the largest inner children while their children fit.
    for (;;) {
        const int total = items.slots();
        int best = -1;
        double best_area = -1;
        for (int k = 0; k < items.n; ++k) {
            if (items.v[k].node < 0) continue;
            const BvhNode& n = b.nodes[items.v[k].node];
            if (total - 1 + cwbvh_child_slots(n, 0) + cwbvh_child_slots(n, 1) > 8) continue;
            const double a = cwbvh_area(items.v[k].box);
            if (a > best_area) {
                best = k;
                best_area = a;
            }
        }
        if (best < 0) break;
        const BvhNode& n = b.nodes[items.v[best].node];
        items.erase_at(best);
        cwbvh_add_child(items, n, 0);
        cwbvh_add_child(items, n, 1);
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
    double cost[8][8];
    for (int i = 0; i < count; ++i) {
        const Aabb& bx = slots[i].box;
        const double dx = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.x, bx.hi.x)), cx);
        const double dy = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.y, bx.hi.y)), cy);
        const double dz = dsub_rn(dmul_rn(0.5, dadd_rn(bx.lo.z, bx.hi.z)), cz);
        for (int s = 0; s < 8; ++s)
            cost[i][s] = dadd_rn(dadd_rn((s & 4) ? -dx : dx, (s & 2) ? -dy : dy), (s & 1) ? -dz : dz);
    }
    int slot_of[8], child_in[8];
    for (int k = 0; k < 8; ++k) slot_of[k] = child_in[k] = -1;
    for (int round = 0; round < count; ++round) {
        int bi = -1, bs = -1;
        for (int i = 0; i < count; ++i) {
            if (slot_of[i] >= 0) continue;
            for (int s = 0; s < 8; ++s)
                if (child_in[s] < 0 && (bi < 0 || cost[i][s] < cost[bi][bs])) bi = i, bs = s;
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
        if (plan.slot[s].node >= 0 || plan.slot[s].wrap) ++plan.inner;
        else plan.tris += static_cast<uint32_t>(plan.slot[s].count);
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
