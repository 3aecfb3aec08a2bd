// CPU PLOC (Meister & Bittner 2018): the rounds and the layout of src/core/ploc.hpp, on the same
// per-element code as the GPU, so both build the same tree.
#include "src/core/ploc.hpp"

#include <numeric>
#include <utility>
#include <vector>

#include "grove/error.hpp"
#include "src/cpu/lbvh_cpu.hpp"
#include "src/cpu/parallel.hpp"
#include "src/cpu/timer.hpp"

namespace grove {

namespace {

// Exclusive scan of flags[0, n) into pos; returns the total.
int32_t exclusive_scan(const std::vector<int32_t>& flags, std::vector<int32_t>& pos, int n) {
    int32_t sum = 0;
    for (int i = 0; i < n; ++i) {
        pos[i] = sum;
        sum += flags[i];
    }
    return sum;
}

// The cluster tree (n - 1 nodes, root 0) in the traversal layout, nodes in preorder.
void layout_cluster_tree(const MeshView& m, const std::vector<uint32_t>& ids, float scale, int max_leaf,
                         const std::vector<BoxSlot>& tree, HostBvh& bvh) {
    const int n = static_cast<int>(ids.size());
    const int inner = n - 1;
    std::vector<int32_t> up(inner), leaf_up(n), count(inner), as_leaf(inner), out_leaves(inner), visits(inner),
        kept(inner);
    std::vector<float> cost(inner);
    const PlocLayout L{tree.data(),    up.data(),         leaf_up.data(), count.data(), cost.data(),
                       as_leaf.data(), out_leaves.data(), visits.data(),  kept.data()};
    cpu::for_each_index(inner, [&](int64_t k) { ploc_link_step(L, static_cast<int>(k)); });
    cpu::for_each_index(n, [&](int64_t i) { ploc_cost_climb(L, max_leaf, static_cast<int>(i)); });
    cpu::for_each_index(inner, [&](int64_t k) { ploc_keep_step(L, max_leaf, static_cast<int>(k)); });
    bvh.nodes.resize(out_leaves[0] - 1);
    cpu::for_each_index(inner, [&](int64_t k) { ploc_write_step(L, bvh.nodes.data(), static_cast<int>(k)); });
    cpu::for_each_index(
        n, [&](int64_t i) { ploc_pack_step(m, ids.data(), scale, L, bvh.tris.data(), static_cast<int>(i)); });
}

}  // namespace

HostBvh build_ploc_cpu(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    double t_morton = 0, t_sort = 0;
    std::vector<uint32_t> ids;
    const float scale = morton_sorted_ids(m, cfg.morton_bits, ids, &t_morton, &t_sort);
    cpu::Stopwatch sw;
    const int n = static_cast<int>(m.triangle_count);
    const int max_leaf = cfg.max_leaf_size;
    HostBvh bvh;
    bvh.tris.resize(n);
    double t_cluster = 0, t_layout = 0;
    if (n <= max_leaf) {
        Aabb box = empty_box();
        for (int i = 0; i < n; ++i) {
            Aabb b;
            pack_triangle(m, ids[i], bvh.tris.data(), i, scale, b);
            box = merge(box, b);
        }
        bvh.nodes = {single_leaf_root(box, n)};
        t_layout = sw.lap_ms();
    } else {
        std::vector<BoxSlot> cl(n), next(n), tree(2 * static_cast<size_t>(n - 1));
        std::vector<int32_t> nn(n), merge_flag(n), merge_pos(n), keep_flag(n), keep_pos(n);
        cpu::for_each_index(n,
                            [&](int64_t i) { ploc_init_step(m, ids.data(), scale, cl.data(), static_cast<int>(i)); });
        int c = n;
        int32_t nodes_left = n - 1;
        bool forced = false;
        while (c > 1) {
            cpu::for_each_index(
                c,
                [&](int64_t i) { ploc_nn_step(cl.data(), c, cfg.ploc_radius, forced, nn.data(), static_cast<int>(i)); },
                256);
            cpu::for_each_index(c, [&](int64_t i) {
                ploc_flag_step(nn.data(), merge_flag.data(), keep_flag.data(), static_cast<int>(i));
            });
            const int32_t merges = exclusive_scan(merge_flag, merge_pos, c);
            const int32_t kept = exclusive_scan(keep_flag, keep_pos, c);
            const int32_t base = nodes_left - merges;
            cpu::for_each_index(c, [&](int64_t i) {
                ploc_merge_step(cl.data(), nn.data(), merge_flag.data(), merge_pos.data(), keep_flag.data(),
                                keep_pos.data(), base, tree.data(), next.data(), static_cast<int>(i));
            });
            std::swap(cl, next);
            forced = ploc_forced_round(merges, c);
            nodes_left = base;
            c = kept;
        }
        if (nodes_left != 0)
            throw Error("build_ploc: internal error, the rounds left " + std::to_string(nodes_left) + " nodes");
        t_cluster = sw.lap_ms();

        layout_cluster_tree(m, ids, scale, max_leaf, tree, bvh);
        t_layout = sw.lap_ms();
    }
    if (stats) {
        stats->stages_ms = {{"morton", t_morton}, {"sort", t_sort}, {"clustering", t_cluster}, {"layout", t_layout}};
        stats->total_ms = t_morton + t_sort + t_cluster + t_layout;
    }
    return bvh;
}

namespace {

template <class Key>
HostBvh build_hploc(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    cpu::Stopwatch sw;
    const int n = static_cast<int>(m.triangle_count);
    const int max_leaf = cfg.max_leaf_size;
    std::vector<Key> keys;
    std::vector<uint32_t> ids;
    const float scale = morton_codes<Key>(m, keys, ids);
    const double t_morton = sw.lap_ms();
    sort_pairs<Key>(keys, ids);
    const double t_sort = sw.lap_ms();
    HostBvh bvh;
    bvh.tris.resize(n);
    double t_cluster = 0, t_layout = 0;
    if (n <= max_leaf) {
        Aabb box = empty_box();
        for (int i = 0; i < n; ++i) {
            Aabb b;
            pack_triangle(m, ids[i], bvh.tris.data(), i, scale, b);
            box = merge(box, b);
        }
        bvh.nodes = {single_leaf_root(box, n)};
        t_layout = sw.lap_ms();
    } else {
        std::vector<BoxSlot> C(n), tree(2 * static_cast<size_t>(n - 1));
        std::vector<HplocSlot> slot(2 * static_cast<size_t>(n - 1));
        std::vector<int32_t> visits(n - 1, 0);
        int32_t counter = n - 1;
        const int radius = hploc_radius(cfg.ploc_radius);
        cpu::for_each_index(n, [&](int64_t i) { ploc_init_step(m, ids.data(), scale, C.data(), static_cast<int>(i)); });
        cpu::for_each_index(n, [&](int64_t i) {
            hploc_climb_local<Key>(keys.data(), n, radius, C.data(), slot.data(), visits.data(), tree.data(), &counter,
                                   static_cast<int>(i));
        });
        if (counter != 0 || C[0].ref != 0)
            throw Error("build_hploc: internal error, " + std::to_string(counter) + " nodes left");
        t_cluster = sw.lap_ms();
        layout_cluster_tree(m, ids, scale, max_leaf, tree, bvh);
        t_layout = sw.lap_ms();
    }
    if (stats) {
        stats->stages_ms = {{"morton", t_morton}, {"sort", t_sort}, {"clustering", t_cluster}, {"layout", t_layout}};
        stats->total_ms = t_morton + t_sort + t_cluster + t_layout;
    }
    return bvh;
}

}  // namespace

HostBvh build_hploc_cpu(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    return cfg.morton_bits == 63 ? build_hploc<uint64_t>(m, cfg, stats) : build_hploc<uint32_t>(m, cfg, stats);
}

}  // namespace grove
