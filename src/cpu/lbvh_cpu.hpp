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

namespace grove {

// Stages 1-2 of the Morton-order builders on the host.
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

// Returns the scene scale for widen_for_traversal: the centroid bounds' magnitude.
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

HostBvh build_lbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sah_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_sbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_ploc_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
HostBvh build_hploc_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats);
// Stages 1-2 of the Morton-order builders: the triangle ids sorted by Morton code (stable), as
// the GPU's radix sort gives them. Returns the scene scale (widen_for_traversal's).
float morton_sorted_ids(const MeshView& mesh, int morton_bits, std::vector<uint32_t>& ids, double* t_morton,
                        double* t_sort);
}  // namespace grove
