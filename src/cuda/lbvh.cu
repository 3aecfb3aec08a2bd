// GPU LBVH: Karras 2012's four stages (stage 4 in global or shared memory) and Apetrei 2014's
// fused pass, on the per-element bodies of src/core/lbvh.hpp; and PLOC (src/cuda/ploc.cu) after
// the same Morton and sort stages. The output lands in the traversal layout on the device;
// nothing goes through the host.
#include <cub/block/block_reduce.cuh>
#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_scan.cuh>
#include <cuda/atomic>

#include "grove/error.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/ploc.hpp"
#include "src/cuda/common.cuh"
#include "src/cuda/ploc.cuh"

namespace grove::cuda {

// ---- workspace ----
struct BuildWorkspace::Impl {
    int64_t capacity = -1;  // of the buffers every builder uses (keys, ids, CUB's temp)
    int key_bytes = 0;
    DeviceBuffer keys[2], ids[2];
    DeviceBuffer info, leaf_up, flags, out_index, slot, visits;  // the LBVH's only
    int64_t lbvh_capacity = -1;
    DeviceBuffer cub_temp;
    size_t cub_bytes = 0;
    DeviceBuffer ploc;  // PLOC's scratch (ploc_scratch_bytes), grown by reserve() for PLOC configs
    int64_t ploc_capacity = -1;
    DeviceBuffer small;             // centroid bounds (6 ordered ints), Morton frame, node count, stats
    int32_t* host_count = nullptr;  // pinned
    cudaEvent_t ev[6]{};
    Impl() {
        for (auto& e : ev) GROVE_CUDA_CHECK(cudaEventCreate(&e));
        GROVE_CUDA_CHECK(cudaMallocHost(&host_count, sizeof(int32_t) * 4));
    }
    ~Impl() {
        for (auto& e : ev) cudaEventDestroy(e);
        cudaFreeHost(host_count);
    }
};

BuildWorkspace::BuildWorkspace() : impl_(new Impl) {}
BuildWorkspace::~BuildWorkspace() { delete impl_; }

namespace {

struct SmallBlock {
    int32_t bounds[6];  // ordered-int encoded min xyz, max xyz
    MortonFrame frame;
    float scene_scale;  // widen_for_traversal's: the centroid bounds' magnitude
    int32_t node_count;
    int32_t depth;
    double sah_sum;
    unsigned long long leaves;
    unsigned long long inner;
    unsigned long long histogram[max_leaf_size_limit + 1];
};

// Floats as ints that order like the floats (for atomicMin/Max).
__device__ __forceinline__ int32_t float_to_ordered(float f) {
    const int32_t i = __float_as_int(f);
    return i >= 0 ? i : i ^ 0x7fffffff;
}
__device__ __forceinline__ float ordered_to_float(int32_t i) { return __int_as_float(i >= 0 ? i : i ^ 0x7fffffff); }

__global__ void init_small(SmallBlock* s) {
    for (int k = 0; k < 3; ++k) {
        s->bounds[k] = float_to_ordered(INFINITY);
        s->bounds[3 + k] = float_to_ordered(-INFINITY);
    }
}

constexpr int reduce_block = 256;

__global__ void __launch_bounds__(reduce_block) centroid_bounds_kernel(MeshView m, SmallBlock* s) {
    Aabb acc = empty_box();
    GROVE_GRID_STRIDE(i, m.triangle_count) acc = merge(acc, box_center(prim_box(m, static_cast<uint32_t>(i))));
    using Reduce = cub::BlockReduce<float, reduce_block>;
    __shared__ typename Reduce::TempStorage tmp;
    const float v[6] = {acc.lo.x, acc.lo.y, acc.lo.z, -acc.hi.x, -acc.hi.y, -acc.hi.z};
    for (int k = 0; k < 6; ++k) {
        const float r = Reduce(tmp).Reduce(v[k], [](float a, float b) { return min_exact(a, b); });
        if (threadIdx.x == 0) {
            if (k < 3)
                atomicMin(&s->bounds[k], float_to_ordered(r));
            else
                atomicMax(&s->bounds[k], float_to_ordered(-r));
        }
        __syncthreads();  // tmp is reused
    }
}

__global__ void make_frame_kernel(SmallBlock* s, int bits_per_axis) {
    Aabb b;
    b.lo = {ordered_to_float(s->bounds[0]), ordered_to_float(s->bounds[1]), ordered_to_float(s->bounds[2])};
    b.hi = {ordered_to_float(s->bounds[3]), ordered_to_float(s->bounds[4]), ordered_to_float(s->bounds[5])};
    s->frame = make_morton_frame(b, bits_per_axis);
    s->scene_scale = box_magnitude(b);
}

template <class Key>
__global__ void morton_kernel(MeshView m, const SmallBlock* s, Key* keys, uint32_t* ids) {
    const MortonFrame f = s->frame;
    GROVE_GRID_STRIDE(i, m.triangle_count) morton_step<Key>(m, f, keys, ids, i);
}

template <class Key>
__global__ void karras_kernel(const Key* keys, int n, int max_leaf, KarrasArrays k) {
    GROVE_GRID_STRIDE(i, n - 1) karras_step<Key>(keys, n, max_leaf, k, static_cast<int>(i));
}

__global__ void bottom_up_kernel(MeshView m, const uint32_t* ids, const SmallBlock* s, int n, int max_leaf,
                                 KarrasArrays k, BvhNode* out, PackedTri* tris) {
    const float scale = s->scene_scale;
    GROVE_GRID_STRIDE(i, n) karras_bottom_up_step(m, ids, scale, max_leaf, k, out, tris, static_cast<int>(i));
}

// Stage 4 with shared memory (the seed's variant): a block owns a chunk of `block` sorted
// leaves. A node whose range lies inside the chunk has both children climbed by this block,
// so its visit counter lives in shared memory; the Karras node index of
// such a node is inside its range, hence inside the chunk (slot = index - chunk start). Nodes
// that straddle chunks use the global path. Every thread of a block runs the same number of
// loop iterations, so all of them reach each __syncthreads() (partial chunks included).
constexpr int shared_block = 256;

__global__ void __launch_bounds__(shared_block)
    bottom_up_shared_kernel(MeshView m, const uint32_t* ids, const SmallBlock* s, int n, int max_leaf, KarrasArrays k,
                            BvhNode* out, PackedTri* tris) {
    __shared__ int32_t s_visits[shared_block];
    const float scale = s->scene_scale;
    const int64_t chunks = (n + shared_block - 1) / shared_block;
    for (int64_t chunk = blockIdx.x; chunk < chunks; chunk += gridDim.x) {
        const int lo = static_cast<int>(chunk * shared_block);
        const int hi = min(n, lo + shared_block) - 1;  // inclusive
        s_visits[threadIdx.x] = 0;
        __syncthreads();
        const int i = lo + static_cast<int>(threadIdx.x);
        if (i < n) {
            Aabb box;
            pack_triangle(m, ids[i], tris, i, scale, box);
            // A node inside the chunk: a block-scope counter in shared memory. Its slots stay
            // in global memory (the same SM's L1), ordered by the counter's block-scope
            // acq_rel: slots in shared memory were a little faster, but racecheck, which does
            // not follow atomics, reports them as hazards.
            karras_climb(k, max_leaf, out, i, box, [&](int32_t node, const KarrasInfo& info) {
                if (info.first < lo || info.last > hi) return atomic_visit(&k.visits[node]);
                ::cuda::atomic_ref<int32_t, ::cuda::thread_scope_block> c(s_visits[node - lo]);
                return c.fetch_add(1, ::cuda::memory_order_acq_rel);
            });
        }
        __syncthreads();  // before the next chunk reuses the shared arrays
    }
}

template <class Key>
__global__ void apetrei_kernel(MeshView m, const Key* keys, const uint32_t* ids, const SmallBlock* s, int n,
                               int max_leaf, ApetreiArrays a, BvhNode* out, PackedTri* tris) {
    const float scale = s->scene_scale;
    GROVE_GRID_STRIDE(i, n) apetrei_step<Key>(m, keys, ids, scale, n, max_leaf, a, out, tris, static_cast<int>(i));
}

__global__ void single_leaf_kernel(MeshView m, const uint32_t* ids, const SmallBlock* s, int n, BvhNode* out,
                                   PackedTri* tris) {
    if (blockIdx.x != 0 || threadIdx.x != 0) return;
    Aabb box = empty_box();
    for (int i = 0; i < n; ++i) {
        Aabb b;
        pack_triangle(m, ids[i], tris, i, s->scene_scale, b);
        box = merge(box, b);
    }
    out[0] = single_leaf_root(box, n);
}

__global__ void count_kernel(const int32_t* flags, const int32_t* scan, int n_inner, SmallBlock* s) {
    s->node_count = scan[n_inner - 1] + flags[n_inner - 1];
}

// Statistics, outside the timed region: per node slot, its children's SAH terms; the depth
// by climbing from every leaf.
__global__ void stats_kernel(const BvhNode* nodes, int count, SmallBlock* s) {
    GROVE_GRID_STRIDE(i, count) {
        const BvhNode n = nodes[i];
        if (i > 0 && is_unused_slot(n)) continue;
        double sum = i == 0 ? sah_traversal_cost * half_area(merge(child_box(n, 0), child_box(n, 1))) : 0.0;
        atomicAdd(&s->inner, 1ull);
        for (int c = 0; c < 2; ++c) {
            const int32_t r = n.child[c];
            const float a = half_area(child_box(n, c));
            if (is_leaf_ref(r)) {
                const int cnt = leaf_count(r);
                if (cnt == 0) continue;
                sum += sah_intersection_cost * a * cnt;
                atomicAdd(&s->leaves, 1ull);
                atomicAdd(&s->histogram[cnt], 1ull);
                int depth = 2;
                for (int32_t p = static_cast<int32_t>(i); p != 0; p = parent_index(nodes[p].parent)) ++depth;
                atomicMax(&s->depth, depth);
            } else {
                sum += sah_traversal_cost * a;
            }
        }
        atomicAdd(&s->sah_sum, sum);
    }
}

size_t sort_temp_bytes(int64_t n, int key_bytes) {
    size_t bytes = 0;
    if (key_bytes == 4) {
        cub::DoubleBuffer<uint32_t> k(nullptr, nullptr);
        cub::DoubleBuffer<uint32_t> v(nullptr, nullptr);
        GROVE_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(nullptr, bytes, k, v, static_cast<int>(n), 0, 30));
    } else {
        cub::DoubleBuffer<uint64_t> k(nullptr, nullptr);
        cub::DoubleBuffer<uint32_t> v(nullptr, nullptr);
        GROVE_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(nullptr, bytes, k, v, static_cast<int>(n), 0, 63));
    }
    size_t scan = 0;
    GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, scan, static_cast<int32_t*>(nullptr),
                                                   static_cast<int32_t*>(nullptr), static_cast<int>(n)));
    return std::max(bytes, scan);
}

