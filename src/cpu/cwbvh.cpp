// The compressed 8-wide BVH of Ylitie, Karras and Laine 2017 on the host: the collapse (the
// level-by-level steps of src/core/cwbvh_build.hpp, which the GPU runs too), its structural
// check, and the CPU kernel over the shared traversal body.
#include "src/core/cwbvh.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/cwbvh_build.hpp"
#include "src/core/lbvh.hpp"
#include "src/cpu/coverage.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {
namespace {

// Bounds of a wide subtree's triangles; checks the structure on the way (see validate_cwbvh).
struct Checker {
    const CwbvhView& w;
    const MeshView& mesh;
    std::vector<uint8_t> node_seen, tri_seen, prim_seen;
    bool spatial_splits = false;  // a slot holds parts of its triangles (validate_cwbvh)
    int max_depth = 0;
    // spatial_splits: per leaf-slot triangle, the region a ray reaches it through (its slot's
    // quantized box within every ancestor's), exact in double.
    struct Reach {
        double lo[3], hi[3];
    };
    std::vector<std::pair<int32_t, Reach>> parts;

    static bool same(Vec3 a, Vec3 b) { return a.x == b.x && a.y == b.y && a.z == b.z; }

    [[noreturn]] void fail(uint32_t node, const std::string& what) const {
        throw Error("invalid CWBVH at node " + std::to_string(node) + ": " + what);
    }

    Aabb visit(uint32_t me, int depth, const Reach& reach) {
        if (me >= static_cast<uint32_t>(w.node_count)) fail(me, "node index out of range");
        if (node_seen[me]++) fail(me, "node reached twice");
        max_depth = std::max(max_depth, depth);
        const CwbvhNode& n = w.nodes[me];
        const uint8_t* qlo[3] = {n.qlo_x, n.qlo_y, n.qlo_z};
        const uint8_t* qhi[3] = {n.qhi_x, n.qhi_y, n.qhi_z};
        const uint8_t ex[3] = {n.ex, n.ey, n.ez};
        const float p[3] = {n.px, n.py, n.pz};
        for (int a = 0; a < 3; ++a)
            if (ex[a] < 1 || ex[a] > 254) fail(me, "exponent out of range");
        Aabb box = empty_box();
        uint32_t inner = 0, tri_bits = 0;
        for (int s = 0; s < 8; ++s) {
            const uint32_t meta = n.meta[s];
            const bool is_inner = (n.imask >> s) & 1;
            if (meta == 0) {
                if (is_inner) fail(me, "imask names an empty slot");
                continue;
            }
            Reach slot = reach;  // the slot's quantized box (exact, in double) within the ancestors'
            for (int a = 0; a < 3; ++a) {
                const double step = std::ldexp(1.0, int(ex[a]) - 127);
                slot.lo[a] = std::max(slot.lo[a], double(p[a]) + qlo[a][s] * step);
                slot.hi[a] = std::min(slot.hi[a], double(p[a]) + qhi[a][s] * step);
            }
            Aabb c;
            if (is_inner) {
                if (meta != ((1u << 5) | (24u + s))) fail(me, "inner slot " + std::to_string(s) + " has a wrong meta");
                c = visit(n.child_base + inner++, depth + 1, slot);
            } else {
                const uint32_t off = meta & 0x1Fu, unary = meta >> 5;
                if (unary != 1 && unary != 3 && unary != 7) fail(me, "leaf slot with a bad triangle count");
                const uint32_t count = unary == 1 ? 1 : (unary == 3 ? 2 : 3);
                if (off + count > 24) fail(me, "leaf triangles past the 24 offset bits");
                const uint32_t bits = unary << off;
                if (tri_bits & bits) fail(me, "two leaf slots share a triangle");
                tri_bits |= bits;
                c = empty_box();
                for (uint32_t t = n.tri_base + off; t < n.tri_base + off + count; ++t) {
                    if (t >= static_cast<uint32_t>(w.tri_count)) fail(me, "triangle index out of range");
                    if (tri_seen[t]++) fail(me, "triangle " + std::to_string(t) + " referenced twice");
                    const PackedTri& pt = w.tris[t];
                    if (pt.prim < 0 || pt.prim >= mesh.triangle_count) fail(me, "primitive index out of range");
                    if (prim_seen[pt.prim]++ && !spatial_splits)
                        fail(me, "primitive " + std::to_string(pt.prim) + " appears twice");
                    prim_seen[pt.prim] = 1;
                    Vec3 a, b, cc;
                    load_triangle(mesh, static_cast<uint32_t>(pt.prim), a, b, cc);
                    if (!same(a, pt.v0) || !same(b, pt.v1) || !same(cc, pt.v2))
                        fail(me, "triangle " + std::to_string(t) + " differs from its mesh primitive");
                    c = merge(merge(merge(c, pt.v0), pt.v1), pt.v2);
                    if (spatial_splits) parts.push_back({pt.prim, slot});
                }
            }
            // The quantized box (exact, in double) must contain the child's contents. A slot of
            // a spatial-split tree holds parts of triangles: coverage() checks those instead.
            for (int a = 0; a < 3 && !spatial_splits; ++a) {
                const double step = std::ldexp(1.0, int(ex[a]) - 127);
                const double lo = double(p[a]) + qlo[a][s] * step, hi = double(p[a]) + qhi[a][s] * step;
                if (lo > get(c.lo, a) || hi < get(c.hi, a))
                    fail(me, "slot " + std::to_string(s) + "'s quantized box does not contain its child");
            }
            box = merge(merge(box, c.lo), c.hi);
        }
        return box;
    }

