// The CUDA backend: device BVHs, the LBVH builders and the traversal kernels. Only
// available when grove was built with GROVE_WITH_CUDA.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <cuda_runtime_api.h>

#include "grove/bvh.hpp"
#include "grove/mesh.hpp"
#include "grove/rays.hpp"
#include "grove/types.hpp"

namespace grove::cuda {

// Throws grove::Error with the call's text and CUDA's message.
void check(cudaError_t e, const char* what, const char* file, int line);
#define GROVE_CUDA_CHECK(call) ::grove::cuda::check((call), #call, __FILE__, __LINE__)
// After a launch: launch-configuration errors (and, with GROVE_SYNC_CHECK=1, execution errors).
void check_launch(const char* kernel, const char* file, int line);
#define GROVE_CUDA_CHECK_LAUNCH(name) ::grove::cuda::check_launch((name), __FILE__, __LINE__)
// GROVE_SYNC_CHECK=1: check_launch synchronises after every launch.
bool sync_check_enabled();

bool device_present();

struct DeviceInfo {
    std::string name;
    int sm_count = 0;
    int max_threads_per_sm = 0;
    int clock_mhz = 0;
    int memory_clock_mhz = 0;
    int memory_bus_bits = 0;
    size_t l2_bytes = 0;
    size_t global_bytes = 0;
    int driver_version = 0;
    int runtime_version = 0;
    int cc_major = 0, cc_minor = 0;
};
DeviceInfo device_info();

// Untyped device allocation with RAII; grows on demand (never inside a timed region).
class DeviceBuffer {
public:
    DeviceBuffer() = default;
    explicit DeviceBuffer(size_t bytes) { reserve(bytes); }
    ~DeviceBuffer();
    DeviceBuffer(DeviceBuffer&& o) noexcept : ptr_(o.ptr_), bytes_(o.bytes_) { o.ptr_ = nullptr; o.bytes_ = 0; }
    DeviceBuffer& operator=(DeviceBuffer&& o) noexcept;
    DeviceBuffer(const DeviceBuffer&) = delete;
    DeviceBuffer& operator=(const DeviceBuffer&) = delete;
    void reserve(size_t bytes);  // keeps nothing when it grows; throws grove::Error on OOM
    void* data() const { return ptr_; }
    size_t size() const { return bytes_; }
    template <class T>
    T* as() const { return static_cast<T*>(ptr_); }

private:
    void* ptr_ = nullptr;
    size_t bytes_ = 0;
};

// A mesh copied to the device.
class DeviceMesh {
public:
    explicit DeviceMesh(const MeshView& host);
    MeshView view() const { return view_; }

private:
    DeviceBuffer vertices_, indices_;
    MeshView view_;
};

// A BVH in device memory in the traversal layout, with its 8-wide collapse when attached
// (attach_cwbvh). Builds and uploads replace the wide tree (upload copies h.wide, if any).
class DeviceBvh {
public:
    BvhView view() const;
    HostBvh download() const;
    void upload(const HostBvh& h);
    bool has_cwbvh() const { return wide_node_count > 0; }
    bool has_backtrack_keys() const { return key_slot_count > 0; }
    bool has_bvh4() const { return quad_node_count > 0; }
    bool has_mtbvh() const { return mt_entry_count > 0; }

