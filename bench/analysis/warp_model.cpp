// grove_warp_model: what a warp of 32 rays costs each traversal shape, counted on the CPU.
//
// Records every ray's steps (node visits, triangles tested, backtracking loads) with the core
// bodies, then replays warps of 32 lanes under a SIMT cost model: a warp pays for a code block
// whenever any of its lanes runs it, the most expensive lane setting the price. It compares
//   - the box and triangle tests per primary ray of the stack traversal and the threaded
//     trees' walk (stackless_hachisuka);
//   - per-ray traversal with a warp-packet traversal (one shared stack, a child entered when any
//     lane hits it), on 32x1 rows and 8x4 tiles of primary rays;
//   - the stack traversal, Afra's bitstack traversal (flag caches of 2, 3, 4 entries) and Binder
//     & Keller's (4 entries, a key-table probe instead of the climb), each as a step loop (leaves tested at the node that finds them) and in Aila & Laine's
//     while-while shape (inner nodes until every lane has leaves, then the leaves).
// A model, not a measurement: it predicts ratios between shapes, for choosing what to run on a
// GPU. Costs per unit: node visit 1, triangle --tri-cost, backtrack 0.5 (stack pop 0.3), node
// load while climbing (or table probe) 0.6. It prices loads, not their latency: a climb's loads
// depend on each other, a probe is one.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <functional>
#include <string>
#include <type_traits>
#include <vector>

#include "grove/grove.hpp"
#include "src/core/bvh4.hpp"
#include "src/core/mtbvh.hpp"
#include "src/core/packet.hpp"
#include "src/core/stackless_afra.hpp"
#include "src/core/stackless_binder.hpp"

using namespace grove;