    // Points of a barycentric grid on each triangle lie in the reach of one of its slots.
    void coverage() {
        cpu::check_coverage(
            parts, mesh,
            [](const Reach& r, Vec3 q) {
                for (int ax = 0; ax < 3; ++ax)
                    if (!(r.lo[ax] <= get(q, ax) && get(q, ax) <= r.hi[ax])) return false;
                return true;
            },
            "invalid CWBVH");
    }
};

template <bool AnyHit>
Hit trace_one(const CwbvhView& w, const Ray& r, bool nearest) {
    if (!AnyHit && nearest) return trace_cwbvh_nearest(DirectCwbvhLoader{w.nodes}, DirectTriLoader{w.tris}, r);
    return trace_cwbvh<AnyHit>(DirectCwbvhLoader{w.nodes}, DirectTriLoader{w.tris}, r);
}

}  // namespace

HostCwbvh collapse_cwbvh(const BvhView& b) {
    if (b.node_count <= 0) throw Error("collapse_cwbvh: the tree has no nodes");
    HostCwbvh out;
    out.tris.resize(static_cast<size_t>(b.tri_count));
    out.nodes.reserve(static_cast<size_t>(b.node_count) / 3 + 1);
    out.nodes.resize(1);
    // The SAH costs bottom-up, then level by level: plan and count, scan, then plan again and
    // write (the GPU's steps).
    std::vector<float> cost(8 * static_cast<size_t>(b.node_count));
    std::vector<int32_t> arrivals(static_cast<size_t>(b.node_count), 0);
    cpu::for_each_index(
        b.node_count, [&](int64_t i) { cwbvh_cost_climb(b, cost.data(), arrivals.data(), static_cast<int32_t>(i)); },
        1024);
    const float* cp = cost.data();
    std::vector<CwbvhTask> cur{{0, 0}}, next;
    std::vector<uint64_t> counts, offsets;
    uint64_t tri_cursor = 0;
    std::atomic<bool> failed{false};
    while (!cur.empty()) {
        ++out.depth;
        const int64_t m = static_cast<int64_t>(cur.size());
        counts.resize(m);
        offsets.resize(m);
        cpu::for_each_index(
            m,
            [&](int64_t i) {
                CwbvhPlan p;
                cwbvh_plan(b, cur[i], p, cp);
                counts[i] = (uint64_t(p.inner) << 32) | p.tris;
            },
            64);
        std::exclusive_scan(counts.begin(), counts.end(), offsets.begin(), uint64_t(0));
        const uint64_t total = offsets.back() + counts.back();
        const uint32_t inner = static_cast<uint32_t>(total >> 32), tris = static_cast<uint32_t>(total);
        if (tri_cursor + tris > out.tris.size())
            throw Error("collapse_cwbvh: the leaves hold more triangles than the tree");
        const uint32_t child_start = static_cast<uint32_t>(out.nodes.size());
        out.nodes.resize(out.nodes.size() + inner);
        next.resize(inner);
        cpu::for_each_index(
            m,
            [&](int64_t i) {
                CwbvhPlan p;
                cwbvh_plan(b, cur[i], p, cp);
                const uint32_t io = static_cast<uint32_t>(offsets[i] >> 32), to = static_cast<uint32_t>(offsets[i]);
                if (!cwbvh_write(b, cur[i], p, child_start + io, static_cast<uint32_t>(tri_cursor) + to,
                                 out.nodes.data(), out.tris.data(), next.data() + io))
                    failed = true;
            },
            64);
        tri_cursor += tris;
        cur.swap(next);
    }
    if (failed) throw Error("collapse_cwbvh: a node's extent does not fit the 8-bit quantization");
    if (tri_cursor != out.tris.size()) throw Error("collapse_cwbvh: the leaves do not hold every triangle of the tree");
    return out;
}