template <class Key>
BuildStats build(const MeshView& m, const BuildConfig& cfg, BuildWorkspace::Impl& w, DeviceBvh& out, cudaStream_t st,
                 bool timed) {
    const int n = static_cast<int>(m.triangle_count);
    const int max_leaf = cfg.max_leaf_size;
    const int nb = cfg.block_count;
    const int block = 256;
    SmallBlock* small = w.small.as<SmallBlock>();
    Key* keys0 = w.keys[0].as<Key>();
    Key* keys1 = w.keys[1].as<Key>();
    uint32_t* ids0 = w.ids[0].as<uint32_t>();
    uint32_t* ids1 = w.ids[1].as<uint32_t>();
    BvhNode* nodes = out.nodes.as<BvhNode>();
    PackedTri* tris = out.tris.as<PackedTri>();
    auto mark = [&](int k) {
        if (timed) GROVE_CUDA_CHECK(cudaEventRecord(w.ev[k], st));
    };
    GROVE_CUDA_CHECK(cudaMemsetAsync(small, 0, sizeof(SmallBlock), st));  // before the first event

    mark(0);
    init_small<<<1, 1, 0, st>>>(small);
    GROVE_CUDA_CHECK_LAUNCH("init_small");
    centroid_bounds_kernel<<<grid_for(n, reduce_block, nb ? nb : 1024), reduce_block, 0, st>>>(m, small);
    GROVE_CUDA_CHECK_LAUNCH("centroid_bounds_kernel");
    make_frame_kernel<<<1, 1, 0, st>>>(small, MortonTraits<Key>::bits_per_axis);
    GROVE_CUDA_CHECK_LAUNCH("make_frame_kernel");
    morton_kernel<Key><<<grid_for(n, block, nb), block, 0, st>>>(m, small, keys0, ids0);
    GROVE_CUDA_CHECK_LAUNCH("morton_kernel");
    mark(1);

    // Only the live bits; the result is wherever Current() points after the passes.
    cub::DoubleBuffer<Key> dk(keys0, keys1);
    cub::DoubleBuffer<uint32_t> dv(ids0, ids1);
    size_t temp = w.cub_bytes;
    GROVE_CUDA_CHECK(
        cub::DeviceRadixSort::SortPairs(w.cub_temp.data(), temp, dk, dv, n, 0, MortonTraits<Key>::bits, st));
    const Key* keys = dk.Current();
    const uint32_t* ids = dv.Current();
    mark(2);

    int32_t node_count = 0;
    const bool ploc = is_clustering_builder(cfg.builder);
    if (n <= max_leaf) {
        single_leaf_kernel<<<1, 1, 0, st>>>(m, ids, small, n, nodes, tris);
        GROVE_CUDA_CHECK_LAUNCH("single_leaf_kernel");
        mark(3);
        mark(4);
        node_count = 1;
    } else if (ploc) {
        const PlocScratch ps = ploc_carve(w.ploc.data(), n, w.host_count, w.cub_temp.data(), w.cub_bytes);
        if (cfg.builder == Builder::hploc)
            hploc_cluster_device<Key>(m, keys, ids, &small->scene_scale, n, hploc_radius(cfg.ploc_radius), ps, st, nb);
        else
            ploc_cluster_device(m, ids, &small->scene_scale, n, cfg.ploc_radius, ps, st, nb);
        mark(3);
        node_count = ploc_layout_device(m, ids, &small->scene_scale, n, max_leaf, ps, nodes, tris, st, nb);
        mark(4);
    } else if (cfg.variant == LbvhVariant::fused_apetrei) {
        const ApetreiArrays a{w.slot.as<BoxSlot>(), w.visits.as<int32_t>()};
        GROVE_CUDA_CHECK(cudaMemsetAsync(a.visits, 0, sizeof(int32_t) * (n - 1), st));
        mark(3);
        apetrei_kernel<Key><<<grid_for(n, block, nb), block, 0, st>>>(m, keys, ids, small, n, max_leaf, a, nodes, tris);
        GROVE_CUDA_CHECK_LAUNCH("apetrei_kernel");
        mark(4);
        node_count = n;
    } else {
        const KarrasArrays k{w.info.as<KarrasInfo>(), w.leaf_up.as<int32_t>(), w.flags.as<int32_t>(),
                             w.slot.as<BoxSlot>(), w.visits.as<int32_t>()};
        karras_kernel<Key><<<grid_for(n - 1, block, nb), block, 0, st>>>(keys, n, max_leaf, k);
        GROVE_CUDA_CHECK_LAUNCH("karras_kernel");
        // Kept flags -> compact output indices.
        size_t scan_bytes = w.cub_bytes;
        GROVE_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(w.cub_temp.data(), scan_bytes, w.flags.as<int32_t>(),
                                                       w.out_index.as<int32_t>(), n - 1, st));
        count_kernel<<<1, 1, 0, st>>>(w.flags.as<int32_t>(), w.out_index.as<int32_t>(), n - 1, small);
        GROVE_CUDA_CHECK_LAUNCH("count_kernel");
        KarrasArrays k2 = k;
        k2.out_index = w.out_index.as<int32_t>();
        mark(3);
        if (cfg.variant == LbvhVariant::shared_memory) {
            const int grid = grid_for(n, shared_block, nb);
            bottom_up_shared_kernel<<<grid, shared_block, 0, st>>>(m, ids, small, n, max_leaf, k2, nodes, tris);
            GROVE_CUDA_CHECK_LAUNCH("bottom_up_shared_kernel");
        } else {
            bottom_up_kernel<<<grid_for(n, block, nb), block, 0, st>>>(m, ids, small, n, max_leaf, k2, nodes, tris);
            GROVE_CUDA_CHECK_LAUNCH("bottom_up_kernel");
        }
        mark(4);
    }

    BuildStats stats;
    if (timed) {
        GROVE_CUDA_CHECK(cudaEventSynchronize(w.ev[4]));
        float ms[4];
        for (int k = 0; k < 4; ++k) GROVE_CUDA_CHECK(cudaEventElapsedTime(&ms[k], w.ev[k], w.ev[k + 1]));
        float total = 0;
        GROVE_CUDA_CHECK(cudaEventElapsedTime(&total, w.ev[0], w.ev[4]));
        const bool fused = !ploc && cfg.variant == LbvhVariant::fused_apetrei && n > max_leaf;
        stats.stages_ms = {{"morton", ms[0]}, {"sort", ms[1]}};
        if (ploc) {
            stats.stages_ms.push_back({"clustering", ms[2]});
            stats.stages_ms.push_back({"layout", ms[3]});
        } else if (fused) {
            stats.stages_ms.push_back({"fused", ms[2] + ms[3]});
        } else {
            stats.stages_ms.push_back({"hierarchy", ms[2]});
            stats.stages_ms.push_back({"boxes", ms[3]});
        }
        stats.total_ms = total;
    }
    if (node_count == 0) {
        GROVE_CUDA_CHECK(
            cudaMemcpyAsync(w.host_count, &small->node_count, sizeof(int32_t), cudaMemcpyDeviceToHost, st));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
        node_count = *w.host_count;
    }
    out.node_count = node_count;
    out.tri_count = n;
    // Statistics (untimed).
    stats_kernel<<<grid_for(node_count, 256), 256, 0, st>>>(nodes, node_count, small);
    GROVE_CUDA_CHECK_LAUNCH("stats_kernel");
    SmallBlock hs;
    GROVE_CUDA_CHECK(cudaMemcpyAsync(&hs, small, sizeof(SmallBlock), cudaMemcpyDeviceToHost, st));
    GROVE_CUDA_CHECK(cudaStreamSynchronize(st));
    stats.bvh.depth = hs.depth;
    stats.bvh.inner_nodes = static_cast<int64_t>(hs.inner);
    stats.bvh.leaves = static_cast<int64_t>(hs.leaves);
    stats.bvh.leaf_size_histogram.assign(hs.histogram, hs.histogram + max_leaf_size_limit + 1);
    // Root box area from the root node on the host.
    BvhNode root;
    GROVE_CUDA_CHECK(cudaMemcpy(&root, nodes, sizeof(BvhNode), cudaMemcpyDeviceToHost));
    const double ra = half_area(merge(child_box(root, 0), child_box(root, 1)));
    stats.bvh.sah_cost = hs.sah_sum / (ra > 0 ? ra : 1.0);
    out.depth = hs.depth;
    return stats;
}

}  // namespace

