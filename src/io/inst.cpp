// The TRII instanced format, flattened exactly as ../shared/scenes/tools/flatten_instances.py
// does: placements in file order, vertices transformed in float64 and stored as float32,
// mirroring placements with indices 1 and 2 of every triangle swapped.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "grove/bvh.hpp"
#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {
namespace {

std::string inst_stem(const std::string& path) {
    size_t slash = path.find_last_of("/\\");
    std::string s = slash == std::string::npos ? path : path.substr(slash + 1);
    for (const char* ext : {".xz", ".inst"}) {
        const size_t n = std::strlen(ext);
        if (s.size() >= n && s.compare(s.size() - n, n, ext) == 0) s.resize(s.size() - n);
    }
    return s;
}

template <class U>
U load_le(const uint8_t* p) {
    U v;
    std::memcpy(&v, p, sizeof v);
    if constexpr (std::endian::native == std::endian::big) {
        if constexpr (sizeof(U) == 4) v = __builtin_bswap32(v);
        if constexpr (sizeof(U) == 8) v = __builtin_bswap64(v);
    }
    return v;
}

float load_f32(const uint8_t* p) { return std::bit_cast<float>(load_le<uint32_t>(p)); }

struct SourceMesh {
    uint64_t vertex_count, triangle_count;
    const uint8_t* pos;  // vertex_count * 3 float32
    const uint8_t* idx;  // triangle_count * 3 uint32
};

struct Placement {
    uint32_t mesh;
    float m[12];  // row-major 3x4
    bool identity, mirrored;
};

// The sign of det(m[:, :3]) as numpy's det gets it: LU with partial pivoting in float64 (as
// LAPACK's getrf: first largest pivot, reciprocal scaling), sign from the row swaps and the
// signs of U's diagonal; an exactly zero pivot means det == 0.
bool negative_determinant(const float* m) {
    double a[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) a[r][c] = m[4 * r + c];
    int sign = 1;
    for (int j = 0; j < 3; ++j) {
        int piv = j;
        for (int i = j + 1; i < 3; ++i)
            if (std::fabs(a[i][j]) > std::fabs(a[piv][j])) piv = i;
        if (a[piv][j] == 0.0) return false;
        if (piv != j) {
            std::swap(a[piv], a[j]);
            sign = -sign;
        }
        if (a[j][j] < 0) sign = -sign;
        const double r = 1.0 / a[j][j];
        for (int i = j + 1; i < 3; ++i) {
            a[i][j] *= r;
            for (int k = j + 1; k < 3; ++k) a[i][k] -= a[i][j] * a[j][k];
        }
    }
    return sign < 0;
}

// Runs body(p, first, last) over [0, total) split at the placement boundaries in `base`
// (nplace + 1 prefix sums), in parallel chunks of about `grain` items.
template <class Body>
void for_each_placement_range(const std::vector<uint64_t>& base, uint64_t total, uint64_t grain, Body&& body) {
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, total, grain), [&](const tbb::blocked_range<uint64_t>& r) {
        uint64_t i = r.begin();
        size_t p = static_cast<size_t>(std::upper_bound(base.begin(), base.end(), i) - base.begin()) - 1;
        while (i < r.end()) {
            const uint64_t stop = std::min<uint64_t>(r.end(), base[p + 1]);
            if (stop > i) body(p, i - base[p], stop - base[p]);
            i = std::max(i, stop);
            ++p;
        }
    });
}

}  // namespace

