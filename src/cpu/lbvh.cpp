// CPU LBVH: the four Karras stages and Apetrei's fused pass, on the shared per-element code.
#include "src/core/lbvh.hpp"

#include <algorithm>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/cpu/lbvh_cpu.hpp"
#include "src/cpu/parallel.hpp"
#include "src/cpu/timer.hpp"

namespace grove {
namespace {

template <class Key>
HostBvh build_lbvh(const MeshView& m, const BuildConfig& cfg, BuildStats* stats) {
    const int n = static_cast<int>(m.triangle_count);
    const int max_leaf = cfg.max_leaf_size;
    const SortedPrims<Key> sp = sort_prims<Key>(m);
    const std::vector<Key>& keys = sp.keys;
    const std::vector<uint32_t>& ids = sp.ids;
    const float scene_scale = sp.scene_scale;
    const double t_morton = sp.t_morton, t_sort = sp.t_sort;
    cpu::Stopwatch sw;

    HostBvh bvh;
    bvh.tris.resize(n);
    double t_hier = 0, t_boxes = 0;
    if (n <= max_leaf) {
        bvh = single_leaf_bvh(m, ids, scene_scale);
        t_boxes = sw.lap_ms();
    } else if (cfg.variant == LbvhVariant::fused_apetrei) {
        std::vector<BoxSlot> slot(2 * (n - 1));
        std::vector<int32_t> visits(n - 1, 0);
        bvh.nodes.assign(n, BvhNode{});
        const ApetreiArrays a{slot.data(), visits.data()};
        cpu::for_each_index(n, [&](int64_t i) {
            apetrei_step<Key>(m, keys.data(), ids.data(), scene_scale, n, max_leaf, a, bvh.nodes.data(),
                              bvh.tris.data(), static_cast<int>(i));
        });
        t_boxes = sw.lap_ms();
    } else {
        std::vector<KarrasInfo> info(n - 1);
        std::vector<int32_t> leaf_up(n), out_index(n - 1), visits(n - 1, 0);
        std::vector<BoxSlot> slot(2 * (n - 1));
        const KarrasArrays k{info.data(), leaf_up.data(), out_index.data(), slot.data(), visits.data()};
        cpu::for_each_index(n - 1,
                            [&](int64_t i) { karras_step<Key>(keys.data(), n, max_leaf, k, static_cast<int>(i)); });
        // Exclusive scan of the kept flags gives the compact output index of each kept node.
        int32_t kept = 0;
        for (int i = 0; i < n - 1; ++i) {
            const int32_t f = out_index[i];
            out_index[i] = kept;
            kept += f;
        }
        t_hier = sw.lap_ms();
        bvh.nodes.resize(kept);
        cpu::for_each_index(n, [&](int64_t i) {
            karras_bottom_up_step(m, ids.data(), scene_scale, max_leaf, k, bvh.nodes.data(), bvh.tris.data(),
                                  static_cast<int>(i));
        });
        t_boxes = sw.lap_ms();
    }
    if (stats) {
        stats->stages_ms = {{"morton", t_morton}, {"sort", t_sort}, {"hierarchy", t_hier}, {"boxes", t_boxes}};
        stats->total_ms = t_morton + t_sort + t_hier + t_boxes;
    }
    return bvh;
}

}  // namespace

HostBvh build_lbvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats) {
    return cfg.morton_bits == 63 ? build_lbvh<uint64_t>(mesh, cfg, stats) : build_lbvh<uint32_t>(mesh, cfg, stats);
}

HostBvh build_bvh_cpu(const MeshView& mesh, const BuildConfig& cfg, BuildStats* stats) {
    validate_config(cfg);
    validate_mesh(mesh, "mesh");
    HostBvh bvh = cfg.builder == Builder::sah          ? build_sah_cpu(mesh, cfg, stats)
                  : cfg.builder == Builder::sbvh       ? build_sbvh_cpu(mesh, cfg, stats)
                  : is_clustering_builder(cfg.builder) ? build_ploc_cpu(mesh, cfg, stats)
                                                       : build_lbvh_cpu(mesh, cfg, stats);
    const BvhStats s = compute_bvh_stats(bvh.view());
    bvh.depth = s.depth;
    if (stats) stats->bvh = s;
    return bvh;
}

}  // namespace grove
