// grove._grove: the nanobind module of the grove Python package (python/grove).
//
// Arrays come in through DLPack or the buffer protocol (numpy, PyTorch, CuPy, JAX, ...) as
// read-only views: nothing is copied or converted implicitly. Dtype, shape, contiguity and
// device are checked here with TypeError / ValueError. Results go out as new arrays on the
// input's device and of the input's framework (python/grove/__init__.py passes which one),
// owned by a capsule over malloc'd or cudaMalloc'd memory.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <tbb/global_control.h>
#include <tbb/info.h>

#include "grove/grove.hpp"
#include "grove/io.hpp"
#if GROVE_WITH_CUDA
#include <cuda_runtime_api.h>

#include "grove/cuda.hpp"
#endif
#include "python/src/glue.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace grove::py {
namespace {

using Array = nb::ndarray<nb::ro>;  // any dtype, shape, device; never converted

[[noreturn]] void raise_type(const std::string& s) { throw nb::type_error(s.c_str()); }
[[noreturn]] void raise_value(const std::string& s) { throw nb::value_error(s.c_str()); }

// Bad input found by the library (grove::Error) becomes ValueError; everything else that
// grove throws stays a GroveError (a RuntimeError).
template <class F>
auto input_checked(F&& f) {
    try {
        return f();
    } catch (const Error& e) {
        raise_value(e.what());
    }
}

// --- where arrays live ---

struct Where {
    bool cuda = false;
    int id = 0;
    bool operator==(const Where& o) const { return cuda == o.cuda && (!cuda || id == o.id); }
    std::string str() const { return cuda ? "cuda:" + std::to_string(id) : std::string("cpu"); }
};

constexpr int dl_cpu = nb::device::cpu::value;
constexpr int dl_cuda = nb::device::cuda::value;

Where where_of(const Array& a, const std::string& name) {
    switch (a.device_type()) {
        case nb::device::cpu::value:
        case nb::device::cuda_host::value: return {false, 0};
        case nb::device::cuda::value:
        case nb::device::cuda_managed::value: return {true, a.device_id()};
        default:
            raise_type(name + ": arrays on DLPack device type " + std::to_string(a.device_type()) +
                       " are not supported (expected CPU or CUDA memory)");
    }
}

// Framework codes of nanobind (ndarray.h); python/grove/__init__.py sends them.
constexpr int fw_numpy = nb::numpy::value;
constexpr int fw_torch = nb::pytorch::value;
constexpr int fw_jax = nb::jax::value;
constexpr int fw_cupy = nb::cupy::value;
constexpr int fw_array_api = nb::array_api::value;

// Host results of unknown frameworks become numpy arrays; device ones become nanobind arrays
// with __dlpack__ and __dlpack_device__, which torch / cupy / numpy .from_dlpack() take.
int output_framework(int fw, Where w) {
    if (!w.cuda) return fw == fw_torch || fw == fw_jax ? fw : fw_numpy;
    return fw == fw_torch || fw == fw_cupy || fw == fw_jax ? fw : fw_array_api;
}

// --- array checks ---

std::string dtype_str(nb::dlpack::dtype d) {
    std::string base;
    switch (static_cast<nb::dlpack::dtype_code>(d.code)) {
        case nb::dlpack::dtype_code::Int: base = "int"; break;
        case nb::dlpack::dtype_code::UInt: base = "uint"; break;
        case nb::dlpack::dtype_code::Float: base = "float"; break;
        case nb::dlpack::dtype_code::Bfloat: base = "bfloat"; break;
        case nb::dlpack::dtype_code::Complex: base = "complex"; break;
        case nb::dlpack::dtype_code::Bool: return "bool";
        default: base = "dtype" + std::to_string(d.code) + "_";
    }
    base += std::to_string(d.bits);
    if (d.lanes != 1) base += "x" + std::to_string(d.lanes);
    return base;
}

std::string shape_str(const Array& a) {
    std::string s = "(";
    for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
    return s + (a.ndim() == 1 ? ",)" : ")");
}

bool c_contiguous(const Array& a) {
    if (a.size() <= 1) return true;  // any strides will do
    int64_t expect = 1;
    for (size_t k = a.ndim(); k-- > 0;) {
        if (a.shape(k) != 1 && a.stride(k) != expect) return false;
        expect *= static_cast<int64_t>(a.shape(k));
    }
    return true;
}

Array as_array(nb::handle h, const std::string& name) {
    Array a;
    if (!nb::try_cast(h, a, false)) {
        std::string tn = nb::type_name(h.type()).c_str();
        raise_type(name + " must be an array (numpy, torch, cupy or any DLPack array), got " + tn +
                   (tn.rfind("torch", 0) == 0 ? " (a tensor that requires grad needs .detach())" : ""));
    }
    return a;
}

// Checks dtype (TypeError), then shape and contiguity (ValueError). dims: -1 = any extent.
Array checked(nb::handle h, const std::string& name, std::initializer_list<nb::dlpack::dtype> dtypes,
              const char* dtype_names, std::initializer_list<int64_t> dims, const char* shape_desc) {
    Array a = as_array(h, name);
    bool ok = false;
    for (auto d : dtypes) ok |= a.dtype() == d;
    if (!ok)
        raise_type(name + " must be " + dtype_names + ", got " + dtype_str(a.dtype()) +
                   " (convert it explicitly, e.g. x.astype(np.float32) or x.float())");
    bool shape_ok = a.ndim() == dims.size();
    size_t k = 0;
    for (int64_t d : dims) {
        if (shape_ok && d >= 0 && static_cast<int64_t>(a.shape(k)) != d) shape_ok = false;
        ++k;
    }
    if (!shape_ok) raise_value(name + " must have shape " + shape_desc + ", got " + shape_str(a));
    if (!c_contiguous(a))
        raise_value(name + " must be C-contiguous (np.ascontiguousarray(x), x.contiguous() in torch, "
                           "cp.ascontiguousarray(x) in cupy)");
    where_of(a, name);
    return a;
}

const float* f32(const Array& a) { return static_cast<const float*>(a.data()); }

// --- output memory ---

#if GROVE_WITH_CUDA
cudaStream_t as_stream(uintptr_t s) { return reinterpret_cast<cudaStream_t>(s); }

class DeviceGuard {
public:
    explicit DeviceGuard(int dev) {
        GROVE_CUDA_CHECK(cudaGetDevice(&prev_));
        if (prev_ != dev) GROVE_CUDA_CHECK(cudaSetDevice(dev));
        changed_ = prev_ != dev;
    }
    ~DeviceGuard() {
        if (changed_) cudaSetDevice(prev_);
    }
    DeviceGuard(const DeviceGuard&) = delete;
    DeviceGuard& operator=(const DeviceGuard&) = delete;

private:
    int prev_ = 0;
    bool changed_ = false;
};

[[noreturn]] void raise_oom(size_t bytes) {
    cudaGetLastError();
    size_t free_b = 0, total_b = 0;
    cudaMemGetInfo(&free_b, &total_b);
    throw Error("out of GPU memory: cannot allocate " + std::to_string(bytes >> 20) + " MiB (" +
                std::to_string(free_b >> 20) + " MiB free of " + std::to_string(total_b >> 20) + ")");
}

void* device_malloc(size_t bytes) {
    void* p = nullptr;
    const cudaError_t e = cudaMalloc(&p, bytes);
    if (e == cudaErrorMemoryAllocation) raise_oom(bytes);
    GROVE_CUDA_CHECK(e);
    return p;
}

// Scratch in stream order (cudaMallocAsync), so temporaries never synchronise the device.
class Scratch {
public:
    Scratch(size_t bytes, cudaStream_t s) : stream_(s) {
        if (bytes == 0) return;
        bytes = (bytes + 255) / 256 * 256;
        const cudaError_t e = cudaMallocAsync(&ptr_, bytes, s);
        if (e == cudaErrorMemoryAllocation) raise_oom(bytes);
        if (e == cudaErrorNotSupported) {  // no memory pools on this device
            cudaGetLastError();
            ptr_ = device_malloc(bytes);
            sync_free_ = true;
            return;
        }
        GROVE_CUDA_CHECK(e);
    }
    ~Scratch() {
        if (!ptr_) return;
        if (sync_free_)
            cudaFree(ptr_);
        else
            cudaFreeAsync(ptr_, stream_);
    }
    Scratch(const Scratch&) = delete;
    Scratch& operator=(const Scratch&) = delete;
    template <class T>
    T* as() const { return static_cast<T*>(ptr_); }

private:
    void* ptr_ = nullptr;
    cudaStream_t stream_;
    bool sync_free_ = false;
};

// One 64-bit word on the device for the check kernels, read back with a stream sync.
struct DeviceWord {
    Scratch mem;
    cudaStream_t stream;
    DeviceWord(unsigned char fill, cudaStream_t s) : mem(8, s), stream(s) {
        GROVE_CUDA_CHECK(cudaMemsetAsync(mem.as<void>(), fill, 8, s));
    }
    unsigned long long* ptr() const { return mem.as<unsigned long long>(); }
    uint64_t read() const {
        uint64_t v = 0;
        GROVE_CUDA_CHECK(cudaMemcpyAsync(&v, mem.as<void>(), 8, cudaMemcpyDeviceToHost, stream));
        GROVE_CUDA_CHECK(cudaStreamSynchronize(stream));
        return v;
    }
};

struct DeviceAllocation {
    void* ptr;
    int device;
};
#endif

// Memory handed to Python; the capsule frees it when the last array over it goes.
struct Buffer {
    void* ptr = nullptr;
    nb::capsule owner;
    Where where;
    template <class T>
    T* as(size_t byte_offset = 0) const { return reinterpret_cast<T*>(static_cast<char*>(ptr) + byte_offset); }
};

Buffer alloc_buffer(size_t bytes, Where w) {
    bytes = (std::max<size_t>(bytes, 64) + 63) / 64 * 64;
    if (!w.cuda) {
        void* p = std::aligned_alloc(64, bytes);
        if (!p) throw std::bad_alloc();
        return {p, nb::capsule(p, [](void* q) noexcept { std::free(q); }), w};
    }
#if GROVE_WITH_CUDA
    DeviceGuard g(w.id);
    void* p = device_malloc(bytes);
    auto* a = new DeviceAllocation{p, w.id};
    return {p, nb::capsule(a, [](void* q) noexcept {
                auto* d = static_cast<DeviceAllocation*>(q);
                int prev = 0;
                if (cudaGetDevice(&prev) == cudaSuccess) {
                    if (prev != d->device) cudaSetDevice(d->device);
                    cudaFree(d->ptr);
                    if (prev != d->device) cudaSetDevice(prev);
                }
                cudaGetLastError();
                delete d;
            }),
            w};
#else
    throw Error("grove was built without the CUDA backend");
#endif
}

// A host vector handed to Python without a copy.
template <class T>
Buffer adopt(std::vector<T>&& v) {
    auto* heap = new std::vector<T>(std::move(v));
    if (heap->empty()) heap->resize(1);  // a valid pointer for empty results
    return {heap->data(), nb::capsule(heap, [](void* q) noexcept { delete static_cast<std::vector<T>*>(q); }),
            Where{}};
}

nb::object wrap(const nb::ndarray<>& a, int framework) {
    switch (framework) {
        case fw_numpy: return nb::cast(nb::ndarray<nb::numpy>(a));
        case fw_torch: return nb::cast(nb::ndarray<nb::pytorch>(a));
        case fw_cupy: return nb::cast(nb::ndarray<nb::cupy>(a));
        case fw_jax: return nb::cast(nb::ndarray<nb::jax>(a));
        default: return nb::cast(nb::ndarray<nb::array_api>(a));
    }
}

nb::object make_array(const Buffer& b, size_t byte_offset, std::vector<size_t> shape, nb::dlpack::dtype dt,
                      int framework) {
    nb::ndarray<> a(static_cast<char*>(b.ptr) + byte_offset, shape.size(), shape.data(), b.owner, nullptr, dt,
                    b.where.cuda ? dl_cuda : dl_cpu, b.where.cuda ? b.where.id : 0);
    return wrap(a, output_framework(framework, b.where));
}

// --- meshes, scenes ---

struct MeshData {
    Mesh mesh;
#if GROVE_WITH_CUDA
    std::mutex m;
    std::map<int, std::unique_ptr<cuda::DeviceMesh>> on_device;

