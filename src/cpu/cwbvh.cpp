// The compressed 8-wide BVH of Ylitie, Karras and Laine 2017: the collapse of a binary tree
// (on the host), its structural check, and the CPU kernel over the shared traversal body.
//
// The collapse is greedy where the paper's is an SAH-optimal dynamic program: from a binary
// node's two children it opens the inner child of largest surface area while the children
// fit in eight slots. A leaf takes one slot per three triangles (the meta field's unary
// count holds at most three), each slot with the tight box of its triangles; a leaf too big
// to fit becomes a wide node of its own. Slots are assigned per ray octant as in the paper
// (section 3.2), greedily: the child farthest back along an octant's diagonal takes that
// octant's slot, so rays of that octant visit the children roughly front to back.
#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/cwbvh.hpp"
#include "src/core/lbvh.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {
namespace {

struct Item {
    Aabb box;
    int32_t node = -1;       // binary inner node, or -1 for triangles
    int32_t first = 0;       // triangles [first, first + count) of the binary tree
    int32_t count = 0;
    bool wrap = false;       // a leaf that became a wide node of its own
};

// At most eight children (plus room for a node's two before wrapping), without allocations:
// the collapse makes one of these per wide node.
struct Items {
    Item v[10];
    int n = 0;
    void push_back(const Item& it) { v[n++] = it; }
    Item* begin() { return v; }
    Item* end() { return v + n; }
    const Item* begin() const { return v; }
    const Item* end() const { return v + n; }
    size_t size() const { return static_cast<size_t>(n); }
    bool empty() const { return n == 0; }
    Item& operator[](size_t i) { return v[i]; }
    const Item& operator[](size_t i) const { return v[i]; }
    void erase_at(int i) {
        for (int k = i; k + 1 < n; ++k) v[k] = v[k + 1];
        --n;
    }
};

int slots_of(const Item& it) { return it.node >= 0 || it.wrap ? 1 : (it.count + 2) / 3; }

double area(const Aabb& b) {
    const double dx = double(b.hi.x) - b.lo.x, dy = double(b.hi.y) - b.lo.y, dz = double(b.hi.z) - b.lo.z;
    return dx * dy + dy * dz + dz * dx;
}

struct Collapser {
    const BvhView& b;
    HostCwbvh& out;

    Aabb tris_box(int32_t first, int32_t count) const {
        Aabb box = empty_box();
        for (int32_t i = first; i < first + count; ++i) {
            const PackedTri& t = b.tris[i];
            box = merge(merge(merge(box, t.v0), t.v1), t.v2);
        }
        return box;
    }

    void add_child(Items& items, const BvhNode& n, int k) const {
        const int32_t ref = n.child[k];
        if (!is_leaf_ref(ref)) {
            items.push_back({child_box(n, k), ref, 0, 0, false});
        } else if (leaf_count(ref) > 0) {  // the empty leaf of a one-leaf tree takes no slot
            items.push_back({child_box(n, k), -1, leaf_first(ref), leaf_count(ref), false});
        }
    }

    static int child_slots(const BvhNode& n, int k) {
        const int32_t ref = n.child[k];
        return is_leaf_ref(ref) ? (leaf_count(ref) + 2) / 3 : 1;
    }

    static int total_slots(const Items& items) {
        int s = 0;
        for (const Item& it : items) s += slots_of(it);
        return s;
    }

