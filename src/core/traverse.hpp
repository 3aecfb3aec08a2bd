// Per-ray traversal bodies shared by the CPU backend and the simple GPU kernels: leaf
// intersection, a stack traversal, and the Hapala 2011 stackless state machine.
#pragma once
#include <cstdint>

#include "grove/bvh.hpp"
#include "src/core/intersect.hpp"

namespace grove {

// The deepest tree a fixed-size traversal stack can hold. Builders report depth, and the
// stack kernels refuse deeper trees (the stackless ones have no limit).
constexpr int traversal_stack_size = 64;

// Plain loads; the GPU kernels pass their own loaders (__ldg, texture objects).
struct DirectNodeLoader {
    const BvhNode* nodes;
    GROVE_HD BvhNode operator()(int32_t i) const { return nodes[i]; }
};
struct DirectTriLoader {
    const PackedTri* tris;
    GROVE_HD void operator()(int32_t i, Vec3& v0, Vec3& v1, Vec3& v2, int32_t& prim) const {
        const PackedTri& t = tris[i];
        v0 = t.v0;
        v1 = t.v1;
        v2 = t.v2;
        prim = t.prim;
    }
};

// Intersects a leaf's triangles; closest hit narrows hit.t. Returns true when any_hit found one.
template <bool AnyHit, class TriLoader>
GROVE_HD bool intersect_leaf(int32_t ref, const TriLoader& load_tri, const Ray& ray, const RayTriPre& pre,
                             Hit& hit) {
    const int32_t first = leaf_first(ref);
    const int32_t end = first + leaf_count(ref);
    for (int32_t i = first; i < end; ++i) {
        Vec3 v0, v1, v2;
        int32_t prim;
        load_tri(i, v0, v1, v2, prim);
        float t, u, v;
        // Ties at equal t go to the smaller primitive index, so every kernel agrees.
        if (ray_triangle(ray, pre, v0, v1, v2, ray.tmin, hit.t, t, u, v) &&
            (t < hit.t || hit.prim < 0 || prim < hit.prim)) {
            hit = {t, prim, u, v};
            if (AnyHit) return true;
        }
    }
    return false;
}

GROVE_HD Hit miss_hit(const Ray& ray) { return {ray.tmax, -1, 0.0f, 0.0f}; }

// Tests both children of a node; returns a mask (bit k: child k hit) and their entry distances.
GROVE_HD int test_children(const BvhNode& n, const RayBoxPre& pre, float tmin, float tmax, float& t0,
                           float& t1) {
    const bool h0 = ray_box(pre, n.c0_lo_x, n.c0_hi_x, n.c0_lo_y, n.c0_hi_y, n.c0_lo_z, n.c0_hi_z, tmin, tmax, t0);
    const bool h1 = ray_box(pre, n.c1_lo_x, n.c1_hi_x, n.c1_lo_y, n.c1_hi_y, n.c1_lo_z, n.c1_hi_z, tmin, tmax, t1);
    return (h0 ? 1 : 0) | (h1 ? 2 : 0);
}

// Stack traversal, nearer child first (Aila & Laine's order).
template <bool AnyHit, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stack(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    int32_t stack[traversal_stack_size];
    int sp = 0;
    int32_t cur = 0;
    for (;;) {
        const BvhNode n = load_node(cur);
        float t0, t1;
        const int mask = test_children(n, bpre, ray.tmin, hit.t, t0, t1);
        int32_t next = -0x7fffffff - 1;  // none
        bool have = false;
        if (mask == 3) {
            const bool first0 = t0 <= t1;
            const int32_t a = first0 ? n.child[0] : n.child[1];
            const int32_t b = first0 ? n.child[1] : n.child[0];
            // Leaves are handled at once; inner nodes go on the stack or become next.
            if (is_leaf_ref(a)) {
                if (intersect_leaf<AnyHit>(a, load_tri, ray, tpre, hit) && AnyHit) return hit;
            } else {
                next = a;
                have = true;
            }
            if (is_leaf_ref(b)) {
                if (intersect_leaf<AnyHit>(b, load_tri, ray, tpre, hit) && AnyHit) return hit;
            } else if (have) {
                stack[sp++] = b;
            } else {
                next = b;
                have = true;
            }
        } else if (mask != 0) {
            const int32_t a = mask == 1 ? n.child[0] : n.child[1];
            if (is_leaf_ref(a)) {
                if (intersect_leaf<AnyHit>(a, load_tri, ray, tpre, hit) && AnyHit) return hit;
            } else {
                next = a;
                have = true;
            }
        }
        if (!have) {
            if (sp == 0) break;
            next = stack[--sp];
        }
        cur = next;
    }
    return hit;
}

// ---- Hapala, Davidovic, Wald, Havran, Slusallek 2011: stackless traversal ----
// State (node, from): `from_parent` at node p tests p's children (both boxes are stored in
// p) and enters the near one if hit, else the far one; `from_sibling` at p tests only p's
// far child; `from_child` at c means c's subtree is done: if c is its parent's near child,
// continue with the parent's far child, else go up. The near child is chosen by the sign of
// the ray direction on the node's split axis, so the order is independent of hit distances.
enum StacklessFrom : int32_t { from_parent = 0, from_sibling = 1, from_child = 2 };

struct StacklessCursor {
    int32_t node = 0;
    int32_t from = from_parent;
};

GROVE_HD int near_child(const BvhNode& n, const Ray& ray) {
    const int axis = axis_of(n.axis_info);
    const int lo = low_child_is_1(n.axis_info) ? 1 : 0;
    return get(ray.dir, axis) >= 0.0f ? lo : 1 - lo;
}

// Step results: a leaf reference (< 0) to intersect now, `stackless_continue`, or `stackless_done`.
constexpr int32_t stackless_continue = 0;
constexpr int32_t stackless_done = 1;

// The subtree of c.node is done and `up` is c.node's parent link: go to the parent, as its
// far child next (this was the near child) or further up. At the root the next step ends.
GROVE_HD void stackless_climb(StacklessCursor& c, int32_t up, const Ray& ray) {
    c.from = from_child;
    if (c.node == 0) return;
    const bool is_near = (get(ray.dir, parent_axis(up)) >= 0.0f) == is_low_child(up);
    c.from = is_near ? from_sibling : from_child;
    c.node = parent_index(up);
}

template <class NodeLoader>
GROVE_HD int32_t stackless_step(StacklessCursor& c, const NodeLoader& load_node, const Ray& ray,
                                const RayBoxPre& pre, float tmax) {
    if (c.from == from_child) {
        if (c.node == 0) return stackless_done;
        // One load: the parent link carries the parent's axis and this node's side.
        stackless_climb(c, load_node(c.node).parent, ray);
        return stackless_continue;
    }
    const BvhNode n = load_node(c.node);
    const int nc = near_child(n, ray);
    float t0, t1;
    const int mask = test_children(n, pre, ray.tmin, tmax, t0, t1);
    int target;  // which child to enter, or -1
    if (c.from == from_parent) {
        target = (mask >> nc) & 1 ? nc : ((mask >> (1 - nc)) & 1 ? 1 - nc : -1);
    } else {
        target = (mask >> (1 - nc)) & 1 ? 1 - nc : -1;
    }
    // When this node's subtree is done, climb at once with the parent link already loaded,
    // instead of a from_child step that would load it again (Hapala's state machine, one
    // dependent load fewer per ascent; the visiting order is unchanged).
    if (target < 0) {
        if (c.node == 0) return stackless_done;
        stackless_climb(c, n.parent, ray);
        return stackless_continue;
    }
    const int32_t ref = target ? n.child[1] : n.child[0];  // no runtime index: keeps n in registers
    if (!is_leaf_ref(ref)) {
        c.node = ref;
        c.from = from_parent;
        return stackless_continue;
    }
    // A leaf: after it, the near child's sibling is next; after the far child, go up.
    if (target == nc) c.from = from_sibling;
    else stackless_climb(c, n.parent, ray);
    return ref;
}

template <bool AnyHit, class NodeLoader, class TriLoader>
GROVE_HD Hit trace_stackless(const NodeLoader& load_node, const TriLoader& load_tri, Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    StacklessCursor c;
    for (;;) {
        const int32_t r = stackless_step(c, load_node, ray, bpre, hit.t);
        if (r == stackless_done) break;
        if (r < 0 && intersect_leaf<AnyHit>(r, load_tri, ray, tpre, hit) && AnyHit) break;
    }
    return hit;
}

}  // namespace grove
