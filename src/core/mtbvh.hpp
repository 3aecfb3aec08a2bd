// Stackless traversal of a multiple threaded BVH (MtbvhNode; Smits 1998's skip links, one
// threaded tree per direction octant as Hachisuka 2015's per direction class): a ray's whole
// traversal state is one entry index. Each step tests one box, the entry's own; a hit inner
// entry leads to the next entry (its first child), a miss skips its subtree, a leaf is tested
// when its box is hit and followed by the next entry. The order is Hapala et al. 2011's (the
// split axis's near child first, by the direction's sign on that axis), fixed per octant, so the
// near and far planes are stored in the octant's order and the slab test orders nothing.
// Against the binary tree's stack traversal (two boxes a step, ordered by entry distance) it
// tests about as many boxes (conference's view 0: 45.5 against 47.5 per primary ray, with 3.8
// triangles against 4.0, grove_warp_model), at a step of half the instructions and no per-ray
// memory.
#pragma once
#include <cstdint>

#include "grove/bvh.hpp"
#include "src/core/traverse.hpp"

namespace grove {

// The ray's octant: bit k set where the direction's sign bit on axis k is (the sign of
// safe_inv's reciprocal, so -0 counts as negative, as the slab test orders it).
GROVE_HD int mtbvh_octant(const RayBoxPre& p) {
    return static_cast<int>((float_bits(p.inv_dir.x) >> 31) | ((float_bits(p.inv_dir.y) >> 31) << 1) |
                            ((float_bits(p.inv_dir.z) >> 31) << 2));
}

// ray_box on the entry's box, bit for bit: in the ray's own octant the near plane's slab
// distance is the smaller one exactly (the rounded distance is monotone in the plane), so
// min/max of each pair is the stored order.
GROVE_HD bool mtbvh_box(const RayBoxPre& p, const MtbvhNode& n, float tmin, float tmax) {
#if GROVE_BOX_FMA && GROVE_ON_DEVICE
    const float x0 = fmaf(n.near_x, p.inv_dir.x, -p.org_inv.x), x1 = fmaf(n.far_x, p.inv_dir.x, -p.org_inv.x);
    const float y0 = fmaf(n.near_y, p.inv_dir.y, -p.org_inv.y), y1 = fmaf(n.far_y, p.inv_dir.y, -p.org_inv.y);
    const float z0 = fmaf(n.near_z, p.inv_dir.z, -p.org_inv.z), z1 = fmaf(n.far_z, p.inv_dir.z, -p.org_inv.z);
#else
    const float x0 = (n.near_x - p.org.x) * p.inv_dir.x, x1 = (n.far_x - p.org.x) * p.inv_dir.x;
    const float y0 = (n.near_y - p.org.y) * p.inv_dir.y, y1 = (n.far_y - p.org.y) * p.inv_dir.y;
    const float z0 = (n.near_z - p.org.z) * p.inv_dir.z, z1 = (n.far_z - p.org.z) * p.inv_dir.z;
#endif
    return span_begin(x0, y0, z0, tmin) <= span_end(x1, y1, z1, tmax) * box_far_scale;
}

// Where a ray's walk starts: the first entry after its octant's root. The root's box holds all
// the others, so testing it would only cull rays that miss the whole scene; starting below it
// costs those rays a step or two and saves every other ray one (of about 45 on conference's
// primary rays). Every tree has an entry there: the root has a child with triangles.
GROVE_HD int32_t mtbvh_start(const RayBoxPre& p, int32_t entry_count) { return mtbvh_octant(p) * entry_count + 1; }

// Walks from entry i until an entry whose box the ray hits is a leaf: returns that leaf's
// reference, i past it; 0 (no leaf reference) once the walk is done (i is done_ref). The loop
// tests only its state, as Aila & Laine's inner loop: no exit from its middle, so the device
// keeps it a loop of its own (27 SASS a step on sm_90). Two forms lost on the GPU: the next
// entry's load issued before this one's test (46 SASS a step, register copies; not run), and
// two adjacent entries a step, the second taken where the first is entered (a descent waits on
// one load per two levels: 30.7 steps instead of 45.5 on conference's primary rays, at 50 SASS
// a step): primary rays within 1% of this form, AO -9%, diffuse -13% (H100, 2026-12-24).
template <class EntryLoader>
GROVE_HD int32_t mtbvh_walk(const EntryLoader& load, int32_t& i, const RayBoxPre& p, float tmin, float tmax) {
    int32_t leaf = 0;
    while (i != done_ref && leaf == 0) {
        const MtbvhNode n = load(i);
        const bool hit = mtbvh_box(p, n, tmin, tmax);
        // Past a hit entry, or a leaf, the next entry; past a missed inner one its skip link,
        // which lies beyond the next (so one max picks it, and i + 1 for a leaf's ref < 0). A
        // skip link points past the entry's subtree (or is done_ref), so i grows every step: no
        // walk loops. The end entry's box is missed: its link ends the walk.
        const int32_t next = i + 1;
        leaf = hit && n.ref < 0 ? n.ref : 0;
        i = hit ? next : (n.ref > next ? n.ref : next);
    }
    return leaf;
}

// Entries in host memory (the CPU kernel, the tests).
struct DirectMtbvhLoader {
    const MtbvhNode* nodes;
    GROVE_HD MtbvhNode operator()(int32_t i) const { return nodes[i]; }
};

// One pass: the walk to the next hit leaf, then its triangles. False: the ray is done (the walk
// ended, or any hit found one).
template <bool AnyHit, class EntryLoader, class TriLoader>
GROVE_HD bool mtbvh_pass(const EntryLoader& load, const TriLoader& load_tri, int32_t& i, const Ray& ray,
                         const RayBoxPre& bpre, const RayTriPre& tpre, Hit& hit) {
    const int32_t leaf = mtbvh_walk(load, i, bpre, ray.tmin, hit.t);
    if (leaf == 0) return false;
    return !(intersect_leaf<AnyHit>(leaf, load_tri, ray, tpre, hit) && AnyHit);
}

// The whole traversal, in the ray's octant's tree.
template <bool AnyHit, class EntryLoader, class TriLoader>
GROVE_HD Hit trace_stackless_hachisuka(const EntryLoader& load, int32_t entry_count, const TriLoader& load_tri,
                                       Ray ray) {
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    int32_t i = mtbvh_start(bpre, entry_count);
    while (mtbvh_pass<AnyHit>(load, load_tri, i, ray, bpre, tpre, hit)) {
    }
    return hit;
}

}  // namespace grove
