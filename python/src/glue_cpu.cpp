// CPU loops of the Python bindings: ray packing, hit unpacking and the render shading.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "python/src/glue.hpp"
#include "src/core/math.hpp"

namespace grove::py {
namespace {

template <class Fn>
void parallel(int64_t n, Fn&& fn, int64_t grain = 4096) {
    if (n <= 0) return;
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, grain), [&](const tbb::blocked_range<int64_t>& r) {
        for (int64_t i = r.begin(); i != r.end(); ++i) fn(i);
    });
}

uint8_t background(int64_t p, int64_t width, int64_t height) {
    const float t = static_cast<float>(p / width) / static_cast<float>(height);
    return static_cast<uint8_t>(40 + 40 * t);
}

}  // namespace

void pack_rays_cpu(const float* org, const float* dir, RangeSource tmin, RangeSource tmax, int64_t n, Ray* out) {
    parallel(n, [&](int64_t i) {
        out[i] = {{org[3 * i], org[3 * i + 1], org[3 * i + 2]}, tmin.arr ? tmin.arr[i] : tmin.value,
                  {dir[3 * i], dir[3 * i + 1], dir[3 * i + 2]}, tmax.arr ? tmax.arr[i] : tmax.value};
    });
}

bool rays_valid_cpu(const Ray* rays, int64_t n) {
    std::atomic<bool> ok{true};
    parallel(n, [&](int64_t i) {
        const Ray& r = rays[i];
        const bool finite = std::isfinite(r.org.x) && std::isfinite(r.org.y) && std::isfinite(r.org.z) &&
                            std::isfinite(r.dir.x) && std::isfinite(r.dir.y) && std::isfinite(r.dir.z) &&
                            !std::isnan(r.tmin) && !std::isnan(r.tmax);
        if (!finite || (r.dir.x == 0.0f && r.dir.y == 0.0f && r.dir.z == 0.0f)) ok.store(false, std::memory_order_relaxed);
    }, 16384);
    return ok.load();
}

void unpack_hits_cpu(const Hit* hits, int64_t n, float* t, int32_t* prim, float* u, float* v) {
    parallel(n, [&](int64_t i) {
        const Hit h = hits[i];
        t[i] = h.t;
        prim[i] = h.prim;
        u[i] = h.u;
        v[i] = h.v;
    });
}

void unpack_occluded_cpu(const Hit* hits, int64_t n, bool* out) {
    parallel(n, [&](int64_t i) { out[i] = hits[i].prim >= 0; });
}

void shade_ao(const Hit* primary, int64_t width, int64_t height, const Hit* occluded, int samples, uint8_t* image) {
    const int64_t n = width * height;
    std::vector<int64_t> first(n);  // index of the pixel's first AO ray
    int64_t k = 0;
    for (int64_t p = 0; p < n; ++p) {
        first[p] = k;
        k += primary[p].prim >= 0 ? samples : 0;
    }
    parallel(n, [&](int64_t p) {
        if (primary[p].prim < 0) {
            image[p] = background(p, width, height);
            return;
        }
        int open = 0;
        for (int s = 0; s < samples; ++s) open += occluded[first[p] + s].prim < 0 ? 1 : 0;
        const float f = static_cast<float>(open) / static_cast<float>(samples);
        image[p] = static_cast<uint8_t>(std::clamp(255.0f * std::pow(f, 0.8f), 0.0f, 255.0f));
    });
}

void shade_primary(const MeshView& m, const Ray* rays, const Hit* hits, int64_t width, int64_t height,
                   uint8_t* image) {
    parallel(width * height, [&](int64_t p) {
        if (hits[p].prim < 0) {
            image[p] = background(p, width, height);
            return;
        }
        const uint32_t* ix = m.indices + 3 * static_cast<int64_t>(hits[p].prim);
        const Vec3 a = m.vertices[ix[0]], b = m.vertices[ix[1]], c = m.vertices[ix[2]];
        const Vec3 nrm = cross(b - a, c - a);
        const float len = length(nrm);
        const float f = len > 0 ? std::fabs(dot(nrm, rays[p].dir)) / len : 0.0f;
        image[p] = static_cast<uint8_t>(std::clamp(30.0f + 225.0f * f, 0.0f, 255.0f));
    });
}

}  // namespace grove::py