    // Fills wide node `me` from the binary node's children (or a wrapped leaf).
    void fill(uint32_t me, Items items, int depth) {
        out.depth = std::max(out.depth, depth);
        // Wrap the largest leaves until the children fit.
        while (total_slots(items) > 8) {
            auto it = std::max_element(items.begin(), items.end(),
                                       [](const Item& a, const Item& c) { return slots_of(a) < slots_of(c); });
            it->wrap = true;
        }
        // Open the largest inner children while their children fit.
        for (;;) {
            const int total = total_slots(items);
            int best = -1;
            double best_area = -1;
            for (size_t k = 0; k < items.size(); ++k) {
                if (items[k].node < 0) continue;
                const BvhNode& n = b.nodes[items[k].node];
                if (total - 1 + child_slots(n, 0) + child_slots(n, 1) > 8) continue;
                const double a = area(items[k].box);
                if (a > best_area) {
                    best = static_cast<int>(k);
                    best_area = a;
                }
            }
            if (best < 0) break;
            const BvhNode& n = b.nodes[items[best].node];
            items.erase_at(best);
            add_child(items, n, 0);
            add_child(items, n, 1);
        }
        // One entry per slot: leaves split into runs of at most three triangles.
        Items slots;
        for (const Item& it : items) {
            if (it.node >= 0 || it.wrap) {
                slots.push_back(it);
                continue;
            }
            if (it.count <= 3) {  // the binary tree's box of the leaf
                slots.push_back(it);
                continue;
            }
            for (int32_t f = it.first; f < it.first + it.count; f += 3) {
                const int32_t c = std::min<int32_t>(3, it.first + it.count - f);
                if (slots.n == 8) throw Error("collapse_cwbvh: internal error (slot count)");
                slots.push_back({tris_box(f, c), -1, f, c, false});
            }
        }
        if (slots.empty() || slots.size() > 8) throw Error("collapse_cwbvh: internal error (slot count)");
        // Octant slot assignment: the cost of child i in slot s is its centroid's offset from
        // the node's along the diagonal of octant s (slot s is first for rays whose direction
        // is negative exactly on the axes of s's bits 2, 1, 0 = x, y, z).
        Aabb node_box = empty_box();
        for (const Item& s : slots) node_box = merge(merge(node_box, s.box.lo), s.box.hi);
        const double cx = 0.5 * (double(node_box.lo.x) + node_box.hi.x);
        const double cy = 0.5 * (double(node_box.lo.y) + node_box.hi.y);
        const double cz = 0.5 * (double(node_box.lo.z) + node_box.hi.z);
        double cost[8][8];
        const int count = static_cast<int>(slots.size());
        for (int i = 0; i < count; ++i) {
            const Aabb& bx = slots[i].box;
            const double dx = 0.5 * (double(bx.lo.x) + bx.hi.x) - cx;
            const double dy = 0.5 * (double(bx.lo.y) + bx.hi.y) - cy;
            const double dz = 0.5 * (double(bx.lo.z) + bx.hi.z) - cz;
            for (int s = 0; s < 8; ++s) cost[i][s] = ((s & 4) ? -dx : dx) + ((s & 2) ? -dy : dy) + ((s & 1) ? -dz : dz);
        }
        // Greedy: the cheapest free (child, slot) pair next; ties to the first child, then slot.
        std::array<int, 8> slot_of_child{};
        slot_of_child.fill(-1);
        std::array<int, 8> child_in_slot{};
        child_in_slot.fill(-1);
        for (int round = 0; round < count; ++round) {
            int bi = -1, bs = -1;
            for (int i = 0; i < count; ++i) {
                if (slot_of_child[i] >= 0) continue;
                for (int s = 0; s < 8; ++s)
                    if (child_in_slot[s] < 0 && (bi < 0 || cost[i][s] < cost[bi][bs])) bi = i, bs = s;
            }
            slot_of_child[bi] = bs;
            child_in_slot[bs] = bi;
        }

        CwbvhNode n{};
        n.px = node_box.lo.x;
        n.py = node_box.lo.y;
        n.pz = node_box.lo.z;
        quantize(n, node_box, slots, child_in_slot);
        n.tri_base = static_cast<uint32_t>(out.tris.size());
        uint32_t tri_offset = 0, inner = 0;
        for (int s = 0; s < 8; ++s) {
            const int i = child_in_slot[s];
            if (i < 0) continue;
            const Item& it = slots[i];
            if (it.node >= 0 || it.wrap) {
                n.imask |= static_cast<uint8_t>(1u << s);
                n.meta[s] = static_cast<uint8_t>((1u << 5) | (24u + s));
                ++inner;
            } else {
                n.meta[s] = static_cast<uint8_t>((((1u << it.count) - 1u) << 5) | tri_offset);
                for (int32_t t = it.first; t < it.first + it.count; ++t) out.tris.push_back(b.tris[t]);
                tri_offset += static_cast<uint32_t>(it.count);
            }
        }
        if (tri_offset > 24) throw Error("collapse_cwbvh: internal error (triangle offsets)");
        n.child_base = static_cast<uint32_t>(out.nodes.size());
        out.nodes.resize(out.nodes.size() + inner);
        out.nodes[me] = n;
        uint32_t j = 0;
        for (int s = 0; s < 8; ++s) {
            const int i = child_in_slot[s];
            if (i < 0) continue;
            const Item& it = slots[i];
            if (it.node < 0 && !it.wrap) continue;
            Items kids;
            if (it.wrap) {
                Item leaf = it;
                leaf.wrap = false;
                kids.push_back(leaf);
            } else {
                const BvhNode& bn = b.nodes[it.node];
                add_child(kids, bn, 0);
                add_child(kids, bn, 1);
            }
            fill(n.child_base + j++, kids, depth + 1);
        }
    }

