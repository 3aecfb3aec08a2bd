// Binned-SAH top-down builder: the quality reference (Wald 2007 binning, all three axes).
#include <tbb/task_group.h>

#include <algorithm>
#include <memory>
#include <vector>

#include "grove/error.hpp"
#include "src/core/lbvh.hpp"
#include "src/cpu/lbvh_cpu.hpp"
#include "src/cpu/parallel.hpp"
#include "src/cpu/sah_bins.hpp"
#include "src/cpu/timer.hpp"

namespace grove {
namespace {

struct TmpNode {
    Aabb box;
    int first = 0, count = 0;  // leaf range in the reference array
    std::unique_ptr<TmpNode> child[2];
    bool leaf() const { return !child[0]; }
};

// A primitive as the builder moves it: its box and index, partitioned in place so that every
// pass over a node reads memory in order.
struct PrimRef {
    Aabb box;
    uint32_t prim;
};

using cpu::grow;
using cpu::SahBin;

// Box and centroid bounds of refs[first, first + count).
void bounds_of(const std::vector<PrimRef>& refs, int first, int count, Aabb& box, Aabb& cb) {
    cpu::bounds_of(refs.data() + first, static_cast<size_t>(count), box, cb);
}

struct SahBuilder {
    std::vector<PrimRef>& refs;
    int max_leaf;
    int bins;
    // Below this depth SAH splits give way to object-median splits, so the recursion (and the
    // tree) stays shallow even on inputs where SAH peels off a few primitives per level.
    static constexpr int median_depth = 48;

    int bin_of(const Aabb& b, int axis, float lo, float scale) const {
        return std::min(bins - 1, static_cast<int>((get(box_center(b), axis) - lo) * scale));
    }

    std::unique_ptr<TmpNode> build(int first, int count, const Aabb& box, const Aabb& cb, int depth) {
        auto node = std::make_unique<TmpNode>();
        node->box = box;
        node->first = first;
        node->count = count;
        if (count == 1) return node;

        // Best split over all axes in one pass: bins of equal width over the centroid bounds.
        const float leaf_cost = sah_intersection_cost * static_cast<float>(count);
        float best_cost = INFINITY;
        int best_axis = -1, best_bin = -1;
        const float parent_area = half_area(box);
        float lo[3], scale[3];
        bool live[3];
        for (int axis = 0; axis < 3; ++axis) {
            lo[axis] = get(cb.lo, axis);
            const float extent = get(cb.hi, axis) - lo[axis];
            live[axis] = extent > 0.0f;
            scale[axis] = live[axis] ? static_cast<float>(bins) / extent : 0.0f;
        }
        // Per thread, reused: the bins are done with before the recursion (and any task steal).
        thread_local std::vector<SahBin> bin, scratch;
        bin.assign(3 * static_cast<size_t>(bins), SahBin{empty_box(), 0, 0});
        for (int i = first; i < first + count; ++i) {
            const Aabb& b = refs[i].box;
            for (int axis = 0; axis < 3; ++axis) {
                if (!live[axis]) continue;
                SahBin& k = bin[axis * bins + bin_of(b, axis, lo[axis], scale[axis])];
                grow(k.box, b);
                ++k.enter;
                ++k.exit;
            }
        }
        for (int axis = 0; axis < 3; ++axis) {
            if (!live[axis]) continue;
            cpu::sweep_bins(&bin[axis * bins], bins, parent_area > 0.0f ? parent_area : 1.0f, scratch,
                            [&](int b, float cost, const Aabb&, int, const Aabb&, int) {
                                if (cost < best_cost) {
                                    best_cost = cost;
                                    best_axis = axis;
                                    best_bin = b;
                                }
                            });
        }
        if (count <= max_leaf && leaf_cost <= best_cost) return node;

        const auto begin = refs.begin() + first, end = begin + count;
        int mid;
        if (best_axis < 0) {
            mid = first + count / 2;  // all centroids equal: split the range in half
        } else if (depth >= median_depth) {
            // Object median on the widest centroid axis.
            const Vec3 ext = cb.hi - cb.lo;
            const int axis = ext.x >= ext.y && ext.x >= ext.z ? 0 : (ext.y >= ext.z ? 1 : 2);
            mid = first + count / 2;
            std::nth_element(begin, refs.begin() + mid, end, [axis](const PrimRef& a, const PrimRef& b) {
                const float ca = get(box_center(a.box), axis), cb_ = get(box_center(b.box), axis);
                return ca < cb_ || (ca == cb_ && a.prim < b.prim);
            });
        } else {
            const float l = lo[best_axis], sc = scale[best_axis];
            const auto it = std::partition(
                begin, end, [&](const PrimRef& r) { return bin_of(r.box, best_axis, l, sc) <= best_bin; });
            mid = static_cast<int>(it - refs.begin());
            if (mid == first || mid == first + count) mid = first + count / 2;
        }
        const int lc = mid - first, rc = count - lc;
        Aabb lbox, lcb, rbox, rcb;
        bounds_of(refs, first, lc, lbox, lcb);
        bounds_of(refs, mid, rc, rbox, rcb);
        if (count > 4096 && depth < 24) {
            tbb::task_group g;
            g.run([&] { node->child[0] = build(first, lc, lbox, lcb, depth + 1); });
            node->child[1] = build(mid, rc, rbox, rcb, depth + 1);
            g.wait();
        } else {
            node->child[0] = build(first, lc, lbox, lcb, depth + 1);
            node->child[1] = build(mid, rc, rbox, rcb, depth + 1);
        }
        return node;
    }
};

struct Flattener {
    const MeshView& mesh;
    const std::vector<PrimRef>& refs;
    HostBvh& bvh;

