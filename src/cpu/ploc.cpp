// CPU PLOC (Meister & Bittner 2018) and H-PLOC (Benthin et al. 2024): the per-element steps of
// src/core/ploc.hpp, the same as the GPU's, so both backends build the same trees.
#include "src/core/ploc.hpp"

#include <string>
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

// PLOC's global rounds: clusters cl (first the triangles) into the cluster tree.
void ploc_rounds(std::vector<BoxSlot>& cl, int radius, std::vector<BoxSlot>& tree) {
    const int n = static_cast<int>(cl.size());
    std::vector<BoxSlot> next(n);
    std::vector<int32_t> nn(n), merge_flag(n), merge_pos(n), keep_flag(n), keep_pos(n);
    int c = n;
    int32_t nodes_left = n - 1;
    bool forced = false;
    while (c > 1) {
        cpu::for_each_index(
            c, [&](int64_t i) { ploc_nn_step(cl.data(), c, radius, forced, nn.data(), static_cast<int>(i)); }, 256);
        cpu::for_each_index(
            c, [&](int64_t i) { ploc_flag_step(nn.data(), merge_flag.data(), keep_flag.data(), static_cast<int>(i)); });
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
}

// H-PLOC's climb: one task per sorted triangle over the radix tree of the keys.
template <class Key>
void hploc_climb(const std::vector<Key>& keys, std::vector<BoxSlot>& C, int radius, std::vector<BoxSlot>& tree) {
    const int n = static_cast<int>(C.size());
    std::vector<HplocSlot> slot(2 * static_cast<size_t>(n - 1));
    std::vector<int32_t> visits(n - 1, 0);
    int32_t counter = n - 1;
    cpu::for_each_index(n, [&](int64_t i) {
        hploc_climb_local<Key>(keys.data(), n, radius, C.data(), slot.data(), visits.data(), tree.data(), &counter,
                               static_cast<int>(i));
    });
    if (counter != 0 || C[0].ref != 0)
        throw Error("build_hploc: internal error, " + std::to_string(counter) + " nodes left");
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

// Morton codes, sort, clustering (PLOC's rounds or H-PLOC's climb), layout.
template <class Key>
HostBvh build_clustered(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    const int n = static_cast<int>(m.triangle_count);
    const SortedPrims<Key> sp = sort_prims<Key>(m);
    const std::vector<uint32_t>& ids = sp.ids;
    const float scale = sp.scene_scale;
    cpu::Stopwatch sw;
    HostBvh bvh;
    double t_cluster = 0;
    if (n <= cfg.max_leaf_size) {
        bvh = single_leaf_bvh(m, ids, scale);
    } else {
        std::vector<BoxSlot> cl(n), tree(2 * static_cast<size_t>(n - 1));
        cpu::for_each_index(n,
                            [&](int64_t i) { ploc_init_step(m, ids.data(), scale, cl.data(), static_cast<int>(i)); });
        if (cfg.builder == Builder::hploc)
            hploc_climb<Key>(sp.keys, cl, hploc_radius(cfg.ploc_radius), tree);
        else
            ploc_rounds(cl, cfg.ploc_radius, tree);
        t_cluster = sw.lap_ms();
        bvh.tris.resize(n);
        layout_cluster_tree(m, ids, scale, cfg.max_leaf_size, tree, bvh);
    }
    const double t_layout = sw.lap_ms();
    if (stats) {
        stats->stages_ms = {
            {"morton", sp.t_morton}, {"sort", sp.t_sort}, {"clustering", t_cluster}, {"layout", t_layout}};
        stats->total_ms = sp.t_morton + sp.t_sort + t_cluster + t_layout;
    }
    return bvh;
}

}  // namespace

HostBvh build_ploc_cpu(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    return cfg.morton_bits == 63 ? build_clustered<uint64_t>(m, cfg, stats) : build_clustered<uint32_t>(m, cfg, stats);
}

}  // namespace grove