    const cuda::DeviceMesh& device_mesh(int dev) {
        std::lock_guard<std::mutex> lock(m);
        auto& p = on_device[dev];
        if (!p) {
            DeviceGuard g(dev);
            p = std::make_unique<cuda::DeviceMesh>(mesh.view());
        }
        return *p;
    }
    ~MeshData() {
        for (auto& [dev, p] : on_device) {
            if (cudaSetDevice(dev) == cudaSuccess) p.reset();
            cudaGetLastError();
        }
    }
#endif
};

struct PyMesh {
    std::shared_ptr<MeshData> d;
    const Mesh& mesh() const { return d->mesh; }
};

PyMesh adopt_mesh(Mesh&& m) {
    PyMesh p{std::make_shared<MeshData>()};
    p.d->mesh = std::move(m);
    return p;
}

// A host copy of an array's bytes (a device array is downloaded).
std::vector<char> host_bytes(const Array& a, Where w) {
    std::vector<char> out(a.nbytes());
    if (out.empty()) return out;
    if (!w.cuda) {
        std::memcpy(out.data(), a.data(), out.size());
    } else {
#if GROVE_WITH_CUDA
        DeviceGuard g(w.id);
        GROVE_CUDA_CHECK(cudaMemcpy(out.data(), a.data(), out.size(), cudaMemcpyDeviceToHost));
#endif
    }
    return out;
}

PyMesh make_mesh(nb::handle vertices, nb::handle indices, const std::string& name) {
    const Array v = checked(vertices, "vertices", {nb::dtype<float>()}, "float32", {-1, 3}, "(V, 3)");
    const Array ix = checked(indices, "indices",
                             {nb::dtype<int32_t>(), nb::dtype<uint32_t>(), nb::dtype<int64_t>(), nb::dtype<uint64_t>()},
                             "int32 or uint32 (int64 and uint64 are taken too)", {-1, 3}, "(T, 3)");
    const std::string what = name.empty() ? "mesh" : name;
    Mesh m;
    m.name = what;
    const int64_t nv = static_cast<int64_t>(v.shape(0)), nt = static_cast<int64_t>(ix.shape(0));
    const std::vector<char> vb = host_bytes(v, where_of(v, "vertices"));
    const std::vector<char> ib = host_bytes(ix, where_of(ix, "indices"));
    m.vertices.resize(nv);
    if (nv) std::memcpy(m.vertices.data(), vb.data(), vb.size());
    m.indices.resize(3 * nt);
    const auto dt = ix.dtype();
    const bool is_signed = dt.code == static_cast<uint8_t>(nb::dlpack::dtype_code::Int);
    for (int64_t i = 0; i < 3 * nt; ++i) {
        int64_t x;
        if (dt.bits == 32) {
            x = is_signed ? int64_t(reinterpret_cast<const int32_t*>(ib.data())[i])
                          : int64_t(reinterpret_cast<const uint32_t*>(ib.data())[i]);
        } else {
            const uint64_t u = reinterpret_cast<const uint64_t*>(ib.data())[i];
            x = is_signed ? static_cast<int64_t>(u) : (u > uint64_t(INT64_MAX) ? INT64_MAX : static_cast<int64_t>(u));
        }
        if (x < 0 || x >= nv)
            raise_value(what + ": triangle " + std::to_string(i / 3) + " has vertex index " + std::to_string(x) +
                        ", out of range for " + std::to_string(nv) + " vertices");
        m.indices[i] = static_cast<uint32_t>(x);
    }
    input_checked([&] { validate_mesh(m.view(), what); });
    return adopt_mesh(std::move(m));
}

// A view of mesh memory that keeps the mesh alive.
template <class T>
nb::object mesh_array(const PyMesh& pm, const T* data, size_t rows) {
    auto* keep = new std::shared_ptr<MeshData>(pm.d);
    nb::capsule owner(keep, [](void* q) noexcept { delete static_cast<std::shared_ptr<MeshData>*>(q); });
    const size_t shape[2] = {rows, 3};
    return nb::cast(nb::ndarray<nb::numpy, const T>(data, 2, shape, owner));
}

struct PyScene {
    Scene s;  // s.mesh is moved into `mesh`
    PyMesh mesh;
};

PyScene load_scene_py(const std::string& spec) {
    Scene s;
    {
        nb::gil_scoped_release unlock;
        s = load_scene(spec);
    }
    PyScene p;
    p.mesh = adopt_mesh(std::move(s.mesh));
    s.mesh = Mesh{};
    p.s = std::move(s);
    return p;
}

std::tuple<float, float, float> tup(Vec3 v) { return {v.x, v.y, v.z}; }

// --- BVHs ---

struct PyBvh {
    std::shared_ptr<MeshData> mesh;
    BuildConfig cfg;
    BuildStats stats;
    Where where;
    HostBvh host;  // CPU trees
#if GROVE_WITH_CUDA
    std::unique_ptr<cuda::DeviceBvh> dev;  // CUDA trees
    ~PyBvh() {
        if (dev && cudaSetDevice(where.id) == cudaSuccess) dev.reset();
        cudaGetLastError();
    }
#endif
    BvhView view() const {
#if GROVE_WITH_CUDA
        if (where.cuda) return dev->view();
#endif
        return host.view();
    }
    // The view for a kernel, with what it traverses besides the tree made on first use: on the
    // GPU by cuda::attach_for_kernel; on the CPU the key table, the 8-wide, 4-wide or threaded trees.
    mutable std::mutex wide_mutex;
    BvhView view_for(const std::string& kernel) const {
        std::lock_guard<std::mutex> lock(wide_mutex);
#if GROVE_WITH_CUDA
        if (where.cuda) {
            cuda::attach_for_kernel(*dev, kernel);
            return dev->view();
        }
#endif
        const CpuKernel k = kernel.empty() ? default_cpu_kernel : parse_cpu_kernel(kernel);
        BvhView v = host.view();
        if (uses_backtrack_keys(k)) {
            if (host_keys.slots.empty()) host_keys = build_backtrack_keys(v);
            v.keys = host_keys.view();
        }
        if (k == CpuKernel::ylitie_cwbvh || k == CpuKernel::ylitie_cwbvh_nearest) {
            if (host_wide.nodes.empty()) host_wide = collapse_cwbvh(v);
            v.wide = host_wide.view();
        }
        if (k == CpuKernel::stack_bvh4) {
            if (host_bvh4.nodes.empty()) host_bvh4 = collapse_bvh4(v);
            v.quad = host_bvh4.view();
        }
        if (k == CpuKernel::stackless_hachisuka) {
            if (host_mt.nodes.empty()) host_mt = thread_mtbvh(v);
            v.mt = host_mt.view();
        }
        return v;
    }
    mutable HostCwbvh host_wide;
    mutable HostBacktrackKeys host_keys;
    mutable HostBvh4 host_bvh4;  // stack_bvh4 on the CPU: collapsed on first use
    mutable HostMtbvh host_mt;   // stackless_hachisuka on the CPU: threaded on first use
    HostBvh host_copy() const {
#if GROVE_WITH_CUDA
        if (where.cuda) {
            DeviceGuard g(where.id);
            return dev->download();
        }
#endif
        return host;
    }
};

Where parse_where(const std::string& device) {
    if (device == "cpu") return {};
    if (device == "auto") return cuda_available() ? Where{true, 0} : Where{};
    int id = 0;
    if (device == "cuda" || device == "gpu") {
#if GROVE_WITH_CUDA
        if (cuda_available()) GROVE_CUDA_CHECK(cudaGetDevice(&id));
#endif
    } else if (device.rfind("cuda:", 0) == 0 && device.size() > 5 &&
               device.find_first_not_of("0123456789", 5) == std::string::npos) {
        id = std::stoi(device.substr(5));
    } else {
        raise_value("unknown device '" + device + "' (expected cpu, cuda, cuda:N or auto)");
    }
#if GROVE_WITH_CUDA
    if (!cuda_available()) throw Error("no CUDA device is present (use device='cpu')");
    int count = 0;
    GROVE_CUDA_CHECK(cudaGetDeviceCount(&count));
    if (id >= count) raise_value("device " + device + " does not exist (" + std::to_string(count) + " CUDA devices)");
    return {true, id};
#else
    (void)id;
    throw Error("grove was built without the CUDA backend (use device='cpu')");
#endif
}

// For listings: the device a name means, without asking for a GPU.
Where where_by_name(const std::string& device) {
    if (device == "cpu") return {};
    if (device == "cuda" || device == "gpu" || device.rfind("cuda:", 0) == 0) return {true, 0};
    if (device == "auto") return cuda_available() ? Where{true, 0} : Where{};
    raise_value("unknown device '" + device + "' (expected cpu, cuda, cuda:N or auto)");
}

PyBvh* build(const PyMesh& pm, const std::string& builder, const std::string& device, int leaf_size,
             const std::string& variant, int morton_bits, int sah_bins, int ploc_radius, float sbvh_alpha,
             float sbvh_budget) {
    BuildConfig cfg = input_checked([&] {
        BuildConfig c;
        c.builder = parse_builder(builder);
        c.variant = parse_variant(variant);
        c.morton_bits = morton_bits;
        c.max_leaf_size = leaf_size;
        c.sah_bins = sah_bins;
        c.ploc_radius = ploc_radius;
        c.sbvh_alpha = sbvh_alpha;
        c.sbvh_budget = sbvh_budget;
        validate_config(c);
        return c;
    });
    const Where w = parse_where(device);
    auto b = std::make_unique<PyBvh>();
    b->mesh = pm.d;
    b->cfg = cfg;
    b->where = w;
    nb::gil_scoped_release unlock;
    if (!w.cuda) {
        b->host = build_bvh_cpu(pm.mesh().view(), cfg, &b->stats);
    } else {
#if GROVE_WITH_CUDA
        DeviceGuard g(w.id);
        const cuda::DeviceMesh& dm = pm.d->device_mesh(w.id);
        b->dev = std::make_unique<cuda::DeviceBvh>();
        if (is_cpu_builder(cfg.builder)) {  // SAH and SBVH: build on the CPU, then upload
            b->dev->upload(build_bvh_cpu(pm.mesh().view(), cfg, &b->stats));
        } else {
            cuda::BuildWorkspace ws;
            b->stats = cuda::build_lbvh(dm.view(), cfg, ws, *b->dev);
        }
#endif
    }
    return b.release();
}

nb::dict stats_dict(const BuildStats& st) {
    nb::dict d, stages;
    d["sah_cost"] = st.bvh.sah_cost;
    d["depth"] = st.bvh.depth;
    d["inner_nodes"] = st.bvh.inner_nodes;
    d["leaves"] = st.bvh.leaves;
    d["leaf_size_histogram"] = st.bvh.leaf_size_histogram;
    for (const auto& [name, ms] : st.stages_ms) stages[name.c_str()] = ms;
    d["stages_ms"] = stages;
    d["total_ms"] = st.total_ms;
    return d;
}

std::vector<std::string> kernels_of(Where w) {
    std::vector<std::string> k = kernel_names(w.cuda ? Device::cuda : Device::cpu);
    if (!w.cuda) k.push_back("brute_force");
    return k;
}

void check_kernel(const std::string& kernel, Where w) {
    if (kernel.empty()) return;
    std::string names;
    for (const auto& k : kernels_of(w)) {
        if (k == kernel) return;
        names += " " + k;
    }
    if (!w.cuda && (kernel == "stackless" || kernel == "while_while" || kernel == "brute")) return;  // aliases
    raise_value("unknown " + std::string(w.cuda ? "CUDA" : "CPU") + " kernel '" + kernel + "' (available:" + names +
                ")");
}

// The data pointers of the last traced arrays (rays or origins, directions): tests use them to
// show that inputs reach the kernels without a copy.
std::atomic<uintptr_t> last_input_0{0}, last_input_1{0};

// Rays of one call: packed records, or separate origins / directions / ranges.
struct RayInput {
    Where where;
    int64_t n = 0;
    const Ray* packed = nullptr;
    const float* org = nullptr;
    const float* dir = nullptr;
    RangeSource tmin, tmax;
};

int num_threads();

[[maybe_unused]] void raise_bad_ray(uint64_t code) {
    if (code == no_bad) return;
    const std::string i = std::to_string(code >> 2);
    if ((code & 3) == bad_ray_zero_dir) raise_value("ray " + i + " has a zero direction");
    raise_value("ray " + i + " has a NaN or infinite origin/direction or a NaN range");
}

void trace_host(const PyBvh& b, const Ray* rays, Hit* hits, int64_t n, bool any_hit, const std::string& kernel) {
    if (kernel == "brute_force" || kernel == "brute") {
        trace_brute_force(b.mesh->mesh.view(), rays, hits, n, any_hit);
        return;
    }
    const CpuKernel k = kernel.empty() ? default_cpu_kernel : parse_cpu_kernel(kernel);
    trace_cpu(b.view_for(kernel), rays, hits, n, any_hit, k);
}

nb::object trace(const PyBvh& b, const RayInput& in, bool any_hit, const std::string& kernel, uintptr_t stream,
                 int framework, bool check) {
    check_kernel(kernel, b.where);
    (void)stream;
    (void)check;
    if (in.where.cuda && !b.where.cuda)
        raise_value("the rays are on " + in.where.str() +
                    " but the BVH is on the CPU (build it with device='cuda', or move the rays to the host)");
    if (in.where.cuda && b.where.cuda && in.where.id != b.where.id)
        raise_value("the rays are on " + in.where.str() + " but the BVH is on " + b.where.str());
    const int64_t n = in.n;
    const Buffer out = alloc_buffer(any_hit ? n : 16 * n, in.where);
    float* t = out.as<float>();
    int32_t* prim = out.as<int32_t>(4 * n);
    float* u = out.as<float>(8 * n);
    float* v = out.as<float>(12 * n);

    auto host_rays = [&](std::vector<Ray>& tmp) {  // packed and validated on the host
        const Ray* r = in.packed;
        if (!r) {
            tmp.resize(n);
            pack_rays_cpu(in.org, in.dir, in.tmin, in.tmax, n, tmp.data());
            r = tmp.data();
        }
        if (!rays_valid_cpu(r, n)) input_checked([&] { validate_rays(r, n); });  // names the ray
        return r;
    };

    if (!b.where.cuda) {
        nb::gil_scoped_release unlock;
        std::vector<Ray> tmp;
        const Ray* r = host_rays(tmp);
        // In slices, so that the Hit records stay in cache between the kernel and the unpacking.
        const int64_t slice = std::max<int64_t>(int64_t(1) << 16, int64_t(8192) * num_threads());
        std::unique_ptr<Hit[]> hits(new Hit[std::min(n, slice) + 1]);
        for (int64_t s0 = 0; s0 < n; s0 += slice) {
            const int64_t k = std::min(slice, n - s0);
            trace_host(b, r + s0, hits.get(), k, any_hit, kernel);
            if (any_hit)
                unpack_occluded_cpu(hits.get(), k, out.as<bool>() + s0);
            else
                unpack_hits_cpu(hits.get(), k, t + s0, prim + s0, u + s0, v + s0);
        }
    } else {
#if GROVE_WITH_CUDA
        nb::gil_scoped_release unlock;
        DeviceGuard g(b.where.id);
        const cudaStream_t s = as_stream(stream);
        if (!in.where.cuda) {  // host rays on a device BVH: over and back
            std::vector<Ray> tmp;
            const Ray* r = host_rays(tmp);
            Scratch d_rays(sizeof(Ray) * n, s), d_hits(sizeof(Hit) * n, s);
            std::vector<Hit> hits(n);
            if (n > 0) {
                GROVE_CUDA_CHECK(cudaMemcpyAsync(d_rays.as<Ray>(), r, sizeof(Ray) * n, cudaMemcpyHostToDevice, s));
                cuda::trace(b.view_for(kernel), d_rays.as<Ray>(), d_hits.as<Hit>(), n, any_hit, kernel, s);
                GROVE_CUDA_CHECK(cudaMemcpyAsync(hits.data(), d_hits.as<Hit>(), sizeof(Hit) * n,
                                                 cudaMemcpyDeviceToHost, s));
                GROVE_CUDA_CHECK(cudaStreamSynchronize(s));
            }
            if (any_hit)
                unpack_occluded_cpu(hits.data(), n, out.as<bool>());
            else
                unpack_hits_cpu(hits.data(), n, t, prim, u, v);
        } else if (n > 0) {
            DeviceWord bad(0xff, s);
            const Ray* r = in.packed;
            const bool aligned = !r || reinterpret_cast<uintptr_t>(r) % 16 == 0;
            Scratch d_rays(!r || !aligned ? sizeof(Ray) * n : 0, s);
            if (!r) {  // invalid rays become misses here, and are reported below
                pack_rays_cuda(in.org, in.dir, in.tmin, in.tmax, n, d_rays.as<Ray>(), bad.ptr(), s);
                r = d_rays.as<Ray>();
            } else {
                if (!aligned) {  // the kernels read rays as float4: realign
                    GROVE_CUDA_CHECK(
                        cudaMemcpyAsync(d_rays.as<Ray>(), r, sizeof(Ray) * n, cudaMemcpyDeviceToDevice, s));
                    r = d_rays.as<Ray>();
                }
                if (check) {  // packed rays reach the kernels as they are: check them first
                    check_rays_cuda(r, n, bad.ptr(), s);
                    raise_bad_ray(bad.read());
                }
            }
            Scratch d_hits(sizeof(Hit) * n, s);
            cuda::trace(b.view_for(kernel), r, d_hits.as<Hit>(), n, any_hit, kernel, s);
            if (any_hit)
                unpack_occluded_cuda(d_hits.as<Hit>(), n, out.as<bool>(), s);
            else
                unpack_hits_cuda(d_hits.as<Hit>(), n, t, prim, u, v, s);
            if (check && !in.packed) raise_bad_ray(bad.read());
        }
#endif
    }
    const size_t un = static_cast<size_t>(n);
    if (any_hit) return make_array(out, 0, {un}, nb::dtype<bool>(), framework);
    return nb::make_tuple(make_array(out, 0, {un}, nb::dtype<float>(), framework),
                          make_array(out, 4 * n, {un}, nb::dtype<int32_t>(), framework),
                          make_array(out, 8 * n, {un}, nb::dtype<float>(), framework),
                          make_array(out, 12 * n, {un}, nb::dtype<float>(), framework));
}

nb::object trace_packed(const PyBvh& b, nb::handle rays, bool any_hit, const std::string& kernel, uintptr_t stream,
                        int framework, bool check) {
    const Array r = checked(rays, "rays", {nb::dtype<float>()}, "float32", {-1, 8},
                            "(N, 8): ox, oy, oz, tmin, dx, dy, dz, tmax");
    RayInput in;
    in.where = where_of(r, "rays");
    in.n = static_cast<int64_t>(r.shape(0));
    in.packed = reinterpret_cast<const Ray*>(r.data());
    last_input_0 = reinterpret_cast<uintptr_t>(r.data());
    last_input_1 = 0;
    return trace(b, in, any_hit, kernel, stream, framework, check);
}

RangeSource range_of(nb::handle h, const std::optional<float>& value, const char* name, int64_t n, Where w) {
    RangeSource src;
    if (value) {
        if (std::isnan(*value)) raise_value(std::string(name) + " is NaN");
        src.value = *value;
        return src;
    }
    const Array a = checked(h, name, {nb::dtype<float>()}, "float32", {n}, "(N,) matching the rays");
    if (!(where_of(a, name) == w))
        raise_value(std::string(name) + " is on " + where_of(a, name).str() + " but origins is on " + w.str());
    src.arr = f32(a);
    return src;
}

nb::object trace_split(const PyBvh& b, nb::handle origins, nb::handle directions, nb::handle tmin_arr,
                       std::optional<float> tmin, nb::handle tmax_arr, std::optional<float> tmax, bool any_hit,
                       const std::string& kernel, uintptr_t stream, int framework, bool check) {
    const Array o = checked(origins, "origins", {nb::dtype<float>()}, "float32", {-1, 3}, "(N, 3)");
    const int64_t n = static_cast<int64_t>(o.shape(0));
    const Array d = checked(directions, "directions", {nb::dtype<float>()}, "float32", {n, 3},
                            "(N, 3) like origins");
    RayInput in;
    in.where = where_of(o, "origins");
    if (!(where_of(d, "directions") == in.where))
        raise_value("directions is on " + where_of(d, "directions").str() + " but origins is on " + in.where.str());
    in.n = n;
    in.org = f32(o);
    in.dir = f32(d);
    in.tmin = range_of(tmin_arr, tmin, "tmin", n, in.where);
    in.tmax = range_of(tmax_arr, tmax, "tmax", n, in.where);
    last_input_0 = reinterpret_cast<uintptr_t>(o.data());
    last_input_1 = reinterpret_cast<uintptr_t>(d.data());
    return trace(b, in, any_hit, kernel, stream, framework, check);
}

// --- ray generation and rendering ---

const View& view_of(const PyScene& sc, int view) {
    if (view < 0 || view >= static_cast<int>(sc.s.views.size()))
        raise_value("view " + std::to_string(view) + " out of range: scene '" + sc.s.name + "' has " +
                    std::to_string(sc.s.views.size()) + " views");
    return sc.s.views[view];
}

nb::object primary_rays(const PyScene& sc, int view, int width, int height, const std::string& device,
                        uintptr_t stream, int framework) {
    const CameraFrame cam =
        input_checked([&] { return make_camera(view_of(sc, view), width, height, sc.s.near_t, sc.s.far_t); });
    const Where w = parse_where(device);
    const size_t n = static_cast<size_t>(width) * static_cast<size_t>(height);
    if (!w.cuda) {
        std::vector<Ray> rays;
        {
            nb::gil_scoped_release unlock;
            rays = generate_primary_rays(cam);
        }
        return make_array(adopt(std::move(rays)), 0, {n, 8}, nb::dtype<float>(), framework);
    }
#if GROVE_WITH_CUDA
    const Buffer out = alloc_buffer(sizeof(Ray) * n, w);
    DeviceGuard g(w.id);
    cuda::generate_primary_rays(cam, out.as<Ray>(), as_stream(stream));
    return make_array(out, 0, {n, 8}, nb::dtype<float>(), framework);
#else
    (void)stream;
    throw Error("grove was built without the CUDA backend");
#endif
}

nb::object secondary_rays(const PyScene& sc, nb::handle rays, nb::handle t, nb::handle prim, const std::string& kind,
                          int samples, int view, uintptr_t stream, int framework) {
    const RayType type = input_checked([&] { return parse_ray_type(kind); });
    if (type == RayType::primary) raise_value("kind must be 'ao' or 'diffuse'");
    if (samples < 1 || samples > 4096) raise_value("samples must be in 1..4096");
    if (view < 0) raise_value("view must be >= 0");
    const Array r = checked(rays, "rays", {nb::dtype<float>()}, "float32", {-1, 8}, "(N, 8)");
    const int64_t n = static_cast<int64_t>(r.shape(0));
    const Array ta = checked(t, "hits.t", {nb::dtype<float>()}, "float32", {n}, "(N,) matching the rays");
    const Array pa = checked(prim, "hits.prim", {nb::dtype<int32_t>()}, "int32", {n}, "(N,) matching the rays");
    const Where w = where_of(r, "rays");
    if (!(where_of(ta, "hits.t") == w) || !(where_of(pa, "hits.prim") == w))
        raise_value("rays and hits must be on the same device");
    SecondaryParams p = secondary_params(sc.s, type, static_cast<uint32_t>(view));
    p.samples = samples;
    const MeshData& md = *sc.mesh.d;
    const int64_t tris = md.mesh.triangle_count();
    if (!w.cuda) {
        std::vector<Ray> out;
        {
            nb::gil_scoped_release unlock;
            std::vector<Ray> primary(n);
            if (n) std::memcpy(primary.data(), r.data(), sizeof(Ray) * n);
            input_checked([&] { validate_rays(primary.data(), n); });
            std::vector<Hit> hits(n);
            const float* tp = f32(ta);
            const int32_t* pp = static_cast<const int32_t*>(pa.data());
            for (int64_t i = 0; i < n; ++i) {
                if (pp[i] < -1 || pp[i] >= tris || (pp[i] >= 0 && !std::isfinite(tp[i])))
                    raise_value("hit " + std::to_string(i) + " (t " + std::to_string(tp[i]) + ", prim " +
                                std::to_string(pp[i]) + ") is not a hit of this scene's " + std::to_string(tris) +
                                "-triangle mesh");
                hits[i] = {tp[i], pp[i], 0.0f, 0.0f};
            }
            out = generate_secondary_rays(md.mesh.view(), primary, hits, p);
        }
        const size_t m = out.size();
        return make_array(adopt(std::move(out)), 0, {m, 8}, nb::dtype<float>(), framework);
    }
#if GROVE_WITH_CUDA
    DeviceGuard g(w.id);
    const cudaStream_t s = as_stream(stream);
    const cuda::DeviceMesh& dm = const_cast<MeshData&>(md).device_mesh(w.id);
    const Ray* rp = reinterpret_cast<const Ray*>(r.data());
    Scratch realigned(reinterpret_cast<uintptr_t>(rp) % 16 ? sizeof(Ray) * n : 0, s);
    if (reinterpret_cast<uintptr_t>(rp) % 16) {
        GROVE_CUDA_CHECK(cudaMemcpyAsync(realigned.as<Ray>(), rp, sizeof(Ray) * n, cudaMemcpyDeviceToDevice, s));
        rp = realigned.as<Ray>();
    }
    DeviceWord bad_rays(0xff, s), bad_hits(0xff, s), count(0, s);
    Scratch hits(sizeof(Hit) * n, s);
    check_rays_cuda(rp, n, bad_rays.ptr(), s);
    pack_hits_cuda(f32(ta), static_cast<const int32_t*>(pa.data()), n, tris, hits.as<Hit>(), count.ptr(),
                   bad_hits.ptr(), s);
    raise_bad_ray(bad_rays.read());
    if (const uint64_t c = bad_hits.read(); c != no_bad)
        raise_value("hit " + std::to_string(c >> 2) + " is not a hit of this scene's " + std::to_string(tris) +
                    "-triangle mesh (prim out of range or t not finite)");
    const int64_t m = static_cast<int64_t>(count.read()) * samples;
    const Buffer out = alloc_buffer(sizeof(Ray) * m, w);
    {
        nb::gil_scoped_release unlock;
        cuda::DeviceBuffer scratch;
        const int64_t written =
            cuda::generate_secondary_rays(dm.view(), rp, hits.as<Hit>(), n, p, out.as<Ray>(), scratch, s);
        if (written != m) throw Error("secondary rays: expected " + std::to_string(m) + ", got " + std::to_string(written));
    }
    return make_array(out, 0, {static_cast<size_t>(m), 8}, nb::dtype<float>(), framework);
#else
    (void)stream;
    throw Error("grove was built without the CUDA backend");
#endif
}

// grove::tile_order as a numpy int32 array.
nb::object tile_order_py(int width, int height, int tile_w, int tile_h) {
    std::vector<int32_t> order = tile_order(width, height, tile_w, tile_h);
    const size_t n = order.size();
    return make_array(adopt(std::move(order)), 0, {n}, nb::dtype<int32_t>(), fw_numpy);
}

// grove::sort_rays on either device: (sorted rays, order), both on the input's device.
nb::object sort_rays_py(nb::handle rays, std::tuple<float, float, float> lo, std::tuple<float, float, float> hi,
                        uintptr_t stream, int framework) {
    const Array r = checked(rays, "rays", {nb::dtype<float>()}, "float32", {-1, 8}, "(N, 8)");
    const int64_t n = static_cast<int64_t>(r.shape(0));
    if (n > INT32_MAX) raise_value("sort_rays: at most 2^31 - 1 rays");
    const Aabb box{{std::get<0>(lo), std::get<1>(lo), std::get<2>(lo)}, {std::get<0>(hi), std::get<1>(hi), std::get<2>(hi)}};
    const Where w = where_of(r, "rays");
    const size_t un = static_cast<size_t>(n);
    if (!w.cuda) {
        std::vector<Ray> out(n);
        std::vector<int32_t> order(n);
        {
            nb::gil_scoped_release unlock;
            sort_rays(reinterpret_cast<const Ray*>(r.data()), n, box, out.data(), order.data());
        }
        return nb::make_tuple(make_array(adopt(std::move(out)), 0, {un, 8}, nb::dtype<float>(), framework),
                              make_array(adopt(std::move(order)), 0, {un}, nb::dtype<int32_t>(), framework));
    }
#if GROVE_WITH_CUDA
    DeviceGuard g(w.id);
    const cudaStream_t s = as_stream(stream);
    const Buffer out = alloc_buffer(sizeof(Ray) * un, w);
    const Buffer order = alloc_buffer(sizeof(int32_t) * un, w);
    {
        nb::gil_scoped_release unlock;
        cuda::DeviceBuffer scratch;
        // The gather reads rays as 32-byte records; a misaligned input is copied first.
        const Ray* rp = reinterpret_cast<const Ray*>(r.data());
        Scratch realigned(reinterpret_cast<uintptr_t>(rp) % 16 ? sizeof(Ray) * un : 0, s);
        if (n && reinterpret_cast<uintptr_t>(rp) % 16) {
            GROVE_CUDA_CHECK(cudaMemcpyAsync(realigned.as<Ray>(), rp, sizeof(Ray) * un, cudaMemcpyDeviceToDevice, s));
            rp = realigned.as<Ray>();
        }
        cuda::sort_rays(rp, n, box, out.as<Ray>(), order.as<int32_t>(), scratch, s);
        // scratch is freed here: wait for the sort rather than rely on cudaFree's implicit sync.
        GROVE_CUDA_CHECK(cudaStreamSynchronize(s));
    }
    return nb::make_tuple(make_array(out, 0, {un, 8}, nb::dtype<float>(), framework),
                          make_array(order, 0, {un}, nb::dtype<int32_t>(), framework));
#else
    (void)stream;
    throw Error("grove was built without the CUDA backend");
#endif
}

nb::object render(const PyScene& sc, const PyBvh& b, int view, int width, int height, const std::string& mode,
                  int samples, const std::string& kernel) {
    const RenderMode rm = input_checked([&] { return parse_render_mode(mode); });
    if (samples < 1 || samples > 4096) raise_value("samples must be in 1..4096");
    check_kernel(kernel, b.where);
    const CameraFrame cam =
        input_checked([&] { return make_camera(view_of(sc, view), width, height, sc.s.near_t, sc.s.far_t); });
    const int64_t n = int64_t(width) * height;
    std::vector<uint8_t> img(n);
    {
        nb::gil_scoped_release unlock;
        const MeshView mesh = b.mesh->mesh.view();
        SecondaryParams p = secondary_params(sc.s, RayType::ao, static_cast<uint32_t>(view));
        p.samples = samples;
        const std::vector<Ray> rays = generate_primary_rays(cam);  // bit-identical to the GPU's
        std::vector<Hit> hits(n), occ;
        if (!b.where.cuda) {
            trace_host(b, rays.data(), hits.data(), n, false, kernel);
            if (rm == RenderMode::ao) {
                const std::vector<Ray> ao = generate_secondary_rays(mesh, rays, hits, p);
                occ.resize(ao.size());
                trace_host(b, ao.data(), occ.data(), static_cast<int64_t>(ao.size()), true, kernel);
            }
        } else {
#if GROVE_WITH_CUDA
            DeviceGuard g(b.where.id);
            cuda::DeviceBuffer d_rays(sizeof(Ray) * n), d_hits(sizeof(Hit) * n);
            cuda::generate_primary_rays(cam, d_rays.as<Ray>());
            cuda::trace(b.view_for(kernel), d_rays.as<Ray>(), d_hits.as<Hit>(), n, false, kernel);
            GROVE_CUDA_CHECK(cudaMemcpy(hits.data(), d_hits.data(), sizeof(Hit) * n, cudaMemcpyDeviceToHost));
            if (rm == RenderMode::ao) {
                int64_t m = 0;
                for (const Hit& h : hits) m += h.prim >= 0 ? samples : 0;
                cuda::DeviceBuffer d_ao(sizeof(Ray) * std::max<int64_t>(m, 1)),
                    d_occ(sizeof(Hit) * std::max<int64_t>(m, 1)), scratch;
                const cuda::DeviceMesh& dm = b.mesh->device_mesh(b.where.id);
                cuda::generate_secondary_rays(dm.view(), d_rays.as<Ray>(), d_hits.as<Hit>(), n, p, d_ao.as<Ray>(),
                                              scratch);
                cuda::trace(b.view_for(kernel), d_ao.as<Ray>(), d_occ.as<Hit>(), m, true, kernel);
                occ.resize(m);
                if (m)
                    GROVE_CUDA_CHECK(cudaMemcpy(occ.data(), d_occ.data(), sizeof(Hit) * m, cudaMemcpyDeviceToHost));
            }
#endif
        }
        if (rm == RenderMode::ao)
            shade_ao(hits.data(), width, height, occ.data(), samples, img.data());
        else
            shade_primary(mesh, rays.data(), hits.data(), width, height, img.data());
    }
    return make_array(adopt(std::move(img)), 0, {size_t(height), size_t(width)}, nb::dtype<uint8_t>(), fw_numpy);
}

// The CPU backend's thread count (TBB), for benchmarks: 0 restores the default.
std::unique_ptr<tbb::global_control> thread_limit;
void set_num_threads(int n) {
    if (n < 0) raise_value("the thread count must be >= 0");
    thread_limit.reset();
    if (n > 0) thread_limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, n);
}
int num_threads() {
    return static_cast<int>(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
}

void write_png_py(const std::string& path, nb::handle image) {
    const Array a = as_array(image, "image");
    if (a.dtype() != nb::dtype<uint8_t>()) raise_type("image must be uint8, got " + dtype_str(a.dtype()));
    if (!(a.ndim() == 2 || (a.ndim() == 3 && (a.shape(2) == 1 || a.shape(2) == 3))))
        raise_value("image must have shape (H, W), (H, W, 1) or (H, W, 3), got " + shape_str(a));
    if (!c_contiguous(a)) raise_value("image must be C-contiguous");
    const Where w = where_of(a, "image");
    const std::vector<char> bytes = host_bytes(a, w);
    std::vector<uint8_t> px(bytes.begin(), bytes.end());
    write_png(path, static_cast<int>(a.shape(1)), static_cast<int>(a.shape(0)), a.ndim() == 3 ? int(a.shape(2)) : 1,
              px);
}

}  // namespace
}  // namespace grove::py