    // Per axis the smallest power-of-two step with which 255 steps from the node's low
    // corner reach every child's high plane; planes round outwards (floor / ceil), checked
    // in double precision, so each quantized box contains its child's box.
    static void quantize(CwbvhNode& n, const Aabb& node_box, const Items& slots,
                         const std::array<int, 8>& child_in_slot) {
        uint8_t* qlo[3] = {n.qlo_x, n.qlo_y, n.qlo_z};
        uint8_t* qhi[3] = {n.qhi_x, n.qhi_y, n.qhi_z};
        uint8_t* ex[3] = {&n.ex, &n.ey, &n.ez};
        for (int a = 0; a < 3; ++a) {
            const double p = get(node_box.lo, a);
            const double extent = double(get(node_box.hi, a)) - p;
            int e = -126;
            if (extent > 0) e = std::max(-126, static_cast<int>(std::ceil(std::log2(extent / 255.0))));
            for (;; ++e) {
                if (e > 127) throw Error("collapse_cwbvh: a node's extent does not fit the quantization");
                const double step = std::ldexp(1.0, e);
                bool ok = true;
                for (int s = 0; s < 8 && ok; ++s) {
                    const int i = child_in_slot[s];
                    if (i < 0) continue;
                    const double lo = std::floor((double(get(slots[i].box.lo, a)) - p) / step);
                    const double hi = std::ceil((double(get(slots[i].box.hi, a)) - p) / step);
                    if (lo < 0 || hi > 255) {
                        ok = false;
                        break;
                    }
                    qlo[a][s] = static_cast<uint8_t>(lo);
                    qhi[a][s] = static_cast<uint8_t>(hi);
                }
                if (ok) break;
            }
            *ex[a] = static_cast<uint8_t>(e + 127);
        }
    }
};

// Bounds of a wide subtree's triangles; checks the structure on the way (see validate_cwbvh).
struct Checker {
    const CwbvhView& w;
    const MeshView& mesh;
    std::vector<uint8_t> node_seen, tri_seen, prim_seen;
    int max_depth = 0;

    static bool same(Vec3 a, Vec3 b) { return a.x == b.x && a.y == b.y && a.z == b.z; }

    [[noreturn]] void fail(uint32_t node, const std::string& what) const {
        throw Error("invalid CWBVH at node " + std::to_string(node) + ": " + what);
    }

