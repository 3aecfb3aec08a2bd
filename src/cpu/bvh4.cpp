// The 4-wide tree: a collapse of the binary tree, and the CPU's stack_bvh4 over it, the body
// the GPU's aila_bvh4 kernels run (trace_bvh4_ww, src/core/bvh4.hpp; four box tests per SSE
// register here). The box test is ray_box's, lane for lane, and leaves go through the shared
// intersect_leaf with its tie rule, so the closest hits are the binary traversal's; only the
// visiting order differs, which can move a hit at an ulp-level tie on a box boundary (the
// tests' tolerance).
#include "src/core/bvh4.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {
namespace {

struct Item {
    Aabb box;
    int32_t ref;  // binary node (>= 0) or leaf reference
};

int32_t collapse(const BvhView& b, int32_t node, HostBvh4& out, int depth) {
    out.depth = std::max(out.depth, depth);
    const BvhNode& n = b.nodes[node];
    Item items[4] = {{child_box(n, 0), n.child[0]}, {child_box(n, 1), n.child[1]}};
    int count = 2;
    while (count < 4) {
        int best = -1;
        double best_area = -1;
        for (int k = 0; k < count; ++k)
            if (!is_leaf_ref(items[k].ref) && half_area(items[k].box) > best_area) {
                best = k;
                best_area = half_area(items[k].box);
            }
        if (best < 0) break;
        const BvhNode& c = b.nodes[items[best].ref];
        items[best] = {child_box(c, 0), c.child[0]};
        items[count++] = {child_box(c, 1), c.child[1]};
    }
    const int32_t me = static_cast<int32_t>(out.nodes.size());
    out.nodes.emplace_back();
    Bvh4Node w{};
    w.count = count;
    for (int k = 0; k < 4; ++k) {
        const Item& it = items[k < count ? k : 0];
        w.lo_x[k] = it.box.lo.x, w.hi_x[k] = it.box.hi.x;
        w.lo_y[k] = it.box.lo.y, w.hi_y[k] = it.box.hi.y;
        w.lo_z[k] = it.box.lo.z, w.hi_z[k] = it.box.hi.z;
        w.child[k] = k < count ? it.ref : done_ref;
    }
    for (int k = 0; k < count; ++k)
        if (!is_leaf_ref(items[k].ref)) w.child[k] = collapse(b, items[k].ref, out, depth + 1);
    out.nodes[me] = w;
    return me;
}

}  // namespace

HostBvh4 collapse_bvh4(const BvhView& b) {
    if (b.node_count <= 0) throw Error("collapse_bvh4: the tree has no nodes");
    HostBvh4 out;
    out.nodes.reserve(static_cast<size_t>(b.node_count) / 2 + 1);
    collapse(b, 0, out, 1);
    return out;
}

void trace_cpu_bvh4(const Bvh4View& b, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    if (!b.nodes || b.node_count <= 0) throw Error("trace_cpu_bvh4: the tree has no nodes");
    if (b.depth > bvh4_max_depth)
        throw Error("BVH4 depth " + std::to_string(b.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(bvh4_max_depth) + "; use a stackless kernel");
    const DirectTriLoader lt{tris};
    const DirectBvh4Loader ln{b.nodes};
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            hits[i] = any_hit ? trace_bvh4_ww<true>(ln, lt, rays[i]) : trace_bvh4_ww<false>(ln, lt, rays[i]);
        },
        256);
}

}  // namespace grove