void attach_cwbvh(HostBvh& bvh) { bvh.wide = collapse_cwbvh(bvh.view()); }

void validate_cwbvh(const CwbvhView& w, const MeshView& mesh, bool spatial_splits) {
    if (w.node_count <= 0 || !w.nodes) throw Error("invalid CWBVH: no nodes");
    if (spatial_splits ? w.tri_count < mesh.triangle_count : w.tri_count != mesh.triangle_count)
        throw Error("invalid CWBVH: " + std::to_string(w.tri_count) + " triangles for a mesh of " +
                    std::to_string(mesh.triangle_count));
    Checker c{w, mesh, std::vector<uint8_t>(w.node_count), std::vector<uint8_t>(w.tri_count),
              std::vector<uint8_t>(mesh.triangle_count), spatial_splits, 0, {}};
    const double inf = INFINITY;
    c.visit(0, 1, {{-inf, -inf, -inf}, {inf, inf, inf}});
    if (spatial_splits) c.coverage();
    for (int64_t i = 0; i < mesh.triangle_count; ++i)
        if (!c.prim_seen[i]) throw Error("invalid CWBVH: primitive " + std::to_string(i) + " is in no leaf");
    for (int32_t i = 0; i < w.node_count; ++i)
        if (!c.node_seen[i]) throw Error("invalid CWBVH: node " + std::to_string(i) + " is unreachable");
    for (int32_t i = 0; i < w.tri_count; ++i)
        if (!c.tri_seen[i]) throw Error("invalid CWBVH: triangle " + std::to_string(i) + " is in no leaf");
    if (c.max_depth != w.depth)
        throw Error("invalid CWBVH: depth " + std::to_string(w.depth) + " recorded, " + std::to_string(c.max_depth) +
                    " found");
}

void trace_cpu_cwbvh(const CwbvhView& w, const Ray* rays, Hit* hits, int64_t n, bool any_hit, bool nearest) {
    if (w.node_count <= 0 || !w.nodes) throw Error("trace_cpu_cwbvh: no 8-wide tree (attach_cwbvh)");
    if (nearest && !any_hit && w.depth > cwbvh_nearest_max_depth)
        throw Error("CWBVH depth " + std::to_string(w.depth) + " exceeds ylitie_cwbvh_nearest's limit of " +
                    std::to_string(cwbvh_nearest_max_depth) + "; use ylitie_cwbvh");
    if (w.depth > traversal_stack_size + 1)
        throw Error("CWBVH depth " + std::to_string(w.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            hits[i] = any_hit ? trace_one<true>(w, rays[i], nearest) : trace_one<false>(w, rays[i], nearest);
        },
        256);
}

}  // namespace grove