    Aabb visit(uint32_t me, int depth) {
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
            Aabb c;
            if (is_inner) {
                if (meta != ((1u << 5) | (24u + s))) fail(me, "inner slot " + std::to_string(s) + " has a wrong meta");
                c = visit(n.child_base + inner++, depth + 1);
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
                    if (prim_seen[pt.prim]++) fail(me, "primitive " + std::to_string(pt.prim) + " appears twice");
                    Vec3 a, b, cc;
                    load_triangle(mesh, static_cast<uint32_t>(pt.prim), a, b, cc);
                    if (!same(a, pt.v0) || !same(b, pt.v1) || !same(cc, pt.v2))
                        fail(me, "triangle " + std::to_string(t) + " differs from its mesh primitive");
                    c = merge(merge(merge(c, pt.v0), pt.v1), pt.v2);
                }
            }
            // The quantized box (exact, in double) must contain the child's contents.
            for (int a = 0; a < 3; ++a) {
                const double step = std::ldexp(1.0, int(ex[a]) - 127);
                const double lo = double(p[a]) + qlo[a][s] * step, hi = double(p[a]) + qhi[a][s] * step;
                if (lo > get(c.lo, a) || hi < get(c.hi, a))
                    fail(me, "slot " + std::to_string(s) + "'s quantized box does not contain its child");
            }
            box = merge(merge(box, c.lo), c.hi);
        }
        return box;
    }
};

template <bool AnyHit>
Hit trace_one(const CwbvhView& w, const Ray& r) {
    return trace_cwbvh<AnyHit>(DirectCwbvhLoader{w.nodes}, DirectTriLoader{w.tris}, r);
}

}  // namespace

HostCwbvh collapse_cwbvh(const BvhView& b) {
    if (b.node_count <= 0) throw Error("collapse_cwbvh: the tree has no nodes");
    HostCwbvh out;
    out.nodes.reserve(static_cast<size_t>(b.node_count) / 3 + 1);
    out.tris.reserve(static_cast<size_t>(b.tri_count));
    out.nodes.resize(1);
    Collapser c{b, out};
    Items root;
    c.add_child(root, b.nodes[0], 0);
    c.add_child(root, b.nodes[0], 1);
    if (root.empty()) throw Error("collapse_cwbvh: the tree has no triangles");
    c.fill(0, root, 1);
    return out;
}

void attach_cwbvh(HostBvh& bvh) { bvh.wide = collapse_cwbvh(bvh.view()); }

void validate_cwbvh(const CwbvhView& w, const MeshView& mesh) {
    if (w.node_count <= 0 || !w.nodes) throw Error("invalid CWBVH: no nodes");
    if (w.tri_count != mesh.triangle_count)
        throw Error("invalid CWBVH: " + std::to_string(w.tri_count) + " triangles for a mesh of " +
                    std::to_string(mesh.triangle_count));
    Checker c{w, mesh, std::vector<uint8_t>(w.node_count), std::vector<uint8_t>(w.tri_count),
              std::vector<uint8_t>(mesh.triangle_count)};
    c.visit(0, 1);
    for (int32_t i = 0; i < w.node_count; ++i)
        if (!c.node_seen[i]) throw Error("invalid CWBVH: node " + std::to_string(i) + " is unreachable");
    for (int32_t i = 0; i < w.tri_count; ++i)
        if (!c.tri_seen[i]) throw Error("invalid CWBVH: triangle " + std::to_string(i) + " is in no leaf");
    if (c.max_depth != w.depth)
        throw Error("invalid CWBVH: depth " + std::to_string(w.depth) + " recorded, " + std::to_string(c.max_depth) +
                    " found");
}

void trace_cpu_cwbvh(const CwbvhView& w, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    if (w.node_count <= 0 || !w.nodes) throw Error("trace_cpu_cwbvh: no 8-wide tree (attach_cwbvh)");
    if (w.depth > traversal_stack_size + 1)
        throw Error("CWBVH depth " + std::to_string(w.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    cpu::for_each_index(
        n, [&](int64_t i) { hits[i] = any_hit ? trace_one<true>(w, rays[i]) : trace_one<false>(w, rays[i]); }, 256);
}

}  // namespace grove