void BuildWorkspace::reserve(int64_t n, const BuildConfig& cfg) {
    Impl& w = *impl_;
    // Out of memory below leaves some buffers freed: until every buffer of a group has grown,
    // its capacity claims nothing, or the next call that fits the old capacity would build into
    // a freed buffer. And never below what earlier calls asked for: a later call that fits
    // returns without growing anything, so every size must hold for every buffer of its group.
    const bool clustering = is_clustering_builder(cfg.builder);
    if (clustering && n > w.ploc_capacity) {
        const int64_t cap = std::max<int64_t>(n, 2);
        w.ploc_capacity = -1;
        w.ploc.reserve(ploc_scratch_bytes(cap));
        w.ploc_capacity = cap;
    }
    // The LBVH's own arrays: not for PLOC and H-PLOC, which have theirs above.
    if (!clustering && n > w.lbvh_capacity) {
        const int64_t cap = std::max<int64_t>({n, w.lbvh_capacity, 2});
        w.lbvh_capacity = -1;
        w.info.reserve(sizeof(KarrasInfo) * cap);
        w.leaf_up.reserve(4 * cap);
        w.flags.reserve(4 * cap);
        w.out_index.reserve(4 * cap);
        w.slot.reserve(2 * sizeof(BoxSlot) * cap);
        w.visits.reserve(4 * cap);
        w.lbvh_capacity = cap;
    }
    const int kb = cfg.morton_bits == 63 ? 8 : 4;
    if (n <= w.capacity && kb <= w.key_bytes) return;
    n = std::max<int64_t>({n, w.capacity, 2});
    const int key_bytes = std::max(kb, w.key_bytes);
    w.capacity = -1;
    w.key_bytes = 0;
    for (auto& b : w.keys) b.reserve(static_cast<size_t>(key_bytes) * n);
    for (auto& b : w.ids) b.reserve(4 * n);
    w.cub_bytes = std::max({sort_temp_bytes(n, 4), sort_temp_bytes(n, 8), ploc_scan_temp_bytes(n)});
    w.cub_temp.reserve(w.cub_bytes);
    w.small.reserve(sizeof(SmallBlock));
    w.capacity = n;
    w.key_bytes = key_bytes;
}

