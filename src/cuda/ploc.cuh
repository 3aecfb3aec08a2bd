// The device side of the PLOC and H-PLOC builders (src/cuda/ploc.cu), called from build_lbvh's driver
// after its Morton and sort stages.
#pragma once
#include <cuda_runtime.h>

#include <cstdint>

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"
#include "src/core/lbvh.hpp"

namespace grove::cuda {

// Scratch of one PLOC build over n triangles, carved from one allocation (ploc_scratch_bytes).
struct PlocScratch {
    BoxSlot* cl[2];    // the clusters of this round and the next
    BoxSlot* tree;     // two child records per node (n - 1 nodes)
    int32_t* word[6];  // per element: the rounds' nn, flags and positions, then the layout's arrays
    float* cost;       // per node (the layout)
    int32_t* leaf_up;  // per triangle (the layout)
    int32_t* visits;   // per node (the layout)
    int32_t* totals;   // 4 ints: this round's merges and survivors
    int32_t* host;     // pinned, 4 ints
    void* cub_temp;
    size_t cub_bytes;
};
size_t ploc_scratch_bytes(int64_t n);
size_t ploc_scan_temp_bytes(int64_t n);
PlocScratch ploc_carve(void* arena, int64_t n, int32_t* host_pinned, void* cub_temp, size_t cub_bytes);

// The clustering rounds: from sorted ids to the PLOC tree in s.tree. Synchronises the stream
// once per round (the next round's size).
void ploc_cluster_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int radius,
                         const PlocScratch& s, cudaStream_t st, int max_blocks);
// H-PLOC's climb (one kernel): from sorted keys and ids to the cluster tree in s.tree.
template <class Key>
void hploc_cluster_device(const MeshView& m, const Key* keys, const uint32_t* ids, const float* scene_scale, int n,
                          int radius, const PlocScratch& s, cudaStream_t st, int max_blocks);
// The layout in the traversal format; returns the node count (synchronises once).
int32_t ploc_layout_device(const MeshView& m, const uint32_t* ids, const float* scene_scale, int n, int max_leaf,
                           const PlocScratch& s, BvhNode* nodes, PackedTri* tris, cudaStream_t st, int max_blocks);

}  // namespace grove::cuda
