// CPU traversal: the shared stack and stackless bodies, and the brute-force reference.
#include <algorithm>
#include <cmath>
#include <string>

#include "grove/cpu.hpp"
#include "grove/error.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/packet.hpp"
#include "src/core/stackless_afra.hpp"
#include "src/core/stackless_binder.hpp"
#include "src/core/traverse.hpp"
#include "src/cpu/parallel.hpp"

namespace grove {

const char* to_string(CpuKernel k) {
    switch (k) {
        case CpuKernel::stackless: return "stackless_hapala";
        case CpuKernel::stack_bvh4: return "stack_bvh4";
        case CpuKernel::ylitie_cwbvh: return "ylitie_cwbvh";
        case CpuKernel::ylitie_cwbvh_nearest: return "ylitie_cwbvh_nearest";
        case CpuKernel::brute_force: return "brute_force";
        case CpuKernel::stackless_afra: return "stackless_afra";
        case CpuKernel::stackless_binder: return "stackless_binder";
        case CpuKernel::gunther_packet: return "gunther_packet";
        case CpuKernel::stackless_binder_packet: return "stackless_binder_packet";
        case CpuKernel::stackless_binder_aila:
            return "stackless_binder_aila";
        case CpuKernel::stackless_hachisuka:
            return "stackless_hachisuka";
        default: return "stack";
    }
}
CpuKernel parse_cpu_kernel(const std::string& s) {
    if (s == "stack" || s == "while_while") return CpuKernel::stack;
    if (s == "stackless" || s == "stackless_hapala") return CpuKernel::stackless;
    if (s == "stack_bvh4" || s == "bvh4") return CpuKernel::stack_bvh4;
    if (s == "ylitie_cwbvh" || s == "cwbvh") return CpuKernel::ylitie_cwbvh;
    if (s == "ylitie_cwbvh_nearest") return CpuKernel::ylitie_cwbvh_nearest;
    if (s == "stackless_afra") return CpuKernel::stackless_afra;
    if (s == "stackless_binder") return CpuKernel::stackless_binder;
    if (s == "gunther_packet") return CpuKernel::gunther_packet;
    if (s == "stackless_binder_packet") return CpuKernel::stackless_binder_packet;
    if (s == "stackless_binder_aila") return CpuKernel::stackless_binder_aila;
    if (s == "stackless_hachisuka") return CpuKernel::stackless_hachisuka;
    if (s == "brute" || s == "brute_force") return CpuKernel::brute_force;
    throw Error("unknown CPU kernel '" + s +
                "' (expected stack, stackless_hapala, stackless_afra, stackless_binder, stack_bvh4, ylitie_cwbvh, "
                "ylitie_cwbvh_nearest, gunther_packet, stackless_binder_packet, stackless_binder_aila, "
                "stackless_hachisuka or brute_force)");
}

void validate_rays(const Ray* rays, int64_t n) {
    for (int64_t i = 0; i < n; ++i) {
        const Ray& r = rays[i];
        if (!is_finite(r.org) || !is_finite(r.dir) || std::isnan(r.tmin) || std::isnan(r.tmax))
            throw Error("ray " + std::to_string(i) + " has a NaN or infinite origin/direction or a NaN range");
        if (r.dir.x == 0.0f && r.dir.y == 0.0f && r.dir.z == 0.0f)
            throw Error("ray " + std::to_string(i) + " has a zero direction");
    }
}

void trace_cpu(const BvhView& bvh, const Ray* rays, Hit* hits, int64_t n, bool any_hit, CpuKernel kernel) {
    check_view_depth(bvh);
    if (kernel == CpuKernel::brute_force) throw Error("trace_cpu: brute_force needs the mesh; use trace_brute_force");
    if (kernel == CpuKernel::stack_bvh4) {  // the attached 4-wide tree, else a collapse per call
        if (bvh.quad.nodes)
            trace_cpu_bvh4(bvh.quad, bvh.tris, rays, hits, n, any_hit);
        else
            trace_cpu_bvh4(collapse_bvh4(bvh).view(), bvh.tris, rays, hits, n, any_hit);
        return;
    }
    if (kernel == CpuKernel::stackless_hachisuka) {  // the attached threaded trees, else threaded per call
        if (bvh.mt.nodes)
            trace_cpu_mtbvh(bvh.mt, bvh.tris, rays, hits, n, any_hit);
        else
            trace_cpu_mtbvh(thread_mtbvh(bvh).view(), bvh.tris, rays, hits, n, any_hit);
        return;
    }
    if (kernel == CpuKernel::ylitie_cwbvh || kernel == CpuKernel::ylitie_cwbvh_nearest) {
        // the attached wide tree, else a collapse per call
        const bool nearest = kernel == CpuKernel::ylitie_cwbvh_nearest;
        if (bvh.wide.nodes) trace_cpu_cwbvh(bvh.wide, rays, hits, n, any_hit, nearest);
        else trace_cpu_cwbvh(collapse_cwbvh(bvh).view(), rays, hits, n, any_hit, nearest);
        return;
    }
    if ((kernel == CpuKernel::stack || kernel == CpuKernel::gunther_packet) && bvh.depth > traversal_stack_size + 1)
        throw Error("BVH depth " + std::to_string(bvh.depth) + " exceeds the stack kernels' limit of " +
                    std::to_string(traversal_stack_size + 1) + "; use a stackless kernel");
    const DirectNodeLoader ln{bvh.nodes};
    const DirectTriLoader lt{bvh.tris};
    HostBacktrackKeys own_keys;  // the Binder kernels: the attached table, else one built here
    if (kernel == CpuKernel::stackless_binder_aila) check_binder_aila_depth(bvh.depth, "stackless_binder_aila");
    if (uses_backtrack_keys(kernel) && !bvh.keys.slots) own_keys = build_backtrack_keys(bvh);
    const BacktrackKeys keys = bvh.keys.slots ? bvh.keys : own_keys.view();
    if (kernel == CpuKernel::stackless_afra) {
        const bool fits = with_afra_bits(bvh.depth, [&](auto bits) {
            using Bits = decltype(bits);
            cpu::for_each_index(
                n,
                [&](int64_t i) {
                    hits[i] = any_hit ? trace_stackless_afra<true, Bits>(ln, lt, rays[i])
                                      : trace_stackless_afra<false, Bits>(ln, lt, rays[i]);
                },
                256);
        });
        if (!fits)
            throw Error("BVH depth " + std::to_string(bvh.depth) + " exceeds stackless_afra's limit of " +
                        std::to_string(BitStack128::capacity + 2) + "; use stackless_hapala");
        return;
    }
    if (kernel == CpuKernel::gunther_packet || kernel == CpuKernel::stackless_binder_packet) {
        // packets of 32 consecutive rays, as the GPU's warps
        const BacktrackKeys* k = kernel == CpuKernel::stackless_binder_packet ? &keys : nullptr;
        cpu::for_each_index(
            (n + packet_size - 1) / packet_size,
            [&](int64_t p) {
                const int64_t first = p * packet_size;
                const int count = static_cast<int>(std::min<int64_t>(packet_size, n - first));
                if (any_hit)
                    trace_host_packet<true>(k, ln, lt, rays + first, hits + first, count);
                else
                    trace_host_packet<false>(k, ln, lt, rays + first, hits + first, count);
            },
            8);
        return;
    }
    if (kernel == CpuKernel::stackless_binder_aila) {
        cpu::for_each_index(
            n,
            [&](int64_t i) {
                hits[i] = any_hit ? trace_stackless_binder_aila<true>(keys, ln, lt, rays[i])
                                  : trace_stackless_binder_aila<false>(keys, ln, lt, rays[i]);
            },
            256);
        return;
    }
    if (kernel == CpuKernel::stackless_binder) {
        cpu::for_each_index(
            n,
            [&](int64_t i) {
                hits[i] = any_hit ? trace_stackless_binder_ww<true>(keys, ln, lt, rays[i])
                                  : trace_stackless_binder_ww<false>(keys, ln, lt, rays[i]);
            },
            256);
        return;
    }
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            if (kernel == CpuKernel::stack)
                hits[i] = any_hit ? trace_stack<true>(ln, lt, rays[i]) : trace_stack<false>(ln, lt, rays[i]);
            else
                hits[i] = any_hit ? trace_stackless<true>(ln, lt, rays[i]) : trace_stackless<false>(ln, lt, rays[i]);
        },
        256);
}

void trace_brute_force(const MeshView& m, const Ray* rays, Hit* hits, int64_t n, bool any_hit) {
    cpu::for_each_index(
        n,
        [&](int64_t i) {
            const Ray& r = rays[i];
            const RayTriPre pre = make_ray_tri_pre(r);
            Hit h = miss_hit(r);
            for (int64_t p = 0; p < m.triangle_count; ++p) {
                Vec3 a, b, c;
                load_triangle(m, static_cast<uint32_t>(p), a, b, c);
                float t, u, v;
                if (ray_triangle(r, pre, a, b, c, r.tmin, h.t, t, u, v) && (t < h.t || h.prim < 0)) {
                    h = {t, static_cast<int32_t>(p), u, v};
                    if (any_hit) break;
                }
            }
            hits[i] = h;
        },
        16);
}

}  // namespace grove
