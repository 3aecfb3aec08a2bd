// GPU PLOC (Meister & Bittner 2018): the rounds and the layout of src/core/ploc.hpp as
// grid-stride kernels, with CUB's scans; and H-PLOC (Benthin et al. 2024): one kernel that
// climbs the radix tree, each node's merge done by a whole warp. The same trees as the CPU's,
// node for node.
#include <cub/device/device_scan.cuh>
#include <string>

#include "grove/error.hpp"
#include "src/core/ploc.hpp"
#include "src/cuda/common.cuh"
#include "src/cuda/ploc.cuh"

namespace grove::cuda {
namespace {

constexpr size_t align_up(size_t b) { return (b + 255) & ~size_t(255); }

void exclusive_sum(const PlocScratch& s, const int32_t* in, int32_t* out, int n, cudaStream_t st) {
    size_t bytes = s.cub_bytes;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(s.cub_temp, bytes, in, out, n, st));
}

// totals[0, 2) = both scans' totals (each its last position plus its last flag).
__global__ void scan_totals_kernel(const int32_t* merge_flag, const int32_t* merge_pos, const int32_t* keep_flag,
                                   const int32_t* keep_pos, int n, int32_t* totals) {
    totals[0] = merge_pos[n - 1] + merge_flag[n - 1];
    totals[1] = keep_pos[n - 1] + keep_flag[n - 1];
}

// ---- H-PLOC ----
constexpr unsigned full_mask = 0xFFFFFFFFu;

__device__ __forceinline__ BoxSlot shfl_cluster(const BoxSlot& c, int src) {
    BoxSlot o;
    o.box.lo.x = __shfl_sync(full_mask, c.box.lo.x, src);
    o.box.lo.y = __shfl_sync(full_mask, c.box.lo.y, src);
    o.box.lo.z = __shfl_sync(full_mask, c.box.lo.z, src);
    o.box.hi.x = __shfl_sync(full_mask, c.box.hi.x, src);
    o.box.hi.y = __shfl_sync(full_mask, c.box.hi.y, src);
    o.box.hi.z = __shfl_sync(full_mask, c.box.hi.z, src);
    o.ref = __shfl_sync(full_mask, c.ref, src);
    o.aux = 0;
    return o;
}
__device__ __forceinline__ Aabb shfl_down_box(const Aabb& b, int d) {
    Aabb o;
    o.lo.x = __shfl_down_sync(full_mask, b.lo.x, d);
    o.lo.y = __shfl_down_sync(full_mask, b.lo.y, d);
    o.lo.z = __shfl_down_sync(full_mask, b.lo.z, d);
    o.hi.x = __shfl_down_sync(full_mask, b.hi.x, d);
    o.hi.y = __shfl_down_sync(full_mask, b.hi.y, d);
    o.hi.z = __shfl_down_sync(full_mask, b.hi.z, d);
    return o;
}

// hploc_merge_local on a warp, one cluster per lane: the children's clusters C[L, L + cl) and
// C[split + 1, split + 1 + cr) merged until at most `target` remain, written back from C[L].
// Every lane calls it with the same arguments (all shuffles take the full mask). Each pair's
// cost is computed once, by its lower lane, and shuffled up to the other.
__device__ int hploc_merge_warp(BoxSlot* C, int L, int split, int cl, int cr, int target, int radius, BoxSlot* tree,
                                int32_t* counter) {
    const int lane = static_cast<int>(threadIdx.x & 31u);
    int m = cl + cr;
    BoxSlot c{};
    if (lane < cl)
        c = C[L + lane];
    else if (lane < m)
        c = C[split + 1 + lane - cl];
    while (m > target) {
        int best = -1;
        float best_c = 0.0f;
        uint32_t best_h = 0;
        const int reach = radius < m - 1 ? radius : m - 1;
        for (int d = 1; d <= reach; ++d) {
            const Aabb o = shfl_down_box(c.box, d);
            const int j = lane + d;
            const bool up_ok = j < m;
            const float cost = up_ok ? ploc_cost(c.box, o) : 0.0f;
            if (up_ok) {
                const uint32_t h = ploc_pair_hash(static_cast<uint32_t>(lane), static_cast<uint32_t>(j));
                if (ploc_better(cost, h, j, best_c, best_h, best)) best = j, best_c = cost, best_h = h;
            }
            const float cost_down = __shfl_up_sync(full_mask, cost, d);  // pair (lane - d, lane)
            const int k = lane - d;
            if (k >= 0 && lane < m) {
                const uint32_t h = ploc_pair_hash(static_cast<uint32_t>(k), static_cast<uint32_t>(lane));
                if (ploc_better(cost_down, h, k, best_c, best_h, best)) best = k, best_c = cost_down, best_h = h;
            }
        }
        const bool live = lane < m;
        const int nn_of_nn = __shfl_sync(full_mask, best, live ? best : lane);
        const bool mutual = live && nn_of_nn == lane;
        const BoxSlot partner = shfl_cluster(c, mutual ? best : lane);
        if (mutual && lane < best) {
            const int32_t node = hploc_take_node(counter);
            tree[2 * node] = c;
            tree[2 * node + 1] = partner;
            c = BoxSlot{merge(c.box, partner.box), node, 0};
        }
        const unsigned kept = __ballot_sync(full_mask, live && (!mutual || lane < best));
        const int next_m = __popc(kept);
        // Lane k takes the cluster of the k-th surviving lane (order kept).
        unsigned x = kept;
        for (int t = 0; t < lane && t < next_m; ++t) x &= x - 1;
        c = shfl_cluster(c, lane < next_m ? __ffs(x) - 1 : lane);
        m = next_m;
    }
    if (lane < m) C[L + lane] = c;
    // The lane that carries this node on publishes the other lanes' clusters with its release.
    __threadfence();
    __syncwarp();
    return m;
}

// One thread per sorted triangle, whole warps in a grid-stride loop (every lane of a warp runs
// every iteration, so the shuffles see all 32). Nobody waits on another thread: the first child
// to reach a node leaves its bound and count and stops.
template <class Key>
__global__ void __launch_bounds__(256) hploc_kernel(const Key* keys, int n, int radius, BoxSlot* C, HplocSlot* slot,
                                                    int32_t* visits, BoxSlot* tree, int32_t* counter) {
    const int lane = static_cast<int>(threadIdx.x & 31u);
    const int64_t stride = static_cast<int64_t>(gridDim.x) * blockDim.x;
    for (int64_t base = static_cast<int64_t>(blockIdx.x) * blockDim.x + (threadIdx.x & ~31u); base < n;
         base += stride) {
        const int i = static_cast<int>(base) + lane;
        bool active = i < n;
        int L = i, R = i, count = 1;
        while (__ballot_sync(full_mask, active)) {
            int split = 0, cl = 0, cr = 0;
            bool here = false, root = false;
            if (active) {
                const ApetreiParent p = apetrei_parent(keys, n, L, R);
                const int side = p.is_right_child ? 1 : 0;
                slot[2 * p.split + side] = HplocSlot{side == 0 ? L : R, count};
                if (atomic_visit(&visits[p.split]) == 0) {
                    active = false;
                } else {
                    const HplocSlot other = slot[2 * p.split + 1 - side];
                    cl = side == 0 ? count : other.count;
                    cr = side == 0 ? other.count : count;
                    if (side == 0)
                        R = other.bound;
                    else
                        L = other.bound;
                    count = cl + cr;
                    split = p.split;
                    root = L == 0 && R == n - 1;
                    here = R - L + 1 > hploc_threshold || root;
                }
            }
            __syncwarp();  // the children's clusters, acquired above, for every lane's loads below
            unsigned todo = __ballot_sync(full_mask, here);
            while (todo) {
                const int src = __ffs(todo) - 1;
                todo &= todo - 1;
                const int l = __shfl_sync(full_mask, L, src), sp = __shfl_sync(full_mask, split, src);
                const int a = __shfl_sync(full_mask, cl, src), b = __shfl_sync(full_mask, cr, src);
                const bool r = __shfl_sync(full_mask, root ? 1 : 0, src) != 0;
                const int got = hploc_merge_warp(C, l, sp, a, b, r ? 1 : hploc_threshold, radius, tree, counter);
                if (lane == src) count = got;
            }
            if (root) active = false;
        }
    }
}

__global__ void set_int_kernel(int32_t* p, int32_t v) { *p = v; }

}  // namespace

