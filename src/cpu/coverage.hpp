// The spatial-split validators' coverage check (validate_bvh and validate_cwbvh with
// spatial_splits): a triangle split over several leaves must lie, at every point of a
// barycentric grid, in the region of one of its parts.
#pragma once
#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "grove/error.hpp"
#include "grove/mesh.hpp"
#include "src/core/lbvh.hpp"
#include "src/core/math.hpp"

namespace grove::cpu {

// parts: (primitive, region) per leaf reference, any order (sorted here); contains(region, q)
// says whether point q lies in a region. Throws grove::Error with `what` and the primitive.
template <class Region, class Contains>
void check_coverage(std::vector<std::pair<int32_t, Region>>& parts, const MeshView& m, Contains contains,
                    const std::string& what) {
    std::sort(parts.begin(), parts.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    constexpr int grid = 6;
    for (size_t i = 0; i < parts.size();) {
        size_t j = i;
        while (j < parts.size() && parts[j].first == parts[i].first) ++j;
        Vec3 a, b, c;
        load_triangle(m, static_cast<uint32_t>(parts[i].first), a, b, c);
        for (int u = 0; u <= grid; ++u)
            for (int v = 0; u + v <= grid; ++v) {
                const Vec3 q = a + (b - a) * (static_cast<float>(u) / grid) + (c - a) * (static_cast<float>(v) / grid);
                bool in = false;
                for (size_t k = i; k < j && !in; ++k) in = contains(parts[k].second, q);
                if (!in)
                    throw Error(what + ": primitive " + std::to_string(parts[i].first) +
                                ": its leaves do not cover the triangle (grid point " + std::to_string(u) + "," +
                                std::to_string(v) + ")");
            }
        i = j;
    }
}

}  // namespace grove::cpu
