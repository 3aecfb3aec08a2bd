// Binned-SAH top-down builder: the quality reference (Wald 2007 binning, all three axes).
#include <algorithm>
#include <memory>
#include <vector>

#include <tbb/task_group.h>

#include "grove/error.hpp"
#include "src/core/lbvh.hpp"
#include "src/cpu/lbvh_cpu.hpp"
#include "src/cpu/parallel.hpp"
#include "src/cpu/timer.hpp"

namespace grove {
namespace {

struct TmpNode {
    Aabb box;
    int first = 0, count = 0;  // leaf range in the index array
    std::unique_ptr<TmpNode> child[2];
    bool leaf() const { return !child[0]; }
};

struct SahBuilder {
    const std::vector<Aabb>& boxes;
    const std::vector<Vec3>& centers;
    std::vector<uint32_t>& idx;
    int max_leaf;
    int bins;

    std::unique_ptr<TmpNode> build(int first, int count, int depth) {
        auto node = std::make_unique<TmpNode>();
        Aabb box = empty_box(), cb = empty_box();
        for (int i = first; i < first + count; ++i) {
            box = merge(box, boxes[idx[i]]);
            cb = merge(cb, centers[idx[i]]);
        }
        node->box = box;
        node->first = first;
        node->count = count;
        if (count == 1) return node;

        // Best split over all axes: bins of equal width over the centroid bounds.
        const float leaf_cost = sah_intersection_cost * static_cast<float>(count);
        float best_cost = INFINITY;
        int best_axis = -1, best_bin = -1;
        const float parent_area = half_area(box);
        std::vector<Aabb> bin_box(bins);
        std::vector<int> bin_count(bins);
        std::vector<float> right_area(bins);
        std::vector<int> right_count(bins);
        for (int axis = 0; axis < 3; ++axis) {
            const float lo = get(cb.lo, axis), extent = get(cb.hi, axis) - lo;
            if (!(extent > 0.0f)) continue;
            const float scale = static_cast<float>(bins) / extent;
            std::fill(bin_box.begin(), bin_box.end(), empty_box());
            std::fill(bin_count.begin(), bin_count.end(), 0);
            for (int i = first; i < first + count; ++i) {
                const int b = std::min(bins - 1, static_cast<int>((get(centers[idx[i]], axis) - lo) * scale));
                bin_box[b] = merge(bin_box[b], boxes[idx[i]]);
                ++bin_count[b];
            }
            Aabb acc = empty_box();
            int cnt = 0;
            for (int b = bins - 1; b > 0; --b) {
                acc = merge(acc, bin_box[b]);
                cnt += bin_count[b];
                right_area[b] = half_area(acc);
                right_count[b] = cnt;
            }
            acc = empty_box();
            cnt = 0;
            for (int b = 0; b < bins - 1; ++b) {
                acc = merge(acc, bin_box[b]);
                cnt += bin_count[b];
                if (cnt == 0 || right_count[b + 1] == 0) continue;
                const float cost = sah_traversal_cost +
                                   sah_intersection_cost *
                                       (half_area(acc) * cnt + right_area[b + 1] * right_count[b + 1]) /
                                       (parent_area > 0.0f ? parent_area : 1.0f);
                if (cost < best_cost) {
                    best_cost = cost;
                    best_axis = axis;
                    best_bin = b;
                }
            }
        }
        if (count <= max_leaf && leaf_cost <= best_cost) return node;

        int mid;
        if (best_axis < 0) {
            mid = first + count / 2;  // all centroids equal: split the range in half
        } else {
            const float lo = get(cb.lo, best_axis);
            const float scale = static_cast<float>(bins) / (get(cb.hi, best_axis) - lo);
            const auto it = std::partition(idx.begin() + first, idx.begin() + first + count, [&](uint32_t p) {
                const int b = std::min(bins - 1, static_cast<int>((get(centers[p], best_axis) - lo) * scale));
                return b <= best_bin;
            });
            mid = static_cast<int>(it - idx.begin());
            if (mid == first || mid == first + count) mid = first + count / 2;
        }
        const int lc = mid - first, rc = count - lc;
        if (count > 4096 && depth < 24) {
            tbb::task_group g;
            g.run([&] { node->child[0] = build(first, lc, depth + 1); });
            node->child[1] = build(mid, rc, depth + 1);
            g.wait();
        } else {
            node->child[0] = build(first, lc, depth + 1);
            node->child[1] = build(mid, rc, depth + 1);
        }
        return node;
    }
};

struct Flattener {
    const MeshView& mesh;
    const std::vector<uint32_t>& idx;
    HostBvh& bvh;

    int32_t ref_of(const TmpNode& c) {
        if (c.leaf()) {
            const int32_t first = static_cast<int32_t>(bvh.tris.size());
            for (int i = c.first; i < c.first + c.count; ++i) {
                bvh.tris.emplace_back();
                Aabb b;
                pack_triangle(mesh, idx[i], bvh.tris.data(), bvh.tris.size() - 1, b);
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
    std::vector<Aabb> boxes(n);
    std::vector<Vec3> centers(n);
    std::vector<uint32_t> idx(n);
    cpu::for_each_index(n, [&](int64_t i) {
        boxes[i] = prim_box(m, static_cast<uint32_t>(i));
        centers[i] = box_center(boxes[i]);
        idx[i] = static_cast<uint32_t>(i);
    });
    SahBuilder b{boxes, centers, idx, cfg.max_leaf_size, cfg.sah_bins};
    std::unique_ptr<TmpNode> root = b.build(0, static_cast<int>(n), 0);
    const double t_build = sw.lap_ms();
    HostBvh bvh;
    bvh.tris.reserve(n);
    Flattener f{m, idx, bvh};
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