template <class Key>
void hploc_cluster_device(const MeshView& m, const Key* keys, const uint32_t* ids, const float* scene_scale, int n,
                          int radius, const PlocScratch& s, cudaStream_t st, int max_blocks) {
    BoxSlot* C = s.cl[0];
    BoxSlot* tree = s.tree;
    static_assert(2 * sizeof(HplocSlot) <= sizeof(BoxSlot), "H-PLOC's slots fit in the second cluster buffer");
    HplocSlot* slot = reinterpret_cast<HplocSlot*>(s.cl[1]);
    int32_t* visits = s.word[5];
    int32_t* counter = s.totals + 3;
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_init_step(m, ids, *scene_scale, C, static_cast<int>(i)); }, st, max_blocks);
    GROVE_CUDA_CHECK(cudaMemsetAsync(visits, 0, sizeof(int32_t) * (n - 1), st));
    set_int_kernel<<<1, 1, 0, st>>>(counter, n - 1);
    GROVE_CUDA_CHECK_LAUNCH("set_int_kernel");
    hploc_kernel<Key><<<grid_for(n, 256, max_blocks), 256, 0, st>>>(keys, n, radius, C, slot, visits, tree, counter);
    GROVE_CUDA_CHECK_LAUNCH("hploc_kernel");
    GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host, counter, sizeof(int32_t), cudaMemcpyDeviceToHost, st));
    GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host + 1, &C[0].ref, sizeof(int32_t), cudaMemcpyDeviceToHost, st));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
    if (s.host[0] != 0 || s.host[1] != 0)
        throw Error("build_hploc: internal error, " + std::to_string(s.host[0]) + " nodes left");
}
template void hploc_cluster_device<uint32_t>(const MeshView&, const uint32_t*, const uint32_t*, const float*, int, int,
                                             const PlocScratch&, cudaStream_t, int);