    DeviceBuffer nodes, tris;
    int32_t node_count = 0, tri_count = 0, depth = 0;
    DeviceBuffer wide_nodes, wide_tris;
    int32_t wide_node_count = 0, wide_tri_count = 0, wide_depth = 0;
    DeviceBuffer quad_nodes;  // attach_bvh4
    int32_t quad_node_count = 0, quad_depth = 0;
    DeviceBuffer mt_nodes;  // attach_mtbvh: 8 * mt_entry_count entries
    int32_t mt_entry_count = 0;
    DeviceBuffer key_slots;  // attach_backtrack_keys
    uint32_t key_slot_count = 0;
    int32_t key_shift = 64;
};

// Collapses the tree to the compressed 8-wide layout of Ylitie et al. 2017 for the
// ylitie_cwbvh kernels, on the device: the same steps as the CPU's collapse_cwbvh, so the two
// trees are equal node for node. Synchronises the stream once per wide level.
void attach_cwbvh(DeviceBvh& bvh, cudaStream_t stream = nullptr);
// Whether a kernel traverses the 8-wide tree (and so needs attach_cwbvh first).
bool kernel_needs_cwbvh(const std::string& kernel);
// Binder & Keller's backtracking table for the stackless_binder kernels, built on the device
// with build_backtrack_keys's per-node step (slot order may differ, the lookups do not);
// synchronises the stream once. Builds and uploads drop it.
void attach_backtrack_keys(DeviceBvh& bvh, cudaStream_t stream = nullptr);
bool kernel_needs_backtrack_keys(const std::string& kernel);
// The 4-wide collapse of the tree for the aila_bvh4 kernels (collapse_bvh4's, node for node):
// collapsed on the host from a download of the nodes, then uploaded (synchronous). Builds and
// uploads drop it.
void attach_bvh4(DeviceBvh& bvh);
bool kernel_needs_bvh4(const std::string& kernel);
// The multiple threaded BVH for the stackless_hachisuka kernels (thread_mtbvh's, entry for
// entry), threaded on the device by per-node steps (src/core/mtbvh_build.hpp: each inner node
// climbs to the root for its entry count and its positions); synchronises the stream twice.
// 256 bytes per binary node. Throws grove::Error for a broken tree or an unset depth. Builds
// and uploads drop it.
void attach_mtbvh(DeviceBvh& bvh, cudaStream_t stream = nullptr);
bool kernel_needs_mtbvh(const std::string& kernel);
// Attaches whatever `kernel` traverses besides the binary tree (attach_cwbvh, attach_bvh4,
// attach_mtbvh, attach_backtrack_keys) unless it is there already.
void attach_for_kernel(DeviceBvh& bvh, const std::string& kernel, cudaStream_t stream = nullptr);

// Reusable scratch of the builders: allocation happens in reserve(), never inside build().
class BuildWorkspace {
public:
    BuildWorkspace();
    ~BuildWorkspace();
    void reserve(int64_t triangles, const BuildConfig& cfg);
    struct Impl;
    Impl* impl() const { return impl_; }

private:
    Impl* impl_;
};

struct BuildTiming {
    bool enabled = true;  // CUDA events around each stage (then build() synchronises)
};

// The device builders: the LBVH ones (cfg.variant) and PLOC (cfg.builder = ploc, the same tree
// as the CPU's). Writes the tree into out (whose buffers are grown outside the timed region).
// Stats: per-stage ms from CUDA events, SAH cost and depth.
BuildStats build_lbvh(const MeshView& device_mesh, const BuildConfig& cfg, BuildWorkspace& ws, DeviceBvh& out,
                      cudaStream_t stream = nullptr, BuildTiming timing = {});

// Traversal kernels, by name (kernel_names()). Rays and hits are device pointers.
std::vector<std::string> kernel_names();
const char* default_kernel_name();
struct TraceLaunch {
    int block_size = 0;     // chosen from device properties when 0
    int grid_size = 0;
    std::string kernel;
    int blocks_per_sm = 0;  // resident blocks per SM at block_size (occupancy API)
    int registers = 0;      // per thread, as compiled
    int local_bytes = 0;    // per thread: the stack and any spills
    int min_blocks_bound = 0;  // the __launch_bounds__ minimum the kernels were built with (0: none)
};
TraceLaunch trace(const BvhView& device_bvh, const Ray* rays, Hit* hits, int64_t n, bool any_hit,
                  const std::string& kernel, cudaStream_t stream = nullptr);

// GPU ray generation, bit-identical to the CPU generators.
void generate_primary_rays(const CameraFrame& cam, Ray* rays, cudaStream_t stream = nullptr);
// Returns the number of secondary rays written (samples per primary hit, in pixel order).
int64_t generate_secondary_rays(const MeshView& device_mesh, const Ray* primary, const Hit* hits, int64_t n,
                                const SecondaryParams& p, Ray* out, DeviceBuffer& scratch,
                                cudaStream_t stream = nullptr);

// Ray sorting (see grove::sort_rays): the same stable order as the CPU. order[k] is the input
// index of out[k]; scratch grows to sort_rays_scratch_bytes(n) when smaller (reserve it
// before timing). unsort_hits puts hits back in the input order: out[order[k]] = hits[k].
size_t sort_rays_scratch_bytes(int64_t n);
void sort_rays(const Ray* rays, int64_t n, const Aabb& scene_box, Ray* out, int32_t* order, DeviceBuffer& scratch,
               cudaStream_t stream = nullptr);
void unsort_hits(const Hit* hits, const int32_t* order, int64_t n, Hit* out, cudaStream_t stream = nullptr);
// out[k] = rays[order[k]] (grove::gather_rays on the device; order in device memory).
void gather_rays(const Ray* rays, const int32_t* order, int64_t n, Ray* out, cudaStream_t stream = nullptr);
// Device-to-device copy bandwidth (bytes read + written per second), for the floor.
double measure_copy_bandwidth(size_t bytes = size_t(1) << 30);

// Holds a stream until release(), so that the work enqueued behind it starts back to back and
// events around a launch time the GPU's work, not the host's launch overhead (nvbench's
// blocking kernel). hold() enqueues a kernel that spins on a host-mapped flag; release() sets
// it. The kernel gives up after `timeout_ms` by itself, so a host that never releases cannot
// hang the stream; timed_out() says whether the last hold ended that way (read it after the
// stream has passed the hold). One flag per gate: a second hold() before the first gate kernel
// has run holds both until the next release(). Nothing behind the gate may wait for the device
// on the host (a synchronising call, a first launch that loads its module): it would wait out
// the timeout.
class StreamGate {
public:
    explicit StreamGate(double timeout_ms = 1000.0);
    ~StreamGate();
    StreamGate(const StreamGate&) = delete;
    StreamGate& operator=(const StreamGate&) = delete;
    void hold(cudaStream_t stream);
    void release();
    bool timed_out() const;

private:
    int* host_ = nullptr;    // pinned and mapped: [0] the flag, [1] timed out
    int* device_ = nullptr;  // the same two ints as the device sees them
    long long timeout_ns_;
};

}  // namespace grove::cuda
