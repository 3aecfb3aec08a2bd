// The multiple threaded BVH (MtbvhNode): the binary tree's nodes in depth-first order once per
// direction octant, and the CPU's stackless_hachisuka over it, the body the GPU's kernels of
// that name run (src/core/mtbvh.hpp). The threading is the device's per-node steps
// (src/core/mtbvh_build.hpp, attach_mtbvh) on the CPU's threads.
#include "src/core/mtbvh.hpp"

#include <algorithm>
#include <atomic>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/mtbvh_build.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {
HostMtbvh thread_mtbvh(const BvhView& b) {
    if (!b.nodes || b.node_count <= 0) throw Error("thread_mtbvh: the tree has no nodes");
    check_view_depth(b);
    const int32_t n = b.node_count;
    std::vector<int32_t> sizes(static_cast<size_t>(n), 0);
    std::atomic<bool> bad{false};
    cpu::for_each_index(n, [&](int64_t i) {
        if (!mtbvh_count_step(b.nodes, n, b.depth, static_cast<int32_t>(i), sizes.data())) bad = true;
    });
    if (bad)
        throw Error(
            "thread_mtbvh: a child is out of range, does not link back to its parent or is named twice, the "
            "root has a parent, or the tree is deeper than its depth field says");
    const int64_t count = int64_t{sizes[0]} + 1;  // and the end entry
    if (sizes[0] <= 0 || 8 * count >= int64_t{done_ref})
        throw Error("thread_mtbvh: the tree's " + std::to_string(sizes[0]) +
                    " entries do not fit eight int32-indexed trees");
    HostMtbvh out;
    out.entry_count = static_cast<int32_t>(count);
    out.nodes.resize(8 * static_cast<size_t>(count));
    cpu::for_each_index(8 * int64_t{n}, [&](int64_t k) {
        mtbvh_entry_step(b.nodes, n, b.depth, sizes.data(), out.entry_count, static_cast<int>(k / n),
                         static_cast<int32_t>(k % n), out.nodes.data());
    });
    return out;
}

void trace_cpu_mtbvh(const MtbvhView& mt, const PackedTri* tris, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    if (!mt.nodes || mt.entry_count <= 0) throw Error("trace_cpu_mtbvh: the threaded trees have no entries");
    const DirectTriLoader lt{tris};
    const DirectMtbvhLoader ln{mt.nodes};
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            hits[i] = any_hit ? trace_stackless_hachisuka<true>(ln, mt.entry_count, lt, rays[i])
                              : trace_stackless_hachisuka<false>(ln, mt.entry_count, lt, rays[i]);
        },
        256);
}

}  // namespace grove
