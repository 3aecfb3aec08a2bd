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

        const int inner = n - 1;
        std::vector<int32_t> up(inner), leaf_up(n), count(inner), as_leaf(inner), visits(inner), kept(inner),
            out_index(inner);
        std::vector<float> cost(inner);
        const PlocLayout L{tree.data(),    up.data(),     leaf_up.data(), count.data(),    cost.data(),
                           as_leaf.data(), visits.data(), kept.data(),    out_index.data()};
        cpu::for_each_index(inner, [&](int64_t k) { ploc_link_step(L, static_cast<int>(k)); });
        cpu::for_each_index(n, [&](int64_t i) { ploc_cost_climb(L, max_leaf, static_cast<int>(i)); });
        cpu::for_each_index(inner, [&](int64_t k) { ploc_keep_step(L, max_leaf, static_cast<int>(k)); });
        const int32_t node_count = exclusive_scan(kept, out_index, inner);
        bvh.nodes.resize(node_count);
        cpu::for_each_index(inner, [&](int64_t k) { ploc_write_step(L, bvh.nodes.data(), static_cast<int>(k)); });
        cpu::for_each_index(
            n, [&](int64_t i) { ploc_pack_step(m, ids.data(), scale, L, bvh.tris.data(), static_cast<int>(i)); });
        t_layout = sw.lap_ms();
    }
    if (stats) {
        stats->stages_ms = {{"morton", t_morton}, {"sort", t_sort}, {"clustering", t_cluster}, {"layout", t_layout}};
        stats->total_ms = t_morton + t_sort + t_cluster + t_layout;
    }
    return bvh;
}

}  // namespace grove