    int32_t ref_of(const TmpNode& c) {
        if (c.leaf()) {
            const int32_t first = static_cast<int32_t>(bvh.tris.size());
            for (int i = c.first; i < c.first + c.count; ++i) {
                bvh.tris.emplace_back();
                Aabb b;  // unused: the node boxes come from the (widened) refs
                pack_triangle(mesh, refs[i].prim, bvh.tris.data(), bvh.tris.size() - 1, 0.0f, b);
            }
            return make_leaf_ref(first, c.count);
        }
        return emit(c);
    }
    int32_t emit(const TmpNode& n) {
        const int32_t me = static_cast<int32_t>(bvh.nodes.size());
        bvh.nodes.emplace_back();
        const int32_t r0 = ref_of(*n.child[0]);
        const int32_t r1 = ref_of(*n.child[1]);
        write_node(bvh.nodes.data(), me, make_node(n.child[0]->box, n.child[1]->box, r0, r1));
        return me;
    }
};

}  // namespace

HostBvh build_sah_cpu(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    cpu::Stopwatch sw;
    const int64_t n = m.triangle_count;
    std::vector<PrimRef> refs(n);
    cpu::for_each_index(n, [&](int64_t i) {
        refs[i] = {prim_box(m, static_cast<uint32_t>(i)), static_cast<uint32_t>(i)};
    });
    Aabb box, cb;
    bounds_of(refs, 0, static_cast<int>(n), box, cb);
    // The boxes the tree stores (widen_for_traversal), as the LBVH builders widen theirs.
    const float scene_scale = box_magnitude(cb);
    cpu::for_each_index(n, [&](int64_t i) { refs[i].box = widen_for_traversal(refs[i].box, scene_scale); });
    bounds_of(refs, 0, static_cast<int>(n), box, cb);
    SahBuilder b{refs, cfg.max_leaf_size, cfg.sah_bins};
    std::unique_ptr<TmpNode> root = b.build(0, static_cast<int>(n), box, cb, 0);
    const double t_build = sw.lap_ms();
    HostBvh bvh;
    bvh.tris.reserve(n);
    Flattener f{m, refs, bvh};
    if (root->leaf()) {
        f.ref_of(*root);
        bvh.nodes = {single_leaf_root(root->box, root->count)};
    } else {
        bvh.nodes.reserve(n);
        f.emit(*root);
    }
    const double t_flat = sw.lap_ms();
    if (stats) {
        stats->stages_ms = {{"binned_sah", t_build}, {"flatten", t_flat}};
        stats->total_ms = t_build + t_flat;
    }
    return bvh;
}

}  // namespace grove