BuildStats build_lbvh(const MeshView& m, const BuildConfig& cfg, BuildWorkspace& ws, DeviceBvh& out,
                      cudaStream_t stream, BuildTiming timing) {
    validate_config(cfg);
    if (m.triangle_count <= 0) throw Error("build_lbvh: the mesh has no triangles");
    if (m.triangle_count >= max_triangles) throw Error("build_lbvh: too many triangles");
    if (is_cpu_builder(cfg.builder))
        throw Error(std::string("build_lbvh: the device builders are lbvh and ploc; build ") + to_string(cfg.builder) +
                    " on the CPU and upload it");
    out.wide_node_count = 0;  // the 8-wide tree and key table of the old tree go with it
    out.key_slot_count = 0;
    out.quad_node_count = 0;
    out.mt_entry_count = 0;
    ws.reserve(m.triangle_count, cfg);
    // Output buffers grow here, outside the timed region.
    const int64_t slots = cfg.variant == LbvhVariant::fused_apetrei && cfg.builder == Builder::lbvh
                              ? m.triangle_count
                              : m.triangle_count - 1;
    out.nodes.reserve(sizeof(BvhNode) * std::max<int64_t>(1, slots));
    out.tris.reserve(sizeof(PackedTri) * m.triangle_count);
    return cfg.morton_bits == 63 ? build<uint64_t>(m, cfg, *ws.impl(), out, stream, timing.enabled)
                                 : build<uint32_t>(m, cfg, *ws.impl(), out, stream, timing.enabled);
}

}  // namespace grove::cuda
