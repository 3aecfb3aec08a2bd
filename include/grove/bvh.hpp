// The traversal layout (one for every builder and kernel), its view, and the owning host BVH.
#pragma once
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "grove/types.hpp"

namespace grove {

// Aila & Laine's 64-byte node, read as four 16-byte loads: both children's boxes (xy of
// child 0, xy of child 1, z of both) and then the child references. The two spare ints of
// the last load hold the parent (for the stackless kernels) and the split axis.
//
// A child reference >= 0 is an inner node index. A negative reference r is a leaf:
// ~r = (first << 4) | count, covering tris[first, first + count). count == 0 is the empty
// leaf that pads the root of a one-leaf tree; its box is a copy of its sibling's.
// axis_info bits 0-1: the split axis; bit 2: child 1 (not child 0) lies on the low side of
// that axis, i.e. is the near child for a ray with a non-negative direction on it.
// parent: -1 at the root, else (parent index << 3) | (parent's split axis << 1) | (this node is
// the parent's low child), so the stackless kernels climb with one load.
struct alignas(16) BvhNode {
    float c0_lo_x, c0_hi_x, c0_lo_y, c0_hi_y;
    float c1_lo_x, c1_hi_x, c1_lo_y, c1_hi_y;
    float c0_lo_z, c0_hi_z, c1_lo_z, c1_hi_z;
    int32_t child[2];
    int32_t parent;  // -1 at the root, else encode_parent(...)
    int32_t axis_info;
};
static_assert(sizeof(BvhNode) == 64, "BvhNode is 64 bytes");

constexpr int max_leaf_size_limit = 15;
// BuildConfig::ploc_radius: at most this many clusters on either side.
constexpr int ploc_max_radius = 256;
constexpr int64_t max_triangles = int64_t(1) << 27;

GROVE_HD int32_t make_leaf_ref(int32_t first, int32_t count) { return ~((first << 4) | count); }
GROVE_HD bool is_leaf_ref(int32_t ref) { return ref < 0; }
GROVE_HD int32_t leaf_first(int32_t ref) { return (~ref) >> 4; }
GROVE_HD int32_t leaf_count(int32_t ref) { return (~ref) & 15; }
GROVE_HD int axis_of(int32_t axis_info) { return axis_info & 3; }
GROVE_HD int32_t encode_parent(int32_t parent, int parent_axis, bool is_low) {
    return (parent << 3) | (parent_axis << 1) | (is_low ? 1 : 0);
}
GROVE_HD int32_t parent_index(int32_t p) { return p < 0 ? -1 : p >> 3; }
GROVE_HD int parent_axis(int32_t p) { return (p >> 1) & 3; }
GROVE_HD bool is_low_child(int32_t p) { return (p & 1) != 0; }
GROVE_HD bool low_child_is_1(int32_t axis_info) { return (axis_info & 4) != 0; }

GROVE_HD Aabb child_box(const BvhNode& n, int k) {
    return k == 0 ? Aabb{{n.c0_lo_x, n.c0_lo_y, n.c0_lo_z}, {n.c0_hi_x, n.c0_hi_y, n.c0_hi_z}}
                  : Aabb{{n.c1_lo_x, n.c1_lo_y, n.c1_lo_z}, {n.c1_hi_x, n.c1_hi_y, n.c1_hi_z}};
}
GROVE_HD void set_child_box(BvhNode& n, int k, Aabb b) {
    if (k == 0) {
        n.c0_lo_x = b.lo.x; n.c0_hi_x = b.hi.x; n.c0_lo_y = b.lo.y; n.c0_hi_y = b.hi.y;
        n.c0_lo_z = b.lo.z; n.c0_hi_z = b.hi.z;
    } else {
        n.c1_lo_x = b.lo.x; n.c1_hi_x = b.hi.x; n.c1_lo_y = b.lo.y; n.c1_hi_y = b.hi.y;
        n.c1_lo_z = b.lo.z; n.c1_hi_z = b.hi.z;
    }
}

// A triangle in leaf order, as three 16-byte loads. prim is the input triangle index.
struct alignas(16) PackedTri {
    Vec3 v0;
    int32_t prim;
    Vec3 v1;
    float pad1;
    Vec3 v2;
    float pad2;
};
static_assert(sizeof(PackedTri) == 48, "PackedTri is 48 bytes");

// Ylitie, Karras, Laine 2017 ("Efficient incoherent ray traversal on GPUs through compressed
// wide BVHs"): an 8-wide node of 80 bytes, five 16-byte loads. Child boxes are quantized to
// 8 bits per plane on a grid of origin p and per-axis power-of-two steps 2^(e - 127); the
// quantized box always contains the child's true box. Inner children lie contiguously from
// child_base in slot order (imask bit k: slot k is an inner node); leaf triangles lie from
// tri_base. meta[k]: 0 = empty slot; inner = 0b001'11sss with sss = k (24 + k); leaf =
// unary triangle count (0b001, 0b011, 0b111) << 5 | offset of its first triangle (0..23).
// Slots are assigned so that a ray whose direction has sign octant o visits slot o first.
struct alignas(16) CwbvhNode {
    float px, py, pz;
    uint8_t ex, ey, ez, imask;
    uint32_t child_base, tri_base;
    uint8_t meta[8];
    uint8_t qlo_x[8], qlo_y[8], qlo_z[8];
    uint8_t qhi_x[8], qhi_y[8], qhi_z[8];
};
static_assert(sizeof(CwbvhNode) == 80, "CwbvhNode is 80 bytes");

// The 8-wide tree of a binary one (its own triangle order); root at node 0.
struct CwbvhView {
    const CwbvhNode* nodes = nullptr;
    const PackedTri* tris = nullptr;
    int32_t node_count = 0;
    int32_t tri_count = 0;
    int32_t depth = 0;  // longest root-to-leaf path in wide nodes
};

// A 4-wide node (collapse_bvh4): up to four child boxes as structure of arrays, seven 16-byte
// loads and a count, 128 bytes (one cache line). Children >= 0 are nodes of the 4-wide tree,
// < 0 the binary tree's leaf references (its tris); an unused slot (k >= count) holds done_ref's
// value (0x7fffffff) and a copy of slot 0's box, so a kernel may skip it by its reference.
struct alignas(128) Bvh4Node {
    float lo_x[4], hi_x[4], lo_y[4], hi_y[4], lo_z[4], hi_z[4];
    int32_t child[4];
    int32_t count;  // children in use (1..4)
    int32_t pad[3];
};
static_assert(sizeof(Bvh4Node) == 128, "Bvh4Node is 128 bytes");

// The 4-wide collapse of a binary tree over that tree's triangles; root at node 0.
struct Bvh4View {
    const Bvh4Node* nodes = nullptr;
    int32_t node_count = 0;
    int32_t depth = 0;  // longest root-to-leaf path in 4-wide nodes
};

// A multiple threaded BVH (Smits 1998's skip links; one threaded tree per direction class as
// Hachisuka 2015; here one per direction octant, children in Hapala et al. 2011's order: the
// split axis's near child first). Every node of the binary tree, leaves included, is an entry
// with its own box, in depth-first order, so a ray that hits an inner entry goes on to the next
// entry and one that misses it skips to `ref`, the entry after its subtree (an index into all
// eight trees' entries, so a walk needs no octant base), or 0x7fffffff (done_ref) where no
// entry follows. ref < 0: a leaf (the binary tree's leaf reference into its tris), followed by
// the next entry either way; after the last leaf comes an end entry, whose box no ray hits and
// whose ref is done_ref, so a walk ends on a constant, not on a bound it keeps. The
// box is stored as the octant's near planes then far planes (its lo or hi per axis, by the
// direction's sign there), so the slab test needs no min/max to order them. Two 16-byte loads.
struct alignas(16) MtbvhNode {
    float near_x, near_y, near_z, far_x;
    float far_y, far_z;
    int32_t ref;
    int32_t pad;
};
static_assert(sizeof(MtbvhNode) == 32, "MtbvhNode is 32 bytes");

// Eight threaded trees of entry_count entries each (the end entry included), octant o's (bit
// k: the direction's sign bit on axis k) from entry o * entry_count, its root.
struct MtbvhView {
    const MtbvhNode* nodes = nullptr;
    int32_t entry_count = 0;
};

// What kernels take by value. The root is node 0. Works for host and device memory alike.
// `wide` is the tree's 8-wide collapse when one is attached (attach_cwbvh), else empty; only
// the cwbvh kernels read it.
// Binder & Keller 2016's backtracking table (stackless_binder kernels): each inner node's path
// key (the root 1; child slot s of the node with key k: 2k + s) and its two child references,
// in an open-addressing table of 2^(64 - shift) slots (build_backtrack_keys). Keeping the
// children rather than the node's index makes a backtrack to a pending child one probe, with
// no child-link load after it.
struct BkSlot {
    uint64_t key = 0;  // 0: empty
    int32_t child[2] = {0, 0};
};
struct BacktrackKeys {
    const BkSlot* slots = nullptr;
    uint32_t mask = 0;  // slot count - 1
    int32_t shift = 64;
};

struct BvhView {
    const BvhNode* nodes = nullptr;
    const PackedTri* tris = nullptr;
    int32_t node_count = 0;
    int32_t tri_count = 0;
    int32_t depth = 0;  // longest root-to-leaf path in nodes; the stack kernels check it
    CwbvhView wide{};
    Bvh4View quad{};       // the aila_bvh4 kernels' 4-wide collapse, when attached
    BacktrackKeys keys{};  // the stackless_binder kernels' table, when attached
    MtbvhView mt{};        // the stackless_hachisuka kernels' threaded trees, when attached
};

// lbvh: Karras 2012 (CPU or GPU); sah: binned SAH (CPU); sbvh: binned SAH with spatial splits,
// Stich et al. 2009 (CPU; a triangle may lie in several leaves); ploc: Meister & Bittner 2018's
// locally-ordered clustering; hploc: its hierarchical form over the LBVH's radix tree, Benthin
// et al. 2024 (both CPU or GPU, the same tree on both).
enum class Builder { lbvh, sah, sbvh, ploc, hploc };
// The builders that run on the CPU only (a GPU backend builds there and uploads).
GROVE_HD constexpr bool is_cpu_builder(Builder b) { return b == Builder::sah || b == Builder::sbvh; }
// The clustering builders (PLOC and H-PLOC): one layout and one scratch on either backend.
GROVE_HD constexpr bool is_clustering_builder(Builder b) { return b == Builder::ploc || b == Builder::hploc; }
// LBVH stage-4 variants (GPU); the CPU backend implements `baseline` and `fused` semantics
// with the same result.
enum class LbvhVariant { baseline, shared_memory, fused_apetrei };

struct BuildConfig {
    Builder builder = Builder::lbvh;
    LbvhVariant variant = LbvhVariant::baseline;
    int morton_bits = 30;     // 30 or 63
    int max_leaf_size = 4;    // 1..15
    int sah_bins = 16;        // binned SAH and SBVH object splits
    float sbvh_alpha = 1e-5f; // SBVH: spatial splits where object-split children overlap by more than this x root area
    float sbvh_budget = 3.0f;  // SBVH: at most (1 + budget) x the triangles as references
    int ploc_radius = 16;     // PLOC, H-PLOC: nearest-neighbour window, clusters on either side (1..256; H-PLOC <= 31)
    int block_count = 0;      // GPU grid size for the scaling study; 0 = fill the device
};

// SAH cost constants used by BvhStats::sah_cost.
constexpr float sah_traversal_cost = 1.0f;
constexpr float sah_intersection_cost = 1.0f;

struct BvhStats {
    double sah_cost = 0;  // (Ct * sum inner area + Ci * sum leaf area * count) / root area
    int depth = 0;        // longest root-to-leaf path, counted in nodes
    int64_t inner_nodes = 0;
    int64_t leaves = 0;
    std::vector<int64_t> leaf_size_histogram;  // index = leaf size
};

struct BuildStats {
    BvhStats bvh;
    std::vector<std::pair<std::string, double>> stages_ms;  // in order
    double total_ms = 0;
};

// An owning host 8-wide tree (collapse_cwbvh).
struct HostCwbvh {
    std::vector<CwbvhNode> nodes;
    std::vector<PackedTri> tris;
    int32_t depth = 0;
    CwbvhView view() const {
        if (nodes.empty()) return {};
        return {nodes.data(), tris.data(), static_cast<int32_t>(nodes.size()), static_cast<int32_t>(tris.size()),
                depth};
    }
};

// Owning host BVH in the traversal layout, with its 8-wide collapse when attached. Whoever
// changes nodes or tris clears `wide` (it describes the old tree). A tree made by hand must
// store leaf boxes widened as the builders' (widen_for_traversal, src/core/math.hpp): the
// kernels' box tests rely on that slack, and validate_bvh refuses exact boxes.
struct HostBvh {
    std::vector<BvhNode> nodes;
    std::vector<PackedTri> tris;
    int32_t depth = 0;
    HostCwbvh wide;
    BvhView view() const {
        return {nodes.data(), tris.data(), static_cast<int32_t>(nodes.size()),
                static_cast<int32_t>(tris.size()), depth, wide.view()};
    }
};

const char* to_string(Builder b);
const char* to_string(LbvhVariant v);
Builder parse_builder(const std::string& s);
LbvhVariant parse_variant(const std::string& s);
void validate_config(const BuildConfig& cfg);
// A view's `depth` sizes the kernels' stacks and bitstacks, so a hand-made view that leaves it
// 0 would overflow them: refused with grove::Error. A depth set too small but not 0 cannot be
// told from the view alone.
void check_view_depth(const BvhView& bvh);

}  // namespace grove
