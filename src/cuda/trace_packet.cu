// Packet traversal on the GPU: a warp's 32 rays walk the tree as one packet (src/core/packet.hpp,
// after Günther, Popov, Seidel, Slusallek 2007).
//
//   gunther_packet           the packet stack; each lane keeps its ray's entry distances beside it.
//   stackless_binder_packet  stackless: the packet's path as Binder & Keller's bitstack and key,
//                            backtracking through the key table (or a 4-entry flag cache).
//
// Lane k of a warp holds ray base + k, so a warp's packet is 32 consecutive rays: a row of 32
// pixels as generated, or an 8x4 tile with `--order tiled`.
//
// Under ITS: every warp operation is a __ballot_sync over the full warp, and every branch
// around one depends only on packet state (the node, the stack pointer, the bitstack) or on a
// ballot's result, so all 32 lanes reach each vote together. Lanes without a ray (the end of the
// batch) take part in every vote with `live` false; the only per-lane branch (a leaf's triangle
// tests) holds no warp operation.
#include <type_traits>

#include "src/core/packet.hpp"
#include "src/cuda/trace_common.cuh"
#include "src/cuda/warp_launch.cuh"

namespace grove::cuda {
namespace {

using KParams = BinaryParams;

// This thread's lane of the warp's packet.
template <class Lane>
struct DevicePacketWarp {
    Lane& me;
    template <class F>
    __device__ __forceinline__ void each(F&& f) {
        f(me);
    }
    template <class P>
    __device__ __forceinline__ uint32_t ballot(P&& p) const {
        return __ballot_sync(warp::full_mask, p(me));
    }
};

// The warp's packet is rays [base, base + 32); a warp past the end leaves at once (uniform).
template <class Lane>
__device__ __forceinline__ bool start_packet(const KParams& p, Lane& l, int& i) {
    i = static_cast<int>(blockIdx.x * blockDim.x + threadIdx.x);
    const int base = i - warp::lane_id();
    if (base >= p.n) return false;
    const bool valid = i < p.n;
    packet_init(l, load_ray(p.rays, valid ? i : base), valid);
    return true;
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS gunther_packet_kernel(KParams p) {
    PacketStackLane l;
    float st[traversal_stack_size];
    l.st = st;
    int i;
    if (!start_packet(p, l, i)) return;
    DevicePacketWarp<PacketStackLane> w{l};
    trace_packet_stack<AnyHit>(w, LdgNodeLoader{p.bvh.nodes}, LdgTriLoader{p.bvh.tris});
    if (i < p.n) store_hit(p.hits, i, l.hit);
}

template <bool AnyHit>
__global__ void GROVE_TRACE_BOUNDS stackless_binder_packet_kernel(KParams p) {
    PacketBinderLane l;
    int i;
    if (!start_packet(p, l, i)) return;
    DevicePacketWarp<PacketBinderLane> w{l};
    trace_packet_binder<AnyHit>(w, p.bvh.keys, LdgNodeLoader{p.bvh.nodes}, LdgTriLoader{p.bvh.tris});
    if (i < p.n) store_hit(p.hits, i, l.hit);
}

using KernelFn = void (*)(KParams);

struct Stack {
    static constexpr const char* name = "gunther_packet";
    static constexpr bool persistent = false;
    template <bool A>
    static constexpr KernelFn kernel = gunther_packet_kernel<A>;
};
struct Binder {
    static constexpr const char* name = "stackless_binder_packet";
    static constexpr bool persistent = false;
    template <bool A>
    static constexpr KernelFn kernel = stackless_binder_packet_kernel<A>;
};

template <class Tag>
TraceLaunch launch(const TraceArgs& a) {
    if (std::is_same_v<Tag, Binder>) check_binder_depth(a.bvh.depth, Tag::name);
    return warp::launch_chunked<Tag>(a, binary_params(a));
}

}  // namespace

void register_packet_kernels(KernelList& out) {
    out.push_back({Stack::name, launch<Stack>, true, false});
    out.push_back({Binder::name, launch<Binder>, false, false, false, true});
}

}  // namespace grove::cuda
