// Seeded procedural scenes: heightfield terrain, random triangle soup, hairball of thin tubes.
#include <cmath>
#include <cstdint>
#include <string>

#include "grove/bvh.hpp"
#include "grove/error.hpp"
#include "grove/scene.hpp"
#include "src/core/math.hpp"

namespace grove {
namespace {

// splitmix64: small, seedable, identical everywhere.
struct Rng {
    uint64_t s;
    explicit Rng(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull) {}
    uint64_t next() {
        uint64_t z = (s += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    float uniform() { return static_cast<float>(next() >> 40) * (1.0f / 16777216.0f); }
    float range(float a, float b) { return a + (b - a) * uniform(); }
};

float lattice(int64_t x, int64_t z, uint32_t seed) {
    uint64_t h = static_cast<uint64_t>(x) * 0x8da6b343ull ^ static_cast<uint64_t>(z) * 0xd8163841ull ^
                 (static_cast<uint64_t>(seed) << 32);
    h ^= h >> 29;
    h *= 0xBF58476D1CE4E5B9ull;
    h ^= h >> 32;
    return static_cast<float>(h & 0xffffff) / 16777216.0f;
}

float value_noise(float x, float z, uint32_t seed) {
    const float fx = std::floor(x), fz = std::floor(z);
    const int64_t ix = static_cast<int64_t>(fx), iz = static_cast<int64_t>(fz);
    float tx = x - fx, tz = z - fz;
    tx = tx * tx * (3 - 2 * tx);
    tz = tz * tz * (3 - 2 * tz);
    const float a = lattice(ix, iz, seed), b = lattice(ix + 1, iz, seed);
    const float c = lattice(ix, iz + 1, seed), d = lattice(ix + 1, iz + 1, seed);
    return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * tz;
}

float terrain_height(float x, float z, uint32_t seed) {
    float h = 0, amp = 1, freq = 1.0f / 16.0f;
    for (int o = 0; o < 7; ++o) {
        const float n = value_noise(x * freq, z * freq, seed + o);
        h += amp * (o < 2 ? n : 1.0f - std::fabs(2 * n - 1));  // ridged detail
        amp *= 0.5f;
        freq *= 2.03f;
    }
    return 12.0f * h * h;
}

void check_count(int64_t n, const char* what) {
    if (n < 1) throw Error(std::string(what) + ": the triangle count must be at least 1");
    if (n >= max_triangles) throw Error(std::string(what) + ": too many triangles");
}

}  // namespace

Mesh generate_terrain(int64_t triangles, uint32_t seed) {
    check_count(triangles, "terrain");
    const int64_t g = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(std::sqrt(triangles / 2.0))));
    Mesh m;
    m.name = "terrain";
    m.vertices.resize((g + 1) * (g + 1));
    const float size = 100.0f, step = size / static_cast<float>(g);
    for (int64_t j = 0; j <= g; ++j)
        for (int64_t i = 0; i <= g; ++i) {
            const float x = -size / 2 + step * static_cast<float>(i), z = -size / 2 + step * static_cast<float>(j);
            m.vertices[j * (g + 1) + i] = {x, terrain_height(x, z, seed), z};
        }
    m.indices.reserve(6 * g * g);
    for (int64_t j = 0; j < g && m.triangle_count() < triangles; ++j)
        for (int64_t i = 0; i < g && m.triangle_count() < triangles; ++i) {
            const uint32_t a = static_cast<uint32_t>(j * (g + 1) + i), b = a + 1;
            const uint32_t c = static_cast<uint32_t>(a + g + 1), d = c + 1;
            m.indices.insert(m.indices.end(), {a, c, b});
            if (m.triangle_count() < triangles) m.indices.insert(m.indices.end(), {b, c, d});
        }
    return m;
}

Mesh generate_soup(int64_t triangles, uint32_t seed) {
    check_count(triangles, "soup");
    Rng rng(seed);
    Mesh m;
    m.name = "soup";
    m.vertices.resize(3 * triangles);
    m.indices.resize(3 * triangles);
    // Triangle size shrinks with the count so the soup keeps a similar depth complexity.
    const float edge = 2.0f / std::cbrt(static_cast<float>(triangles));
    for (int64_t t = 0; t < triangles; ++t) {
        const Vec3 c = {rng.range(-1, 1), rng.range(-1, 1), rng.range(-1, 1)};
        for (int k = 0; k < 3; ++k) {
            m.vertices[3 * t + k] = {c.x + edge * rng.range(-1, 1), c.y + edge * rng.range(-1, 1),
                                     c.z + edge * rng.range(-1, 1)};
            m.indices[3 * t + k] = static_cast<uint32_t>(3 * t + k);
        }
    }
    return m;
}

Mesh generate_hairball(int64_t triangles, uint32_t seed) {
    check_count(triangles, "hairball");
    constexpr int sides = 6, segments = 48;
    constexpr int64_t tris_per_strand = 2 * sides * segments;
    const int64_t strands = std::max<int64_t>(1, (triangles + tris_per_strand - 1) / tris_per_strand);
    Rng rng(seed);
    Mesh m;
    m.name = "hairball";
    const float radius = 0.004f * std::max(1.0f, 30.0f / std::sqrt(static_cast<float>(strands)));
    const float seg_len = 0.06f;
    for (int64_t s = 0; s < strands && m.triangle_count() < triangles; ++s) {
        // A random walk that bends back towards the centre, so strands fill the unit ball.
        Vec3 p = {rng.range(-1, 1), rng.range(-1, 1), rng.range(-1, 1)};
        p = p * (0.9f / std::max(1.0f, length(p)));
        Vec3 d = {rng.range(-1, 1), rng.range(-1, 1), rng.range(-1, 1)};
        d = d * (1.0f / std::max(1e-6f, length(d)));
        const uint32_t base = static_cast<uint32_t>(m.vertices.size());
        for (int k = 0; k <= segments; ++k) {
            Vec3 a = std::fabs(d.x) < 0.9f ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
            Vec3 u = cross(d, a);
            u = u * (1.0f / length(u));
            const Vec3 v = cross(d, u);
            for (int q = 0; q < sides; ++q) {
                const float ang = 6.2831853f * static_cast<float>(q) / sides;
                m.vertices.push_back(p + (u * std::cos(ang) + v * std::sin(ang)) * radius);
            }
            Vec3 turn = {rng.range(-1, 1), rng.range(-1, 1), rng.range(-1, 1)};
            d = d + turn * 0.5f - p * 0.3f;
            d = d * (1.0f / std::max(1e-6f, length(d)));
            p = p + d * seg_len;
        }
        for (int k = 0; k < segments; ++k)
            for (int q = 0; q < sides; ++q) {
                const uint32_t a = base + k * sides + q, b = base + k * sides + (q + 1) % sides;
                const uint32_t c = a + sides, e = b + sides;
                m.indices.insert(m.indices.end(), {a, b, c, b, e, c});
            }
    }
    m.indices.resize(3 * std::min<int64_t>(triangles, m.triangle_count()));
    return m;
}

bool is_generator_spec(const std::string& spec) {
    for (const char* g : {"terrain:", "soup:", "hairball:"})
        if (spec.rfind(g, 0) == 0) return true;
    return false;
}

Mesh generate_from_spec(const std::string& spec) {
    const auto c1 = spec.find(':');
    const std::string kind = spec.substr(0, c1);
    const std::string rest = spec.substr(c1 + 1);
    const auto c2 = rest.find(':');
    int64_t n = 0;
    uint32_t seed = 1;
    try {
        size_t used = 0;
        const std::string ns = rest.substr(0, c2);
        n = std::stoll(ns, &used);
        if (used != ns.size()) throw std::invalid_argument("trailing characters");
        if (c2 != std::string::npos) {
            const std::string ss = rest.substr(c2 + 1);
            const unsigned long sv = std::stoul(ss, &used);
            if (used != ss.size()) throw std::invalid_argument("trailing characters");
            seed = static_cast<uint32_t>(sv);
        }
    } catch (const std::exception&) {
        throw Error("bad generator spec '" + spec + "' (expected KIND:TRIANGLES[:SEED], e.g. terrain:1000000)");
    }
    Mesh m = kind == "terrain" ? generate_terrain(n, seed)
             : kind == "soup"  ? generate_soup(n, seed)
                               : generate_hairball(n, seed);
    m.name = spec;
    return m;
}

}  // namespace grove
