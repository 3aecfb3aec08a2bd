// The CPU's 4-wide tree: a collapse of the binary tree and a stack traversal over it (four box
// tests per SSE register, or ray_box one by one on hosts without SSE2). The
// box test is ray_box's, lane for lane, and leaves go through the shared intersect_leaf with its
// tie rule, so the closest hits are the binary traversal's; only the visiting order differs,
// which can move a hit at an ulp-level tie on a box boundary (the tests' tolerance).
#include <algorithm>
#include <bit>
#include <cmath>
#include <string>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/traverse.hpp"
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
        w.child[k] = k < count ? it.ref : items[0].ref;
    }
    for (int k = 0; k < count; ++k)
        if (!is_leaf_ref(items[k].ref)) w.child[k] = collapse(b, items[k].ref, out, depth + 1);
    out.nodes[me] = w;
    return me;
}

// ray_box on the node's boxes (four per register with SSE), the lanes past count masked off.
inline int test4(const Bvh4Node& n, const RayBoxPre& p, float tmin, float tmax, float tn[4]) {
#if GROVE_HOST_SSE
    const __m128 ox = _mm_set1_ps(p.org.x), oy = _mm_set1_ps(p.org.y), oz = _mm_set1_ps(p.org.z);
    const __m128 ix = _mm_set1_ps(p.inv_dir.x), iy = _mm_set1_ps(p.inv_dir.y), iz = _mm_set1_ps(p.inv_dir.z);
    const __m128 x0 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.lo_x), ox), ix);
    const __m128 x1 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.hi_x), ox), ix);
    const __m128 y0 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.lo_y), oy), iy);
    const __m128 y1 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.hi_y), oy), iy);
    const __m128 z0 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.lo_z), oz), iz);
    const __m128 z1 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(n.hi_z), oz), iz);
    __m128 tnv;
    const int mask = ray_box_lanes(x0, x1, y0, y1, z0, z1, tmin, tmax, tnv);
    _mm_storeu_ps(tn, tnv);
    return mask & ((1 << n.count) - 1);
#else
    int mask = 0;
    for (int k = 0; k < n.count; ++k)
        if (ray_box(p, n.lo_x[k], n.hi_x[k], n.lo_y[k], n.hi_y[k], n.lo_z[k], n.hi_z[k], tmin, tmax, tn[k]))
            mask |= 1 << k;
    return mask;
#endif
}

template <bool AnyHit>
Hit trace4(const HostBvh4& b, const DirectTriLoader& lt, const Ray& ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    int32_t stack[3 * traversal_stack_size + 4];
    int sp = 0;
    int32_t cur = 0;
    for (;;) {
        const Bvh4Node& n = b.nodes[cur];
        float tn[4];
        int mask = test4(n, bpre, ray.tmin, hit.t, tn);
        // Leaves at once; inner children nearest first (the nearest becomes next, the others
        // go on the stack farthest first).
        int32_t inner[4];
        float inner_t[4];
        int ni = 0;
        while (mask) {
            const int k = std::countr_zero(static_cast<unsigned>(mask));
            mask &= mask - 1;
            const int32_t ref = n.child[k];
            if (is_leaf_ref(ref)) {
                if (intersect_leaf<AnyHit>(ref, lt, ray, tpre, hit) && AnyHit) return hit;
            } else {
                int j = ni++;
                for (; j > 0 && inner_t[j - 1] < tn[k]; --j) {  // descending by entry distance
                    inner[j] = inner[j - 1];
                    inner_t[j] = inner_t[j - 1];
                }
                inner[j] = ref;
                inner_t[j] = tn[k];
            }
        }
        if (ni > 0) {
            for (int j = 0; j + 1 < ni; ++j) stack[sp++] = inner[j];
            cur = inner[ni - 1];
            continue;
        }
        if (sp == 0) break;
        cur = stack[--sp];
    }
    return hit;
}

}  // namespace

HostBvh4 collapse_bvh4(const BvhView& b) {
    if (b.node_count <= 0) throw Error("collapse_bvh4: the tree has no nodes");
    HostBvh4 out;
    out.nodes.reserve(static_cast<size_t>(b.node_count) / 2 + 1);
    collapse(b, 0, out, 1);
    return out;
}

void trace_cpu_bvh4(const HostBvh4& b, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    if (b.nodes.empty()) throw Error("trace_cpu_bvh4: the tree has no nodes");
    if (b.depth > traversal_stack_size + 1)
        throw Error("BVH4 depth " + std::to_string(b.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    const DirectTriLoader lt{tris};
    cpu::for_each_index(
        n, [&](int64_t i) { hits[i] = any_hit ? trace4<true>(b, lt, rays[i]) : trace4<false>(b, lt, rays[i]); }, 256);
}

}  // namespace grove