template void hploc_cluster_device<uint64_t>(const MeshView&, const uint64_t*, const uint32_t*, const float*, int, int,
                                             const PlocScratch&, cudaStream_t, int);

size_t ploc_scratch_bytes(int64_t n) {
    return 2 * align_up(sizeof(BoxSlot) * n) + align_up(2 * sizeof(BoxSlot) * n) + 9 * align_up(4 * n) + align_up(16);
}

size_t ploc_scan_temp_bytes(int64_t n) {
    size_t bytes = 0;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, bytes, static_cast<int32_t*>(nullptr),
                                                   static_cast<int32_t*>(nullptr), static_cast<int>(n)));
    return bytes;
}

PlocScratch ploc_carve(void* arena, int64_t n, int32_t* host_pinned, void* cub_temp, size_t cub_bytes) {
    char* p = static_cast<char*>(arena);
    auto take = [&](size_t bytes) {
        char* q = p;
        p += align_up(bytes);
        return q;
    };
    PlocScratch s{};
    s.cl[0] = reinterpret_cast<BoxSlot*>(take(sizeof(BoxSlot) * n));
    s.cl[1] = reinterpret_cast<BoxSlot*>(take(sizeof(BoxSlot) * n));
    s.tree = reinterpret_cast<BoxSlot*>(take(2 * sizeof(BoxSlot) * n));
    for (auto& w : s.word) w = reinterpret_cast<int32_t*>(take(4 * n));
    s.cost = reinterpret_cast<float*>(take(4 * n));
    s.leaf_up = reinterpret_cast<int32_t*>(take(4 * n));
    s.visits = reinterpret_cast<int32_t*>(take(4 * n));
    s.totals = reinterpret_cast<int32_t*>(take(16));
    s.host = host_pinned;
    s.cub_temp = cub_temp;
    s.cub_bytes = cub_bytes;
    return s;
}