namespace {

struct Step {
    int tris = 0;        // triangles of the hit leaves tested at this visit
    bool back = false;   // nothing entered: a pop (stack) or a backtrack (Afra) follows
    bool pop = false;    // that is a stack pop
    int back_loads = 0;  // loads of that backtrack (Afra's climbs, Binder's table probes)
};
using Steps = std::vector<Step>;

struct CountingLoader {
    const BvhNode* nodes;
    int* loads;
    BvhNode operator()(int32_t i) const {
        ++*loads;
        return nodes[i];
    }
};

// A ray's node loads and triangle tests through the 4-wide tree (trace_bvh4_ww, aila_bvh4_ww's body).
struct CountingBvh4Loader {
    const Bvh4Node* nodes;
    int* loads;
    const Bvh4Node& operator()(int32_t i) const {
        ++*loads;
        return nodes[i];
    }
};
struct CountingTriLoader {
    const PackedTri* tris;
    int* loads;
    void operator()(int32_t i, Vec3& v0, Vec3& v1, Vec3& v2, int32_t& prim) const {
        ++*loads;
        DirectTriLoader{tris}(i, v0, v1, v2, prim);
    }
};
void count_bvh4(const HostBvh4& q, const HostBvh& b, const Ray& ray, int& node_loads, int& tri_tests) {
    trace_bvh4_ww<false>(CountingBvh4Loader{q.nodes.data(), &node_loads}, CountingTriLoader{b.tris.data(), &tri_tests},
                         ray);
}

// A ray's box tests (entries loaded) and triangle tests through the threaded trees
// (trace_stackless_hachisuka, the stackless_hachisuka kernels' body).
struct CountingMtbvhLoader {
    const MtbvhNode* nodes;
    int* loads;
    MtbvhNode operator()(int32_t i) const {
        ++*loads;
        return nodes[i];
    }
};
void count_mtbvh(const HostMtbvh& t, const HostBvh& b, const Ray& ray, int& box_tests, int& tri_tests) {
    trace_stackless_hachisuka<false>(CountingMtbvhLoader{t.nodes.data(), &box_tests}, t.entry_count,
                                     CountingTriLoader{b.tris.data(), &tri_tests}, ray);
}

Steps record_stack(const HostBvh& b, const Ray& ray, int* node_loads = nullptr, int* tri_tests = nullptr) {
    Steps out;
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    const DirectTriLoader lt{b.tris.data()};
    std::vector<int32_t> stack;
    int32_t cur = 0;
    for (;;) {
        const BvhNode& n = b.nodes[cur];
        if (node_loads) ++*node_loads;
        float t0, t1;
        const int m = test_children_scalar(n, bpre, ray.tmin, hit.t, t0, t1);
        Step st;
        int32_t next[2];
        int k = 0;
        const bool first0 = m == 1 || (m == 3 && t0 <= t1);
        const int32_t a = first0 ? n.child[0] : n.child[1], c = first0 ? n.child[1] : n.child[0];
        for (int s = 0; s < 2; ++s) {
            const int32_t r = s ? c : a;
            if (!(s ? m == 3 : m != 0)) continue;
            if (is_leaf_ref(r)) {
                st.tris += leaf_count(r);
                intersect_leaf<false>(r, lt, ray, tpre, hit);
            } else {
                next[k++] = r;
            }
        }
        bool done = false;
        if (k == 2) {
            stack.push_back(next[1]);
            cur = next[0];
        } else if (k == 1) {
            cur = next[0];
        } else {
            st.back = st.pop = true;
            if (stack.empty())
                done = true;
            else {
                cur = stack.back();
                stack.pop_back();
            }
        }
        if (tri_tests) *tri_tests += st.tris;
        out.push_back(st);
        if (done) return out;
    }
}

template <int Cached>
Steps record_afra(const HostBvh& b, const Ray& ray) {
    Steps out;
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    AfraCursor<BitStack128, Cached> c;
    int loads = 0;
    const CountingLoader ln{b.nodes.data(), &loads};
    const DirectTriLoader lt{b.tris.data()};
    for (;;) {
        int32_t l0, l1, up;
        const bool entered = afra_visit(c, ln, bpre, ray.tmin, hit.t, l0, l1, up);
        Step st;
        st.back = !entered;
        if (l0 < 0) {
            st.tris += leaf_count(l0);
            intersect_leaf<false>(l0, lt, ray, tpre, hit);
        }
        if (l1 < 0) {
            st.tris += leaf_count(l1);
            intersect_leaf<false>(l1, lt, ray, tpre, hit);
        }
        bool done = false;
        if (!entered) {
            const int before = loads;
            done = !afra_backtrack<false>(c, ln, bpre, ray.tmin, hit.t, up);
            st.back_loads = loads - before;
        }
        out.push_back(st);
        if (done) return out;
    }
}

// Binder & Keller's variant: a backtrack past the flag cache reads the key table, not parents.
template <int Cached>
Steps record_binder(const HostBvh& b, const BacktrackKeys& keys, const Ray& ray) {
    Steps out;
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    BinderCursor<Cached> c;
    const DirectNodeLoader ln{b.nodes.data()};
    const DirectTriLoader lt{b.tris.data()};
    for (;;) {
        int32_t l0, l1;
        const bool entered = binder_visit(c, ln, bpre, ray.tmin, hit.t, l0, l1);
        Step st;
        st.back = !entered;
        for (const int32_t l : {l0, l1})
            if (l < 0) {
                st.tris += leaf_count(l);
                intersect_leaf<false>(l, lt, ray, tpre, hit);
            }
        bool done = false;
        if (!entered) done = !binder_backtrack<false>(c, keys, hit.t, &st.back_loads);
        out.push_back(st);
        if (done) return out;
    }
}

// The same state in Aila & Laine's step (stackless_binder_aila): leaves are path nodes, so a
// step that enters a leaf carries that leaf's triangles and the backtrack after it (and any
// leaves that backtrack reaches); a table backtrack costs its probes (a slot holds the children).
template <int Cached>
Steps record_binder_aila(const HostBvh& b, const BacktrackKeys& keys, const Ray& ray) {
    Steps out;
    const RayBoxPre bpre = make_ray_box_pre(ray);
    const RayTriPre tpre = make_ray_tri_pre(ray);
    Hit hit = miss_hit(ray);
    BinderRefCursor<Cached> c;
    const DirectNodeLoader ln{b.nodes.data()};
    const DirectTriLoader lt{b.tris.data()};
    auto backtrack = [&](Step& st) {
        int probes = 0;
        binder_aila_backtrack<false>(c, keys, hit.t, &probes);
        st.back = true;
        st.back_loads += probes;
    };
    while (c.node != done_ref) {
        Step st;
        if (!binder_aila_step(c, ln, bpre, ray.tmin, hit.t)) backtrack(st);
        while (c.node < 0) {
            st.tris += leaf_count(c.node);
            intersect_leaf<false>(c.node, lt, ray, tpre, hit);
            backtrack(st);
        }
        out.push_back(st);
    }
    return out;
}

struct Costs {
    double visit = 1.0, tri = 1.5, back = 0.5, pop = 0.3, climb = 0.6;
    double line = 0.0;  // per distinct node of a warp's load (stream section only)
    double backtrack(const Step& s) const { return (s.pop ? pop : back) + s.back_loads * climb; }
};

// Step loop: every live lane runs one step per warp iteration.
double cost_step_loop(const std::vector<Steps>& lanes, const Costs& k) {
    std::vector<size_t> at(lanes.size(), 0);
    double cost = 0;
    for (;;) {
        bool live = false;
        int tris = 0;
        double back = 0;
        for (size_t i = 0; i < lanes.size(); ++i) {
            if (at[i] >= lanes[i].size()) continue;
            live = true;
            const Step& s = lanes[i][at[i]++];
            tris = std::max(tris, s.tris);
            if (s.back) back = std::max(back, k.backtrack(s));
        }
        if (!live) return cost;
        cost += k.visit + tris * k.tri + back;
    }
}

// While-while: visits (each with the backtrack after it) until every live lane holds leaves,
// then one leaf phase priced by the lane with the most triangles. `iters` / `back_iters` (if
// given) count the inner iterations and those in which some lane backtracks: a branch that any
// lane takes costs the whole warp.
double cost_while_while(const std::vector<Steps>& lanes, const Costs& k, int64_t* iters = nullptr,
                        int64_t* back_iters = nullptr) {
    std::vector<size_t> at(lanes.size(), 0);
    std::vector<int> pending(lanes.size(), 0);
    double cost = 0;
    for (;;) {
        bool live = false;
        for (size_t i = 0; i < lanes.size(); ++i) live |= at[i] < lanes[i].size();
        if (!live) return cost;
        for (;;) {
            bool inner = false;
            double back = 0;
            for (size_t i = 0; i < lanes.size(); ++i) {
                if (pending[i] || at[i] >= lanes[i].size()) continue;
                inner = true;
                const Step& s = lanes[i][at[i]++];
                if (s.back) back = std::max(back, k.backtrack(s));
                pending[i] = s.tris;
            }
            if (!inner) break;
            cost += k.visit + back;
            if (iters) ++*iters;
            if (back_iters && back > 0) ++*back_iters;
        }
        int tris = 0;
        for (int& p : pending) {
            tris = std::max(tris, p);
            p = 0;
        }
        cost += tris * k.tri;
    }
}

double lane_work(const Steps& s, const Costs& k) {
    double w = 0;
    for (const Step& x : s) w += k.visit + x.tris * k.tri + (x.back ? k.backtrack(x) : 0.0);
    return w;
}

// Warp-packet traversal (src/core/packet.hpp, the GPU's gunther_packet or, with keys,
// stackless_binder_packet, run on the host): the packet's node visits and triangle rounds (each
// a triangle that the packet's rays test together).
void packet(const HostBvh& b, const HostBacktrackKeys* keys, const std::vector<Ray>& rays, int& visits,
            int& tri_rounds) {
    int tri_loads = 0;
    const CountingLoader ln{b.nodes.data(), &visits};
    const CountingTriLoader lt{b.tris.data(), &tri_loads};
    std::vector<Hit> hits(rays.size());
    const BacktrackKeys k = keys ? keys->view() : BacktrackKeys{};
    trace_host_packet<false>(keys ? &k : nullptr, ln, lt, rays.data(), hits.data(), static_cast<int>(rays.size()));
    tri_rounds += tri_loads / static_cast<int>(rays.size());  // closest hit: every lane tests each one
}


// ---- Warps over a stream of rays: speculation and dynamic fetch ----
// Lanes that run the kernels' own control flow in lock step, with the hit distance each lane
// has at each step (speculation culls with a stale one). A warp iteration of the inner loop
// costs a visit plus the dearest backtrack among the lanes that stepped; a leaf phase the lane
// with the most triangles; a refill `refill`.

// Aila & Laine's stack lane: `node` the next node (inner >= 0, a leaf ref < 0, or done),
// `leaf` a postponed leaf (speculative kernels).
struct StackLane {
    static constexpr int32_t done = 0x7fffffff;
    const HostBvh* b = nullptr;
    Ray ray{};
    RayBoxPre bpre{};
    RayTriPre tpre{};
    Hit hit{};
    int32_t node = done, leaf = 0;
    std::vector<int32_t> stack;
    void init(const HostBvh& t, const Ray& r) {
        b = &t, ray = r, bpre = make_ray_box_pre(r), tpre = make_ray_tri_pre(r), hit = miss_hit(r);
        node = 0, leaf = 0;
        stack.clear();
    }
    bool inner() const { return node >= 0 && node != done; }
    int32_t pop() {
        if (stack.empty()) return done;
        const int32_t r = stack.back();
        stack.pop_back();
        return r;
    }
    bool searching(bool spec) const { return inner() && (!spec || leaf >= 0); }
    // One inner step (aila's inner_step, then the speculative postponing); the backtrack cost.
    double step(bool spec, const Costs& k, int32_t& visited) {
        if (!inner()) return -1;
        visited = node;
        const BvhNode& n = b->nodes[node];
        float t0, t1;
        const int m = test_children_scalar(n, bpre, ray.tmin, hit.t, t0, t1);
        double back = 0;
        if (m == 0) {
            node = pop();
            back = k.pop;
        } else {
            const bool near1 = m == 2 || (m == 3 && t1 < t0);
            if (m == 3) stack.push_back(near1 ? n.child[0] : n.child[1]);
            node = near1 ? n.child[1] : n.child[0];
        }
        if (spec && node < 0 && leaf >= 0) {
            leaf = node;
            node = pop();
        }
        return back;
    }
    int test(int32_t ref) {
        intersect_leaf<false>(ref, DirectTriLoader{b->tris.data()}, ray, tpre, hit);
        return leaf_count(ref);
    }
    // The leaf phase; the triangles tested. finished: nothing is left.
    int leaves(bool spec, bool& finished) {
        int tris = 0;
        if (spec) {
            while (leaf < 0) {
                tris += test(leaf);
                leaf = node;
                if (node < 0) node = pop();
            }
        } else {
            while (node < 0) {
                tris += test(node);
                node = pop();
            }
        }
        finished = node == done && leaf >= 0;
        return tris;
    }
};

// Binder & Keller's lane: the core's BinderSpecLane; without speculation a lane holding leaves
// waits (binder_ww_round).
struct BinderLane {
    const HostBvh* b = nullptr;
    BacktrackKeys keys{};
    Ray ray{};
    RayBoxPre bpre{};
    RayTriPre tpre{};
    Hit hit{};
    BinderSpecLane<4> s;
    void init(const HostBvh& t, const Ray& r) {
        b = &t, ray = r, bpre = make_ray_box_pre(r), tpre = make_ray_tri_pre(r), hit = miss_hit(r);
        s = BinderSpecLane<4>{};
    }
    bool searching(bool) const { return binder_sp_searching(s); }
    double step(bool spec, const Costs& k, int32_t& visited) {
        if (!s.walking || (spec ? s.b0 < 0 : s.a0 < 0)) return -1;
        const bool backs = !s.entered;
        int loads = 0;
        binder_sp_step<false>(s, keys, DirectNodeLoader{b->nodes.data()}, bpre, ray.tmin, hit.t, &loads);
        visited = s.walking ? s.c.node : -1;  // the node visited (after the backtrack), roughly
        return backs ? k.back + loads * k.climb : 0.0;
    }
    int leaves(bool, bool& finished) {
        int tris = 0;
        for (const int32_t l : {s.a0, s.a1, s.b0, s.b1})
            if (l < 0) tris += leaf_count(l);
        finished = !binder_sp_leaves<false>(s, DirectTriLoader{b->tris.data()}, ray, tpre, hit);
        return tris;
    }
};

// One warp through rays[0, n): lanes refill when fewer than `threshold` hold a ray (1: a new
// batch of 32 once all are done, as a kernel without dynamic fetch). Returns the cost.
template <class Lane>
double cost_stream(const HostBvh& b, const BacktrackKeys& keys, const Ray* rays, size_t n, bool spec,
                   int threshold, const Costs& k, double refill) {
    std::vector<Lane> lane(32);
    std::vector<bool> busy(32, false);
    if constexpr (std::is_same_v<Lane, BinderLane>)
        for (Lane& l : lane) l.keys = keys;
    size_t next = 0;
    double cost = 0;
    for (;;) {
        int live = 0;
        for (bool x : busy) live += x;
        if (live < threshold && next < n) {
            for (int i = 0; i < 32 && next < n; ++i)
                if (!busy[i]) {
                    lane[i].init(b, rays[next++]);
                    busy[i] = true;
                }
            cost += refill;
        }
        live = 0;
        for (bool x : busy) live += x;
        if (live == 0) return cost;
        for (;;) {
            double back = -1;
            int32_t seen[32];
            int distinct = 0;
            for (int i = 0; i < 32; ++i) {
                if (!busy[i]) continue;
                int32_t v = -1;
                back = std::max(back, lane[i].step(spec, k, v));
                if (v >= 0 && std::find(seen, seen + distinct, v) == seen + distinct) seen[distinct++] = v;
            }
            // A load instruction costs more the more distinct nodes (cache lines) its lanes read.
            if (back >= 0) cost += k.visit + back + k.line * distinct;
            bool searching = false;
            for (int i = 0; i < 32; ++i) searching = searching || (busy[i] && lane[i].searching(spec));
            if (!searching) break;
        }
        int tris = 0;
        for (int i = 0; i < 32; ++i) {
            if (!busy[i]) continue;
            bool finished = false;
            tris = std::max(tris, lane[i].leaves(spec, finished));
            if (finished) busy[i] = false;
        }
        cost += tris * k.tri;
    }
}

// One warp of 32 rays through the while-while stack kernel where, at each outer iteration,
// lanes whose ray is done take the next stack entry of a busy lane (as aila_ww_steal): its ray,
// its subtree, its current t (share_t: each ray's lanes then cull at their least t at every
// outer iteration, as aila_ww_steal). Returns the SIMT cost, which on the GPU overprices the
// long warps (docs/results/README.md, "aila_ww_steal").
double cost_ww_steal(const HostBvh& b, const Ray* rays, bool share_t, const Costs& k, double steal_cost) {
    std::vector<StackLane> lane(32);
    std::vector<int> owner(32);
    for (int i = 0; i < 32; ++i) lane[i].init(b, rays[i]), owner[i] = i;
    double cost = 0;
    const auto busy = [&](int i) { return lane[i].node != StackLane::done; };
    for (;;) {
        int idle[32], donors[32], ni = 0, nd = 0;
        for (int i = 0; i < 32; ++i) (busy(i) ? (lane[i].stack.empty() ? 0 : (donors[nd++] = i)) : (idle[ni++] = i));
        if (ni == 32) return cost;
        if (share_t) {
            // Each ray's t is the least of its lanes'.
            float t[32];
            for (int i = 0; i < 32; ++i) t[i] = lane[i].hit.t;
            for (int i = 0; i < 32; ++i) t[owner[i]] = std::min(t[owner[i]], lane[i].hit.t);
            for (int i = 0; i < 32; ++i) lane[i].hit.t = std::min(lane[i].hit.t, t[owner[i]]);
        }
        const int m = std::min(ni, nd);
        for (int j = 0; j < m; ++j) {
            StackLane& d = lane[donors[j]];
            StackLane& h = lane[idle[j]];
            const float t = d.hit.t;
            h.init(b, d.ray);
            h.hit.t = t;
            h.node = d.stack.back();
            d.stack.pop_back();
            owner[idle[j]] = owner[donors[j]];
        }
        if (m) cost += steal_cost;
        for (;;) {
            double back = -1;
            for (int i = 0; i < 32; ++i) {
                int32_t v = -1;
                if (busy(i)) back = std::max(back, lane[i].step(false, k, v));
            }
            if (back >= 0) cost += k.visit + back;
            bool searching = false;
            for (int i = 0; i < 32; ++i) searching = searching || lane[i].searching(false);
            if (!searching) break;
        }
        int tris = 0;
        for (int i = 0; i < 32; ++i) {
            if (!busy(i)) continue;
            bool finished = false;
            tris = std::max(tris, lane[i].leaves(false, finished));
        }
        cost += tris * k.tri;
    }
}
}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"grove_warp_model: a SIMT cost model of traversal shapes per warp of 32 rays (CPU)"};
    std::string scene = "conference", builder = "sah";
    int leaf = 4, view = 0, width = 1024, height = 768, every = 9, spp = 4;
    Costs costs;
    app.add_option("scene", scene, "standard scene, file or generator spec");
    app.add_option("--builder", builder, "lbvh or sah");
    app.add_option("--leaf-size", leaf, "largest leaf");
    BuildConfig defaults;
    float sbvh_alpha = defaults.sbvh_alpha, sbvh_budget = defaults.sbvh_budget;
    app.add_option("--sbvh-alpha", sbvh_alpha, "SBVH: the spatial-split overlap threshold");
    app.add_option("--sbvh-budget", sbvh_budget, "SBVH: the reference budget");
    app.add_option("--view", view, "camera view");
    app.add_option("--width", width);
    app.add_option("--height", height);
    app.add_option("--every", every, "model one warp in this many");
    app.add_option("--spp", spp, "diffuse rays per primary hit");
    app.add_option("--tri-cost", costs.tri, "cost of a triangle test against a node visit");
    int slices = 48, slice_rays = 4096;
    double refill = 2.0;
    app.add_option("--slices", slices, "stream section: slices of consecutive rays per ray type (0: skip)");
    app.add_option("--slice-rays", slice_rays, "rays per slice");
    app.add_option("--refill-cost", refill, "cost of a dynamic-fetch refill against a node visit");
    app.add_option("--line-cost", costs.line, "stream section: cost per distinct node among a warp's loads");
    std::string order = "rows";
    app.add_option("--order", order,
                   "ray order of the SIMT section: rows (as generated), tiles (primary rays in 8x4 "
                   "pixel tiles, secondary rays after them) or sorted (grove::sort_rays)")
        ->check(CLI::IsMember({"rows", "tiles", "sorted"}));
    int hot = 0;
    app.add_option("--hot", hot,
                   "also list the N primary-ray warps of the chosen order that the while-while stack "
                   "kernel takes longest over (every warp; compare the GPU's warp clocks, wclk)");
    std::string hot_dump;
    app.add_option("--hot-dump", hot_dump,
                   "with --hot: every warp's costs to this file (batch, ww, steal, steal with shared t, slowest lane)");
    CLI11_PARSE(app, argc, argv);
    try {
        const Scene s = load_scene(scene);
        BuildConfig cfg;
        cfg.builder = parse_builder(builder);
        cfg.max_leaf_size = leaf;
        cfg.sbvh_alpha = sbvh_alpha;
        cfg.sbvh_budget = sbvh_budget;
        const HostBvh b = build_bvh_cpu(s.mesh.view(), cfg);
        const HostBacktrackKeys keys = build_backtrack_keys(b.view());
        if (view < 0 || view >= static_cast<int>(s.views.size())) throw Error("no view " + std::to_string(view));
        const std::vector<Ray> primary =
            generate_primary_rays(make_camera(s.views[view], width, height, s.near_t, s.far_t));
        std::printf("%s (%s tree, leaves of up to %d), view %d, %dx%d; one warp in %d\n\n", s.name.c_str(),
                    builder.c_str(), leaf, view, width, height, every);

        {  // Box tests per ray: the stack traversal tests two a node, the threaded walk one an entry.
            const HostMtbvh t = thread_mtbvh(b.view());
            double stack_boxes = 0, stack_tris = 0, mt_boxes = 0, mt_tris = 0;
            for (const Ray& r : primary) {
                int nl = 0, tt = 0, mb = 0, mtt = 0;
                record_stack(b, r, &nl, &tt);
                count_mtbvh(t, b, r, mb, mtt);
                stack_boxes += 2.0 * nl, stack_tris += tt, mt_boxes += mb, mt_tris += mtt;
            }
            const double n = static_cast<double>(primary.size());
            std::printf("Primary rays, per ray: box / triangle tests, stack %.1f / %.1f, threaded trees "
                        "(stackless_hachisuka) %.1f / %.1f\n\n",
                        stack_boxes / n, stack_tris / n, mt_boxes / n, mt_tris / n);
        }
        std::printf("Primary rays, per warp: per-ray traversal against a warp packet\n");
        std::printf("%-10s %20s %20s %20s %20s\n", "warp", "mean lane nodes/tris", "slowest lane",
                    "packet visits/rounds", "stackless packet");
        for (const bool tiles : {false, true}) {
            const int tw = tiles ? 8 : 32, th = tiles ? 4 : 1;
            double mean_n = 0, mean_t = 0, max_n = 0, max_t = 0, pk_n = 0, pk_t = 0, pb_n = 0, pb_t = 0;
            int warps = 0;
            for (int y = 0; y + th <= height; y += th)
                for (int x = 0; x + tw <= width; x += tw) {
                    if ((x / tw + y / th) % every) continue;
                    std::vector<Ray> w;
                    for (int k = 0; k < 32; ++k)
                        w.push_back(primary[static_cast<size_t>(y + k / tw) * width + x + k % tw]);
                    int mn = 0, mt = 0;
                    for (const Ray& r : w) {
                        int nl = 0, tt = 0;
                        record_stack(b, r, &nl, &tt);
                        mean_n += nl / 32.0;
                        mean_t += tt / 32.0;
                        mn = std::max(mn, nl);
                        mt = std::max(mt, tt);
                    }
                    int pv = 0, pr = 0, bv = 0, br = 0;
                    packet(b, nullptr, w, pv, pr);
                    packet(b, &keys, w, bv, br);
                    pb_n += bv;
                    pb_t += br;
                    max_n += mn;
                    max_t += mt;
                    pk_n += pv;
                    pk_t += pr;
                    ++warps;
                }
            std::printf("%-10s %9.1f / %-9.1f %9.1f / %-9.1f %9.1f / %-9.1f %9.1f / %-9.1f\n",
                        tiles ? "8x4 tile" : "32x1 row", mean_n / warps, mean_t / warps, max_n / warps, max_t / warps,
                        pk_n / warps, pk_t / warps, pb_n / warps, pb_t / warps);
        }

        std::vector<Hit> ph(primary.size());
        trace_cpu(b.view(), primary.data(), ph.data(), static_cast<int64_t>(ph.size()), false);
        SecondaryParams sp = secondary_params(s, RayType::diffuse, static_cast<uint32_t>(view));
        sp.samples = spp;
        std::vector<Ray> diffuse = generate_secondary_rays(s.mesh.view(), primary, ph, sp);
        std::vector<Ray> ordered = primary;
        if (order == "tiles") {
            // Pixel order of 8x4 tiles, and the secondary rays of the tiled primary hits.
            std::vector<Ray> t;
            std::vector<Hit> th;
            for (int y = 0; y + 4 <= height; y += 4)
                for (int x = 0; x + 8 <= width; x += 8)
                    for (int k = 0; k < 32; ++k) {
                        const size_t i = static_cast<size_t>(y + k / 8) * width + x + k % 8;
                        t.push_back(primary[i]);
                        th.push_back(ph[i]);
                    }
            ordered = t;
            diffuse = generate_secondary_rays(s.mesh.view(), t, th, sp);
        } else if (order == "sorted") {
            const Aabb box = mesh_bounds(s.mesh.view());
            std::vector<int32_t> idx(primary.size());
            sort_rays(primary.data(), static_cast<int64_t>(primary.size()), box, ordered.data(), idx.data());
            std::vector<Ray> d(diffuse.size());
            idx.resize(diffuse.size());
            sort_rays(diffuse.data(), static_cast<int64_t>(diffuse.size()), box, d.data(), idx.data());
            diffuse = d;
        }
        if (hot > 0) {
            // Every warp of the primary rays in launch order: the long ones set a launch's makespan.
            struct Warp {
                size_t batch;
                double cost;
                int max_nodes, max_tris;
                double mean_nodes;
                double steal = 0, steal_shared = 0;
                double max_lane = 0;  // the slowest lane's own work (lane_work)
                int max_chain = 0, max_chain4 = 0;  // the longest lane's node loads + triangle tests: binary, 4-wide
            };
            const HostBvh4 q = collapse_bvh4(b.view());
            std::vector<Warp> ws;
            for (size_t base = 0; base + 32 <= ordered.size(); base += 32) {
                std::vector<Steps> lanes;
                Warp w{base / 32, 0, 0, 0, 0, 0, 0};
                for (int i = 0; i < 32; ++i) {
                    int nl = 0, tt = 0;
                    lanes.push_back(record_stack(b, ordered[base + i], &nl, &tt));
                    w.max_lane = std::max(w.max_lane, lane_work(lanes.back(), costs));
                    w.max_nodes = std::max(w.max_nodes, nl);
                    w.max_tris = std::max(w.max_tris, tt);
                    w.mean_nodes += nl / 32.0;
                    w.max_chain = std::max(w.max_chain, nl + tt);
                    int n4 = 0, t4 = 0;
                    count_bvh4(q, b, ordered[base + i], n4, t4);
                    w.max_chain4 = std::max(w.max_chain4, n4 + t4);
                }
                w.cost = cost_while_while(lanes, costs);
                w.steal = cost_ww_steal(b, &ordered[base], false, costs, 2.0);
                w.steal_shared = cost_ww_steal(b, &ordered[base], true, costs, 2.0);
                ws.push_back(w);
            }
            double sum[3] = {0, 0, 0}, top[3] = {0, 0, 0};
            for (const Warp& w : ws) {
                sum[0] += w.cost, sum[1] += w.steal, sum[2] += w.steal_shared;
                top[0] = std::max(top[0], w.cost), top[1] = std::max(top[1], w.steal);
                top[2] = std::max(top[2], w.steal_shared);
            }
            std::printf(
                "\nIdle lanes taking busy lanes' next stack entries (aila_ww_steal, steal cost 2): mean warp %.1f -> "
                "%.1f "
                "(t frozen) / %.1f (t shared); longest warp %.1f -> %.1f / %.1f\n",
                sum[0] / ws.size(), sum[1] / ws.size(), sum[2] / ws.size(), top[0], top[1], top[2]);
            if (!hot_dump.empty()) {  // batch, cost, steal (t frozen), steal (t shared), slowest lane per warp
                FILE* f = std::fopen(hot_dump.c_str(), "w");
                if (!f) throw Error("--hot-dump: cannot write " + hot_dump);
                for (const Warp& w : ws)
                    std::fprintf(f, "%zu %.2f %.2f %.2f %.2f\n", w.batch, w.cost, w.steal, w.steal_shared, w.max_lane);
                if (std::fclose(f) != 0) throw Error("--hot-dump: cannot write " + hot_dump);
            }
            std::vector<double> c;
            for (const Warp& w : ws) c.push_back(w.cost);
            std::sort(c.begin(), c.end());
            const auto pct = [&](double q) { return c[std::min(c.size() - 1, static_cast<size_t>(q * c.size()))]; };
            std::printf("\nPrimary warps (%s), while-while stack cost: median %.1f, p90 %.1f, p99 %.1f, max %.1f\n",
                        order.c_str(), pct(0.5), pct(0.9), pct(0.99), c.back());
            std::sort(ws.begin(), ws.end(), [](const Warp& a, const Warp& b) { return a.cost > b.cost; });
            std::printf("%8s %10s %10s %10s %10s %10s %10s %10s %10s %10s\n", "batch", "pixel", "cost", "max nodes",
                        "max tris", "mean nodes", "steal", "shared t", "chain", "chain 4w");
            for (int k = 0; k < hot && k < static_cast<int>(ws.size()); ++k) {
                const Warp& w = ws[k];
                const size_t r0 = w.batch * 32;  // the batch's first ray, as a pixel
                int px, py;
                if (order == "tiles") {
                    const int tiles_x = width / 8;
                    px = static_cast<int>(w.batch % tiles_x) * 8;
                    py = static_cast<int>(w.batch / tiles_x) * 4;
                } else {
                    px = static_cast<int>(r0 % width);
                    py = static_cast<int>(r0 / width);
                }
                char at[32];
                std::snprintf(at, sizeof at, "%d,%d", px, py);
                if (order == "sorted") std::snprintf(at, sizeof at, "-");  // sorted rays are no pixel block
                std::printf("%8zu %10s %10.1f %10d %10d %10.1f %10.1f %10.1f %10d %10d\n", w.batch, at, w.cost,
                            w.max_nodes, w.max_tris, w.mean_nodes, w.steal, w.steal_shared, w.max_chain, w.max_chain4);
            }
            double chain = 0, chain4 = 0;
            for (const Warp& w : ws) chain += w.max_chain, chain4 += w.max_chain4;
            std::printf(
                "chain: the warp's longest lane's node loads + triangle tests (dependent loads), binary tree and "
                "its 4-wide collapse (aila_bvh4_ww); mean over warps %.1f / %.1f\n",
                chain / ws.size(), chain4 / ws.size());
        }

        std::printf(
            "\nSIMT cost per warp (32 consecutive rays), closest hit; speed against the stack's while-while\n"
            "shape (aila_while_while), and the while-while shape's SIMT efficiency (mean lane work / cost)\n");
        std::printf("%-8s %-22s %10s %11s %10s %10s %10s %10s\n", "rays", "traversal", "step loop", "while-while",
                    "speed step", "speed ww", "efficiency", "back ww");
        for (const bool diff : {false, true}) {
            const std::vector<Ray>& rays = diff ? diffuse : ordered;
            struct Shape {
                const char* name;
                std::function<Steps(const HostBvh&, const Ray&)> rec;
            };
            const BacktrackKeys kv = keys.view();
            const Shape shapes[] = {
                {"stack", [](const HostBvh& t, const Ray& r) { return record_stack(t, r); }},
                {"afra, 2-entry cache", record_afra<2>},
                {"afra, 3-entry cache", record_afra<3>},
                {"afra, 4-entry cache", record_afra<4>},
                {"binder, 4-entry cache", [kv](const HostBvh& t, const Ray& r) { return record_binder<4>(t, kv, r); }},
                {"binder_aila, 3 entries",
                 [kv](const HostBvh& t, const Ray& r) { return record_binder_aila<binder_aila_cached>(t, kv, r); }}};
            double stack_ww = 0;
            for (const Shape& sh : shapes) {
                double step = 0, ww = 0, work = 0;
                int warps = 0;
                int64_t iters = 0, back_iters = 0;
                for (size_t base = 0; base + 32 <= rays.size(); base += 32 * static_cast<size_t>(every)) {
                    std::vector<Steps> lanes;
                    for (int i = 0; i < 32; ++i) {
                        lanes.push_back(sh.rec(b, rays[base + i]));
                        work += lane_work(lanes.back(), costs) / 32.0;
                    }
                    step += cost_step_loop(lanes, costs);
                    ww += cost_while_while(lanes, costs, &iters, &back_iters);
                    ++warps;
                }
                if (&sh == &shapes[0]) stack_ww = ww;
                std::printf("%-8s %-22s %10.1f %11.1f %10.2f %10.2f %10.2f %10.2f\n", diff ? "diffuse" : "primary",
                            sh.name, step / warps, ww / warps, stack_ww / step, stack_ww / ww, work / ww,
                            iters ? static_cast<double>(back_iters) / iters : 0.0);
            }
        }

        if (slices > 0) {
            // Streams: evenly spaced slices of consecutive rays, one warp through each.
            SecondaryParams ap = secondary_params(s, RayType::ao, static_cast<uint32_t>(view));
            ap.samples = spp;
            const std::vector<Ray> ao = generate_secondary_rays(s.mesh.view(), primary, ph, ap);
            std::printf("\nSpeculation and dynamic fetch: one warp through each of %d slices of %d consecutive rays,\n"
                        "refills when fewer than 20 lanes hold a ray (refill cost %.1f); speed against aila_while_while\n",
                        slices, slice_rays, refill);
            struct Kern {
                const char* name;
                bool binder, spec;
                int threshold;
            };
            const Kern kerns[] = {{"aila_while_while", false, false, 1},   {"aila_speculative", false, true, 1},
                                  {"aila_dynamic_fetch_ww", false, false, 20}, {"aila_dynamic_fetch", false, true, 20},
                                  {"stackless_binder_ww", true, false, 1},  {"stackless_binder_ww_df", true, false, 20},
                                  {"stackless_binder_sp_df", true, true, 20}};
            std::printf("%-24s %10s %10s %10s\n", "kernel", "primary", "ao", "diffuse");
            double base[3] = {0, 0, 0};
            for (const Kern& kn : kerns) {
                double c[3] = {0, 0, 0};
                for (int t = 0; t < 3; ++t) {
                    const std::vector<Ray>& rays = t == 0 ? ordered : t == 1 ? ao : diffuse;
                    const size_t len = std::min(rays.size(), static_cast<size_t>(slice_rays));
                    for (int q = 0; q < slices; ++q) {
                        const size_t start = (rays.size() - len) / static_cast<size_t>(std::max(1, slices - 1)) * q;
                        c[t] += kn.binder ? cost_stream<BinderLane>(b, keys.view(), rays.data() + start, len, kn.spec,
                                                                    kn.threshold, costs, refill)
                                          : cost_stream<StackLane>(b, keys.view(), rays.data() + start, len, kn.spec,
                                                                   kn.threshold, costs, refill);
                    }
                    if (&kn == &kerns[0]) base[t] = c[t];
                }
                std::printf("%-24s %10.2f %10.2f %10.2f\n", kn.name, base[0] / c[0], base[1] / c[1], base[2] / c[2]);
            }
        }
    } catch (const Error& e) {
        std::fprintf(stderr, "grove_warp_model: error: %s\n", e.what());
        return 1;
    }
}
