// Pieces shared by the binned SAH builders (build_sah_cpu, build_sbvh_cpu): plain min/max box
// growth and the sweep over a row of bins.
#pragma once
#include <algorithm>
#include <vector>

#include "grove/bvh.hpp"
#include "src/core/math.hpp"

namespace grove::cpu {

// Plain min/max (minss/maxss), without merge()'s signed-zero rule. That rule makes the LBVH's
// boxes bit-identical across backends; these trees are built on the CPU only, and -0 and +0
// bound the same set.
inline void grow(Aabb& a, const Aabb& b) {
    a.lo = {std::min(a.lo.x, b.lo.x), std::min(a.lo.y, b.lo.y), std::min(a.lo.z, b.lo.z)};
    a.hi = {std::max(a.hi.x, b.hi.x), std::max(a.hi.y, b.hi.y), std::max(a.hi.z, b.hi.z)};
}
inline void grow(Aabb& a, const Vec3& p) {
    a.lo = {std::min(a.lo.x, p.x), std::min(a.lo.y, p.y), std::min(a.lo.z, p.z)};
    a.hi = {std::max(a.hi.x, p.x), std::max(a.hi.y, p.y), std::max(a.hi.z, p.z)};
}

// Box and centroid bounds of n references (anything with a `box`).
template <class Ref>
void bounds_of(const Ref* refs, size_t n, Aabb& box, Aabb& cb) {
    box = empty_box();
    cb = empty_box();
    for (size_t i = 0; i < n; ++i) {
        grow(box, refs[i].box);
        grow(cb, box_center(refs[i].box));
    }
}

// A bin: the box of what falls in it, the references that start in it (they count on the left
// of every plane after it) and those that end in it (on the right of every plane before it).
// Object bins hold whole references, so both counts are the same.
struct SahBin {
    Aabb box;
    int32_t enter = 0, exit = 0;
};

// For each plane between bins b and b + 1 with references on both sides, calls
// f(b, cost, left box, left count, right box, right count), the cost in SAH units of the parent
// (C_trav + C_isect (A_l N_l + A_r N_r) / A_parent). `scratch` is reused between calls.
template <class F>
void sweep_bins(const SahBin* bin, int nb, float parent_area, std::vector<SahBin>& scratch, F&& f) {
    scratch.resize(nb);
    Aabb acc = empty_box();
    int cnt = 0;
    for (int b = nb - 1; b > 0; --b) {  // scratch[b]: bins b.. on the right
        grow(acc, bin[b].box);
        cnt += bin[b].exit;
        scratch[b] = {acc, 0, cnt};
    }
    acc = empty_box();
    cnt = 0;
    for (int b = 0; b < nb - 1; ++b) {
        grow(acc, bin[b].box);
        cnt += bin[b].enter;
        const SahBin& r = scratch[b + 1];
        if (cnt == 0 || r.exit == 0) continue;
        const float cost =
            sah_traversal_cost + sah_intersection_cost * (half_area(acc) * cnt + half_area(r.box) * r.exit) / parent_area;
        f(b, cost, acc, cnt, r.box, r.exit);
    }
}

}  // namespace grove::cpu