void ploc_cluster_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int radius,
                         const PlocScratch& s, cudaStream_t st, int max_blocks) {
    BoxSlot* cl = s.cl[0];
    BoxSlot* next = s.cl[1];
    BoxSlot* tree = s.tree;
    int32_t *nn = s.word[0], *merge_flag = s.word[1], *merge_pos = s.word[2], *keep_flag = s.word[3],
            *keep_pos = s.word[4];
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_init_step(m, ids, *scene_scale, cl, static_cast<int>(i)); }, st,
        max_blocks);
    int c = n;
    int32_t nodes_left = n - 1;
    bool forced = false;
    while (c > 1) {
        const BoxSlot* cur = cl;
        for_each_index(
            c, [=] __device__(int64_t i) { ploc_nn_step(cur, c, radius, forced, nn, static_cast<int>(i)); }, st,
            max_blocks);
        for_each_index(
            c, [=] __device__(int64_t i) { ploc_flag_step(nn, merge_flag, keep_flag, static_cast<int>(i)); }, st,
            max_blocks);
        exclusive_sum(s, merge_flag, merge_pos, c, st);
        exclusive_sum(s, keep_flag, keep_pos, c, st);
        scan_totals_kernel<<<1, 1, 0, st>>>(merge_flag, merge_pos, keep_flag, keep_pos, c, s.totals);
        GROVE_CUDA_CHECK_LAUNCH("scan_totals_kernel");
        GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host, s.totals, 2 * sizeof(int32_t), cudaMemcpyDeviceToHost, st));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
        const int32_t merges = s.host[0], kept = s.host[1];
        if (merges < 1 || kept != c - merges)
            throw Error("build_ploc: internal error, a round merged " + std::to_string(merges) + " of " +
                        std::to_string(c) + " clusters");
        const int32_t base = nodes_left - merges;
        BoxSlot* out = next;
        for_each_index(
            c,
            [=] __device__(int64_t i) {
                ploc_merge_step(cur, nn, merge_flag, merge_pos, keep_flag, keep_pos, base, tree, out,
                                static_cast<int>(i));
            },
            st, max_blocks);
        next = cl;
        cl = out;
        forced = ploc_forced_round(merges, c);
        nodes_left = base;
        c = kept;
    }
    if (nodes_left != 0)
        throw Error("build_ploc: internal error, the rounds left " + std::to_string(nodes_left) + " nodes");
}

int32_t ploc_layout_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int max_leaf,
                           const PlocScratch& s, BvhNode* nodes, PackedTri* tris, cudaStream_t st, int max_blocks) {
    const int inner = n - 1;
    const PlocLayout L{s.tree, s.word[0], s.leaf_up, s.word[1], s.cost, s.word[2], s.word[3], s.visits, s.word[4]};
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_link_step(L, static_cast<int>(k)); }, st, max_blocks);
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_cost_climb(L, max_leaf, static_cast<int>(i)); }, st, max_blocks);
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_keep_step(L, max_leaf, static_cast<int>(k)); }, st, max_blocks);
    for_each_index(
        inner, [=] __device__(int64_t k) { ploc_write_step(L, nodes, static_cast<int>(k)); }, st, max_blocks);
    for_each_index(
        n, [=] __device__(int64_t i) { ploc_pack_step(m, ids, *scene_scale, L, tris, static_cast<int>(i)); }, st,
        max_blocks);
    GROVE_CUDA_CHECK(cudaMemcpyAsync(s.host + 2, L.out_leaves, sizeof(int32_t), cudaMemcpyDeviceToHost, st));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
    return s.host[2] - 1;
}

}  // namespace grove::cuda