Mesh parse_inst(const std::vector<uint8_t>& bytes, const std::string& name) {
    const uint8_t* data = bytes.data();
    const uint64_t size = bytes.size();
    uint64_t off = 0;
    auto need = [&](uint64_t n, const std::string& what) {
        if (n > size - off)
            throw Error(name + ": truncated while reading " + what + " (need " + std::to_string(n) +
                        " bytes at offset " + std::to_string(off) + ", file has " + std::to_string(size) + ")");
    };
    auto fail = [&](const std::string& problem) { throw Error(name + ": " + problem); };

    need(16, "header");
    if (std::memcmp(data, "TRII", 4) != 0) fail("not a TRII file (bad magic)");
    const uint32_t version = load_le<uint32_t>(data + 4);
    if (version != 1) fail("unsupported TRII version " + std::to_string(version));
    const uint64_t nmesh = load_le<uint64_t>(data + 8);
    off = 16;
    if (nmesh > (size - off) / 16) fail("mesh count " + std::to_string(nmesh) + " exceeds what the file can hold");

    std::vector<SourceMesh> meshes(static_cast<size_t>(nmesh));
    for (uint64_t k = 0; k < nmesh; ++k) {
        need(16, "mesh " + std::to_string(k) + " header");
        SourceMesh& sm = meshes[k];
        sm.vertex_count = load_le<uint64_t>(data + off);
        sm.triangle_count = load_le<uint64_t>(data + off + 8);
        off += 16;
        uint64_t vb, tb, total;
        if (__builtin_mul_overflow(sm.vertex_count, uint64_t(12), &vb) ||
            __builtin_mul_overflow(sm.triangle_count, uint64_t(12), &tb) || __builtin_add_overflow(vb, tb, &total))
            fail("mesh " + std::to_string(k) + " counts overflow");
        need(total, "mesh " + std::to_string(k) + " data");
        sm.pos = data + off;
        sm.idx = data + off + vb;
        off += total;
        uint32_t max_idx = 0;
        for (uint64_t i = 0; i < 3 * sm.triangle_count; ++i) max_idx = std::max(max_idx, load_le<uint32_t>(sm.idx + 4 * i));
        if (sm.triangle_count && max_idx >= sm.vertex_count)
            fail("mesh " + std::to_string(k) + " has index " + std::to_string(max_idx) + " >= vertex count " +
                 std::to_string(sm.vertex_count));
    }

    need(8, "placement count");
    const uint64_t nplace = load_le<uint64_t>(data + off);
    off += 8;
    if (nplace > (size - off) / 52)
        fail("truncated while reading placements (" + std::to_string(nplace) + " declared, " +
             std::to_string(size - off) + " bytes left)");
    if (off + 52 * nplace != size)
        fail(std::to_string(size - off - 52 * nplace) + " trailing bytes after the placements");

    std::vector<Placement> places(static_cast<size_t>(nplace));
    std::vector<uint64_t> vbase(places.size() + 1, 0), tbase(places.size() + 1, 0);
    static constexpr float identity[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    for (uint64_t p = 0; p < nplace; ++p) {
        const uint8_t* rec = data + off + 52 * p;
        Placement& pl = places[p];
        pl.mesh = load_le<uint32_t>(rec);
        if (pl.mesh >= nmesh)
            fail("placement " + std::to_string(p) + " refers to mesh " + std::to_string(pl.mesh) + " of " +
                 std::to_string(nmesh));
        pl.identity = true;
        for (int i = 0; i < 12; ++i) {
            pl.m[i] = load_f32(rec + 4 + 4 * i);
            if (!std::isfinite(pl.m[i])) fail("placement " + std::to_string(p) + " has a non-finite matrix");
            pl.identity = pl.identity && pl.m[i] == identity[i];  // -0 counts as 0, as in numpy
        }
        pl.mirrored = negative_determinant(pl.m);
        const SourceMesh& sm = meshes[pl.mesh];
        if (__builtin_add_overflow(vbase[p], sm.vertex_count, &vbase[p + 1]) ||
            __builtin_add_overflow(tbase[p], sm.triangle_count, &tbase[p + 1]))
            fail("flattened counts overflow");
    }
    const uint64_t total_v = vbase.back(), total_t = tbase.back();
    if (total_v >= (uint64_t(1) << 32))
        fail("flattened scene has " + std::to_string(total_v) + " vertices, more than 32-bit indices can address");
    if (total_t >= static_cast<uint64_t>(max_triangles))
        fail("flattened scene has " + std::to_string(total_t) + " triangles, more than the limit of " +
             std::to_string(max_triangles - 1));

    Mesh mesh;
    mesh.name = inst_stem(name);
    try {
        mesh.vertices.resize(total_v);
        mesh.indices.resize(3 * total_t);
    } catch (const std::bad_alloc&) {
        fail("out of memory for the flattened mesh");
    }

    // Vertices: p_world = m[:, :3] @ p + m[:, 3], each row summed left to right in float64 (the
    // products of two floats are exact in float64, so fused or not gives the same sums).
    std::atomic<uint64_t> first_bad{std::numeric_limits<uint64_t>::max()};
    for_each_placement_range(vbase, total_v, 1 << 14, [&](size_t p, uint64_t lo, uint64_t hi) {
        const Placement& pl = places[p];
        const uint8_t* src = meshes[pl.mesh].pos;
        Vec3* dst = mesh.vertices.data() + vbase[p];
        double m[12];
        for (int i = 0; i < 12; ++i) m[i] = pl.m[i];
        uint64_t bad = std::numeric_limits<uint64_t>::max();
        for (uint64_t i = lo; i < hi; ++i) {
            const float fx = load_f32(src + 12 * i), fy = load_f32(src + 12 * i + 4), fz = load_f32(src + 12 * i + 8);
            Vec3 w;
            if (pl.identity) {
                w = Vec3{fx, fy, fz};  // copied bit for bit, as the tool does
            } else {
                const double x = fx, y = fy, z = fz;
                w.x = static_cast<float>(x * m[0] + y * m[1] + z * m[2] + m[3]);
                w.y = static_cast<float>(x * m[4] + y * m[5] + z * m[6] + m[7]);
                w.z = static_cast<float>(x * m[8] + y * m[9] + z * m[10] + m[11]);
            }
            if (!(std::isfinite(w.x) && std::isfinite(w.y) && std::isfinite(w.z)) && bad == std::numeric_limits<uint64_t>::max())
                bad = vbase[p] + i;
            dst[i] = w;
        }
        if (bad != std::numeric_limits<uint64_t>::max()) {
            uint64_t cur = first_bad.load();
            while (bad < cur && !first_bad.compare_exchange_weak(cur, bad)) {
            }
        }
    });
    if (first_bad.load() != std::numeric_limits<uint64_t>::max()) {
        const uint64_t v = first_bad.load();
        const size_t p = static_cast<size_t>(std::upper_bound(vbase.begin(), vbase.end(), v) - vbase.begin()) - 1;
        fail("vertex " + std::to_string(v) + " (placement " + std::to_string(p) + " of mesh " +
             std::to_string(places[p].mesh) + ") is not finite");
    }

    // Triangles, offset by the placement's vertex base; mirrors get (a, b, c) -> (a, c, b).
    for_each_placement_range(tbase, total_t, 1 << 14, [&](size_t p, uint64_t lo, uint64_t hi) {
        const Placement& pl = places[p];
        const uint8_t* src = meshes[pl.mesh].idx;
        uint32_t* dst = mesh.indices.data() + 3 * tbase[p];
        const uint32_t base = static_cast<uint32_t>(vbase[p]);
        for (uint64_t t = lo; t < hi; ++t) {
            const uint32_t a = load_le<uint32_t>(src + 12 * t), b = load_le<uint32_t>(src + 12 * t + 4),
                           c = load_le<uint32_t>(src + 12 * t + 8);
            dst[3 * t + 0] = a + base;
            dst[3 * t + 1] = (pl.mirrored ? c : b) + base;
            dst[3 * t + 2] = (pl.mirrored ? b : c) + base;
        }
    });
    return mesh;
}

}  // namespace grove
