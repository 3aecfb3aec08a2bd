#pragma once
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <cstdint>
#include <utility>
#include <vector>

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"
#include "src/core/lbvh.hpp"
#include "src/cpu/parallel.hpp"
#include "src/cpu/timer.hpp"

namespace grove {

inline Aabb centroid_bounds_cpu(const MeshView& m) {
    return tbb::parallel_reduce(
        tbb::blocked_range<int64_t>(0, m.triangle_count, 4096), empty_box(),
        [&](const tbb::blocked_range<int64_t>& r, Aabb acc) {
            for (int64_t i = r.begin(); i != r.end(); ++i)
                acc = merge(acc, box_center(prim_box(m, static_cast<uint32_t>(i))));
            return acc;
        },
        [](Aabb a, Aabb b) { return merge(a, b); });
}

// Stage 1 of the Morton-order builders. Returns the scene scale for widen_for_traversal: the
// centroid bounds' magnitude.
template <class Key>
float morton_codes(const MeshView& m, std::vector<Key>& keys, std::vector<uint32_t>& ids) {
    const int64_t n = m.triangle_count;
    const Aabb cb = centroid_bounds_cpu(m);
    const MortonFrame frame = make_morton_frame(cb, MortonTraits<Key>::bits_per_axis);
    keys.resize(n);
    ids.resize(n);
    cpu::for_each_index(n, [&](int64_t i) { morton_step<Key>(m, frame, keys.data(), ids.data(), i); });
    return box_magnitude(cb);
}

// (key, id) order is what a stable radix sort of keys with ids as values gives.
template <class Key>
void sort_pairs(std::vector<Key>& keys, std::vector<uint32_t>& ids) {
    const int64_t n = static_cast<int64_t>(keys.size());
    std::vector<std::pair<Key, uint32_t>> pairs(n);
    cpu::for_each_index(n, [&](int64_t i) { pairs[i] = {keys[i], ids[i]}; });
    tbb::parallel_sort(pairs.begin(), pairs.end());
    cpu::for_each_index(n, [&](int64_t i) {
        keys[i] = pairs[i].first;
        ids[i] = pairs[i].second;
    });
}

// Stages 1 and 2, timed: the Morton-sorted keys and triangle ids and the scene scale.
template <class Key>
struct SortedPrims {
    std::vector<Key> keys;
    std::vector<uint32_t> ids;
    float scene_scale = 0;
    double t_morton = 0, t_sort = 0;
};
template <class Key>
SortedPrims<Key> sort_prims(const MeshView& m) {
    cpu::Stopwatch sw;
    SortedPrims<Key> p;
    p.scene_scale = morton_codes<Key>(m, p.keys, p.ids);
    p.t_morton = sw.lap_ms();
    sort_pairs<Key>(p.keys, p.ids);
    p.t_sort = sw.lap_ms();
    return p;
}

// The whole mesh as one leaf (n <= max_leaf), triangles in the sorted order.
inline HostBvh single_leaf_bvh(const MeshView& m, const std::vector<uint32_t>& ids, float scale) {
    const int n = static_cast<int>(ids.size());
    HostBvh bvh;
    bvh.tris.resize(n);
    Aabb box = empty_box();
    for (int i = 0; i < n; ++i) {
        Aabb b;
        pack_triangle(m, ids[i], bvh.tris.data(), i, scale, b);
        box = merge(box, b);
    }
    bvh.nodes = {single_leaf_root(box, n)};
    return bvh;
}

HostBvh build_lbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sah_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
// PLOC and H-PLOC (cfg.builder says which).
HostBvh build_ploc_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);

}  // namespace grove
