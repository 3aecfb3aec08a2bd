// Plain-data math types shared by host and device code.
#pragma once
#include <cstdint>

#include "grove/config.hpp"

namespace grove {

struct Vec3 {
    float x, y, z;
    GROVE_HD float operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};

GROVE_HD Vec3 make_vec3(float x, float y, float z) { return Vec3{x, y, z}; }

struct Aabb {
    Vec3 lo, hi;
};

// A ray covers t in [tmin, tmax]. Same layout as the RAYS.bin record.
struct Ray {
    Vec3 org;
    float tmin;
    Vec3 dir;
    float tmax;
};

// prim == -1 is a miss. Same layout as the HITS.bin record.
struct Hit {
    float t;
    int32_t prim;
    float u, v;
};

static_assert(sizeof(Ray) == 32, "Ray must match the RAYS.bin record");
static_assert(sizeof(Hit) == 16, "Hit must match the HITS.bin record");

}  // namespace grove