NB_MODULE(_grove, m) {
    using namespace grove;
    using namespace grove::py;
    m.doc() = "grove: BVH construction and ray traversal on the CPU and CUDA GPUs (native module)";

    static nb::exception<Error> grove_error(m, "GroveError", PyExc_RuntimeError);

    m.def("version", &grove::version);
    m.def("cuda_available", &grove::cuda_available, "True when grove was built with CUDA and a GPU is present.");
    m.def("built_with_cuda", [] { return GROVE_WITH_CUDA != 0; }, "True when grove was built with CUDA.");
    m.def("kernel_names", [](const std::string& device) { return kernels_of(where_by_name(device)); },
          "device"_a = "cpu", "Traversal kernels of a device ('cpu' or 'cuda'); the first is the default.");
    m.def("default_scene_spec", &grove::default_scene_spec);
    m.def("standard_scene_names", &grove::standard_scene_names);
    m.def("find_standard_scenes", &grove::find_standard_scenes);

    nb::class_<View>(m, "View")
        .def_ro("name", &View::name)
        .def_prop_ro("eye", [](const View& v) { return tup(v.eye); })
        .def_prop_ro("at", [](const View& v) { return tup(v.at); })
        .def_prop_ro("up", [](const View& v) { return tup(v.up); })
        .def_ro("fov_deg", &View::fov_deg)
        .def_ro("hit_fraction", &View::hit_fraction)
        .def("__repr__", [](const View& v) {
            return "View('" + v.name + "', eye=(" + std::to_string(v.eye.x) + ", " + std::to_string(v.eye.y) + ", " +
                   std::to_string(v.eye.z) + "), fov_deg=" + std::to_string(v.fov_deg) + ")";
        });

    nb::class_<PyMesh>(m, "Mesh", "A triangle mesh (a host copy of the vertices and indices).")
        .def(
            "__init__",
            [](PyMesh* self, nb::handle vertices, nb::handle indices, const std::string& name) {
                new (self) PyMesh(make_mesh(vertices, indices, name));
            },
            "vertices"_a.none(), "indices"_a.none(), "name"_a = "",
            "vertices: (V, 3) float32; indices: (T, 3) int32 or uint32. Both are copied and checked: non-finite "
            "vertices and out-of-range indices raise ValueError.")
        .def_prop_ro("vertices",
                     [](const PyMesh& p) {
                         return mesh_array(p, reinterpret_cast<const float*>(p.mesh().vertices.data()),
                                           p.mesh().vertices.size());
                     },
                     "(V, 3) float32, a read-only view")
        .def_prop_ro("indices",
                     [](const PyMesh& p) {
                         return mesh_array(p, p.mesh().indices.data(), p.mesh().indices.size() / 3);
                     },
                     "(T, 3) uint32, a read-only view")
        .def_prop_ro("name", [](const PyMesh& p) { return p.mesh().name; })
        .def_prop_ro("triangle_count", [](const PyMesh& p) { return p.mesh().triangle_count(); })
        .def_prop_ro("vertex_count", [](const PyMesh& p) { return p.mesh().vertex_count(); })
        .def_prop_ro("bounds",
                     [](const PyMesh& p) {
                         const Aabb b = mesh_bounds(p.mesh().view());
                         return std::make_tuple(tup(b.lo), tup(b.hi));
                     })
        .def("__repr__", [](const PyMesh& p) {
            return "Mesh('" + p.mesh().name + "', " + std::to_string(p.mesh().triangle_count()) + " triangles, " +
                   std::to_string(p.mesh().vertex_count()) + " vertices)";
        });

    nb::class_<PyScene>(m, "Scene", "A mesh with camera views and ray parameters.")
        .def_prop_ro("name", [](const PyScene& s) { return s.s.name; })
        .def_prop_ro("source", [](const PyScene& s) { return s.s.source; })
        .def_prop_ro("mesh", [](const PyScene& s) { return s.mesh; })
        .def_prop_ro("views", [](const PyScene& s) { return s.s.views; })
        .def_prop_ro("near", [](const PyScene& s) { return s.s.near_t; })
        .def_prop_ro("far", [](const PyScene& s) { return s.s.far_t; })
        .def_prop_ro("ao_radius", [](const PyScene& s) { return s.s.ao_radius; })
        .def_prop_ro("diagonal", [](const PyScene& s) { return s.s.diagonal; })
        .def_prop_ro("bounds", [](const PyScene& s) { return std::make_tuple(tup(s.s.bounds.lo), tup(s.s.bounds.hi)); })
        .def_prop_ro("width", [](const PyScene& s) { return s.s.width; })
        .def_prop_ro("height", [](const PyScene& s) { return s.s.height; })
        .def("__repr__", [](const PyScene& s) {
            return "Scene('" + s.s.name + "', " + std::to_string(s.mesh.mesh().triangle_count()) + " triangles, " +
                   std::to_string(s.s.views.size()) + " views)";
        });

    nb::class_<PyBvh>(m, "Bvh", "A BVH over a mesh, on the CPU or a CUDA device.")
        .def_prop_ro("device", [](const PyBvh& b) { return b.where.str(); })
        .def_prop_ro("stats", [](const PyBvh& b) { return stats_dict(b.stats); })
        .def_prop_ro("config",
                     [](const PyBvh& b) {
                         nb::dict d;
                         d["builder"] = to_string(b.cfg.builder);
                         d["variant"] = to_string(b.cfg.variant);
                         d["morton_bits"] = b.cfg.morton_bits;
                         d["leaf_size"] = b.cfg.max_leaf_size;
                         d["sah_bins"] = b.cfg.sah_bins;
                         d["ploc_radius"] = b.cfg.ploc_radius;
                         d["sbvh_alpha"] = b.cfg.sbvh_alpha;
                         d["sbvh_budget"] = b.cfg.sbvh_budget;
                         return d;
                     })
        .def_prop_ro("mesh", [](const PyBvh& b) { return PyMesh{b.mesh}; })
        .def_prop_ro("node_count", [](const PyBvh& b) { return b.view().node_count; })
        .def_prop_ro("depth", [](const PyBvh& b) { return b.view().depth; })
        .def_prop_ro("triangle_count", [](const PyBvh& b) { return b.mesh->mesh.triangle_count(); })
        .def_prop_ro("reference_count", [](const PyBvh& b) { return b.view().tri_count; })
        .def(
            "validate",
            [](const PyBvh& b) {
                nb::gil_scoped_release unlock;
                const HostBvh h = b.host_copy();
                validate_bvh(h.view(), b.mesh->mesh.view(), b.cfg.builder == Builder::sbvh);
            },
            "Runs grove's structural validator; raises GroveError if the tree is broken.")
        .def("_trace_split", &trace_split, "origins"_a.none(), "directions"_a.none(), "tmin_array"_a.none(), "tmin"_a.none(),
             "tmax_array"_a.none(), "tmax"_a.none(), "any_hit"_a, "kernel"_a, "stream"_a, "framework"_a, "check"_a)
        .def("_trace_packed", &trace_packed, "rays"_a.none(), "any_hit"_a, "kernel"_a, "stream"_a, "framework"_a,
             "check"_a);

    m.def("_build", &build, "mesh"_a, "builder"_a, "device"_a, "leaf_size"_a, "variant"_a, "morton_bits"_a,
          "sah_bins"_a, "ploc_radius"_a, "sbvh_alpha"_a, "sbvh_budget"_a, nb::rv_policy::take_ownership);
    m.def("_load_scene", &load_scene_py, "spec"_a);
    m.def("_primary_rays", &primary_rays, "scene"_a, "view"_a, "width"_a, "height"_a, "device"_a, "stream"_a,
          "framework"_a);
    m.def("_secondary_rays", &secondary_rays, "scene"_a, "rays"_a.none(), "t"_a.none(), "prim"_a.none(), "kind"_a, "samples"_a, "view"_a,
          "stream"_a, "framework"_a);
    m.def("_sort_rays", &sort_rays_py, "rays"_a.none(), "lo"_a, "hi"_a, "stream"_a, "framework"_a);
    m.def("_tile_order", &tile_order_py, "width"_a, "height"_a, "tile_w"_a, "tile_h"_a);
    m.def("_render", &grove::py::render, "scene"_a, "bvh"_a, "view"_a, "width"_a, "height"_a, "mode"_a, "samples"_a,
          "kernel"_a);
    m.def("set_num_threads", &set_num_threads, "n"_a,
          "Limits the CPU backend to n threads (0: all cores, the default).");
    m.def("num_threads", &num_threads, "The CPU backend's thread count.");
    m.def("_last_input_pointers", [] { return std::make_tuple(last_input_0.load(), last_input_1.load()); });
    m.def("write_png", &write_png_py, "path"_a, "image"_a.none(),
          "Writes an 8-bit PNG: image is (H, W) or (H, W, 3) uint8, rows top to bottom.");
}
