// Mesh loaders: PLY (all three formats), OBJ, TRII instances, xz, and every rejected input.
#include <gtest/gtest.h>
#include <lzma.h>
#include <unistd.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"
#include "grove/mesh.hpp"

namespace {

namespace fs = std::filesystem;
using grove::Mesh;
using grove::Vec3;

fs::path temp_root() { return fs::path(testing::TempDir()) / ("grove_test_io_" + std::to_string(getpid())); }

const std::string& temp_dir() {
    static const std::string dir = [] {
        fs::create_directories(temp_root());
        return temp_root().string();
    }();
    return dir;
}

// Removes this process's scratch folder when the tests end.
class TempCleanup : public testing::Environment {
public:
    void TearDown() override {
        std::error_code ec;
        fs::remove_all(temp_root(), ec);
    }
};
[[maybe_unused]] testing::Environment* const temp_cleanup = testing::AddGlobalTestEnvironment(new TempCleanup);

std::string temp_path(const std::string& file) { return (fs::path(temp_dir()) / file).string(); }

void write_file(const std::string& path, const std::vector<uint8_t>& bytes) {
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    ASSERT_TRUE(f.good()) << path;
}

void write_file(const std::string& path, const std::string& text) {
    write_file(path, std::vector<uint8_t>(text.begin(), text.end()));
}

// Little builder for binary test files.
struct Bytes {
    std::vector<uint8_t> b;
    bool big = false;

    Bytes& text(std::string_view s) {
        b.insert(b.end(), s.begin(), s.end());
        return *this;
    }
    template <class T>
    Bytes& put(T v) {
        uint8_t raw[sizeof(T)];
        std::memcpy(raw, &v, sizeof(T));
        if (big) std::reverse(raw, raw + sizeof(T));
        b.insert(b.end(), raw, raw + sizeof(T));
        return *this;
    }
};

// The message of the grove::Error that f throws; fails the test if it throws nothing or
// something else.
std::string error_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const grove::Error& e) {
        return e.what();
    } catch (const std::exception& e) {
        ADD_FAILURE() << "threw a non-grove exception: " << e.what();
        return "";
    }
    ADD_FAILURE() << "did not throw";
    return "";
}

// parse_ply must throw grove::Error naming the file and containing `what`.
void expect_ply_error(const std::vector<uint8_t>& bytes, const std::string& what) {
    const std::string name = "case_" + what + ".ply";
    std::string msg = error_of([&] { grove::parse_ply(bytes, name); });
    EXPECT_NE(msg.find(name), std::string::npos) << msg;
    EXPECT_NE(msg.find(what), std::string::npos) << "expected '" << what << "' in: " << msg;
}

std::vector<uint8_t> as_bytes(const std::string& s) { return {s.begin(), s.end()}; }

const std::string standard_header_fmt =
    "ply\nformat binary_little_endian 1.0\nelement vertex %V\nproperty float x\nproperty float y\n"
    "property float z\nelement face %T\nproperty list uchar uint vertex_indices\nend_header\n";

std::string standard_header(uint64_t v, uint64_t t) {
    std::string h = standard_header_fmt;
    h.replace(h.find("%V"), 2, std::to_string(v));
    h.replace(h.find("%T"), 2, std::to_string(t));
    return h;
}

// A standard-layout file: vertices (float LE) then 13-byte faces.
Bytes standard_ply(const std::vector<Vec3>& v, const std::vector<std::vector<uint32_t>>& faces, uint64_t declared_v,
                   uint64_t declared_t) {
    Bytes b;
    b.text(standard_header(declared_v, declared_t));
    for (const Vec3& p : v) b.put(p.x).put(p.y).put(p.z);
    for (const auto& f : faces) {
        b.put(static_cast<uint8_t>(f.size()));
        for (uint32_t i : f) b.put(i);
    }
    return b;
}

Mesh tetra() {
    Mesh m;
    m.name = "tetra";
    m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, -0.0f}, {1.5e-40f, -3.25f, 1e30f}};
    m.indices = {0, 1, 2, 0, 3, 1, 1, 3, 2, 2, 3, 0, 4, 4, 4};
    return m;
}

void expect_same_bits(const Mesh& a, const Mesh& b) {
    ASSERT_EQ(a.vertices.size(), b.vertices.size());
    EXPECT_EQ(0, std::memcmp(a.vertices.data(), b.vertices.data(), a.vertices.size() * sizeof(Vec3)));
    EXPECT_EQ(a.indices, b.indices);
}

std::string scenes_dir() {
    if (const char* env = std::getenv("GROVE_SCENES")) return env;
    return std::string(GROVE_SOURCE_DIR) + "/../shared/scenes";
}

// ---------------------------------------------------------------- PLY, valid input

TEST(Ply, RoundTripWritesTheStandardLayout) {
    const Mesh m = tetra();
    const std::string path = temp_path("tetra.ply");
    grove::write_ply(m, path);
    const std::vector<uint8_t> raw = grove::read_file_bytes(path);
    const std::string header = standard_header(5, 5);
    ASSERT_GE(raw.size(), header.size());
    EXPECT_EQ(std::string(raw.begin(), raw.begin() + header.size()), header);
    EXPECT_EQ(raw.size(), header.size() + 12 * 5 + 13 * 5);

    const Mesh back = grove::load_mesh(path);
    EXPECT_EQ(back.name, "tetra");
    expect_same_bits(m, back);
}

TEST(Ply, RoundTripEmptyMesh) {
    Mesh m;
    const std::string path = temp_path("empty.ply");
    grove::write_ply(m, path);
    const Mesh back = grove::load_mesh(path);
    EXPECT_EQ(back.vertex_count(), 0);
    EXPECT_EQ(back.triangle_count(), 0);
}

TEST(Ply, StandardLayoutWithPolygonTakesTheFan) {
    Bytes b = standard_ply({{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0.5f, 2, 0}},
                           {{0, 1, 2}, {0, 1, 2, 3, 4}, {4, 3, 2}}, 5, 3);
    const Mesh m = grove::parse_ply(b.b, "dir/poly.ply");
    EXPECT_EQ(m.name, "poly");
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{0, 1, 2, 0, 1, 2, 0, 2, 3, 0, 3, 4, 4, 3, 2}));
}

TEST(Ply, AsciiQuadExtraPropertiesAndElements) {
    const std::string text =
        "ply\r\n"
        "format ascii 1.0\n"
        "comment made by hand\n"
        "obj_info nothing here\n"
        "element camera 1\n"
        "property float view_px\n"
        "property list uchar float junk\n"
        "element vertex 5\n"
        "property float nx\n"
        "property double x\n"
        "property uchar red\n"
        "property float y\n"
        "property list ushort int ring\n"
        "property float32 z\n"
        "element edge 2\n"
        "property int vertex1\n"
        "property int vertex2\n"
        "element face 3\n"
        "property uchar flags\n"
        "property list uchar float texcoord\n"
        "property list int uint32 vertex_index\n"
        "end_header\n"
        "7.5 3 1 2 3\n"
        "9 0 255 0 0 0\n"
        "9 +1 255 0 2 5 6 0.0\n"
        "9 1e0 255 1 1 7 1\n"
        "9 0 255 1 3 1 2 3 0\n"
        "9 0.5 255 2 0 -0.5\n"
        "0 1\n1 2\n"
        "1 2 0.5 0.5 4 0 1 2 3\n"
        "2 0 3 2 1 4\n"
        "3 6 0 0 0 0 0 0 5 0 1 2 3 4";
    const Mesh m = grove::parse_ply(as_bytes(text), "quad.ply");
    ASSERT_EQ(m.vertex_count(), 5);
    EXPECT_EQ(m.vertices[1].x, 1.0f);
    EXPECT_EQ(m.vertices[2].y, 1.0f);
    EXPECT_EQ(m.vertices[4].x, 0.5f);
    EXPECT_EQ(m.vertices[4].y, 2.0f);
    EXPECT_EQ(m.vertices[4].z, -0.5f);
    // The quad fans to (0 1 2) (0 2 3), then the triangle, then the pentagon's fan from 0.
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{0, 1, 2, 0, 2, 3, 2, 1, 4, 0, 1, 2, 0, 2, 3, 0, 3, 4}));
}

TEST(Ply, BigEndianWithMixedTypes) {
    Bytes b;
    b.big = true;
    b.text(
        "ply\nformat binary_big_endian 1.0\n"
        "element vertex 4\nproperty short x\nproperty float y\nproperty int z\nproperty uchar alpha\n"
        "element material 2\nproperty list uchar double coeffs\nproperty float shininess\n"
        "element face 2\nproperty list ushort uint16 vertex_indices\nproperty int tag\nend_header\n");
    const int16_t xs[4] = {-3, 4, 5, 300};
    const float ys[4] = {0.25f, -1.5f, 1e-3f, 7.0f};
    const int32_t zs[4] = {100000, -1, 0, 2};
    for (int i = 0; i < 4; ++i) b.put(xs[i]).put(ys[i]).put(zs[i]).put(uint8_t(9));
    b.put(uint8_t(2)).put(1.0).put(2.0).put(3.0f);
    b.put(uint8_t(0)).put(4.0f);
    b.put(uint16_t(3)).put(uint16_t(0)).put(uint16_t(1)).put(uint16_t(2)).put(int32_t(-7));
    b.put(uint16_t(4)).put(uint16_t(3)).put(uint16_t(2)).put(uint16_t(1)).put(uint16_t(0)).put(int32_t(8));
    const Mesh m = grove::parse_ply(b.b, "be.ply");
    ASSERT_EQ(m.vertex_count(), 4);
    for (int i = 0; i < 4; ++i) {
        EXPECT_EQ(m.vertices[i].x, static_cast<float>(xs[i]));
        EXPECT_EQ(m.vertices[i].y, ys[i]);
        EXPECT_EQ(m.vertices[i].z, static_cast<float>(zs[i]));
    }
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{0, 1, 2, 3, 2, 1, 3, 1, 0}));
}

TEST(Ply, BigEndianStandardTypes) {
    Bytes b;
    b.big = true;
    b.text("ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n");
    b.put(1.0f).put(2.0f).put(3.0f).put(-1.0f).put(0.5f).put(0.0f).put(8.0f).put(9.0f).put(10.0f);
    b.put(uint8_t(3)).put(int32_t(2)).put(int32_t(0)).put(int32_t(1));
    const Mesh m = grove::parse_ply(b.b, "be_std.ply");
    ASSERT_EQ(m.vertex_count(), 3);
    EXPECT_EQ(m.vertices[1].x, -1.0f);
    EXPECT_EQ(m.vertices[2].z, 10.0f);
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{2, 0, 1}));
}

TEST(Ply, DoubleCoordinatesAreRoundedToFloat) {
    Bytes b;
    b.text("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
           "property double z\nproperty float64 w\nelement face 1\nproperty list uint8 int32 vertex_indices\n"
           "end_header\n");
    const double vals[9] = {0.1, 1.0 / 3.0, -2.5e-5, 1e20, 3.14159265358979, 7, -0.0, 123456789.123, 2e-45};
    for (int i = 0; i < 3; ++i) b.put(vals[3 * i]).put(vals[3 * i + 1]).put(vals[3 * i + 2]).put(99.0);
    b.put(uint8_t(3)).put(int32_t(0)).put(int32_t(1)).put(int32_t(2));
    const Mesh m = grove::parse_ply(b.b, "doubles.ply");
    ASSERT_EQ(m.vertex_count(), 3);
    for (int i = 0; i < 3; ++i) {
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].x), std::bit_cast<uint32_t>(static_cast<float>(vals[3 * i])));
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].y), std::bit_cast<uint32_t>(static_cast<float>(vals[3 * i + 1])));
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].z), std::bit_cast<uint32_t>(static_cast<float>(vals[3 * i + 2])));
    }
}

TEST(Ply, LittleEndianNormalsAndExtraElementWithList) {
    // Vertex stride 24 (strided path) and a skipped element with a list before the faces.
    Bytes b;
    b.text("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float nx\nproperty float x\n"
           "property float ny\nproperty float y\nproperty float z\nproperty float nz\n"
           "element strip 1\nproperty list int int strip_indices\n"
           "element face 1\nproperty list uchar uint vertex_indices\nproperty uchar r\nend_header\n");
    for (int i = 0; i < 3; ++i) b.put(9.0f).put(float(i)).put(9.0f).put(float(10 + i)).put(float(20 + i)).put(9.0f);
    b.put(int32_t(4)).put(int32_t(0)).put(int32_t(1)).put(int32_t(2)).put(int32_t(0));
    b.put(uint8_t(3)).put(uint32_t(1)).put(uint32_t(2)).put(uint32_t(0)).put(uint8_t(200));
    const Mesh m = grove::parse_ply(b.b, "normals.ply");
    ASSERT_EQ(m.vertex_count(), 3);
    for (int i = 0; i < 3; ++i) {
        EXPECT_EQ(m.vertices[i].x, float(i));
        EXPECT_EQ(m.vertices[i].y, float(10 + i));
        EXPECT_EQ(m.vertices[i].z, float(20 + i));
    }
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{1, 2, 0}));
}

TEST(Ply, FacesBeforeVertices) {
    const std::string text =
        "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
        "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        "3 2 1 0\n0 0 0\n1 0 0\n0 1 0\n";
    const Mesh m = grove::parse_ply(as_bytes(text), "order.ply");
    EXPECT_EQ(m.vertex_count(), 3);
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{2, 1, 0}));
}

// ---------------------------------------------------------------- PLY, rejected input

TEST(PlyErrors, HeaderProblems) {
    expect_ply_error(as_bytes("plx\nformat ascii 1.0\nend_header\n"), "not a PLY file");
    expect_ply_error(as_bytes(""), "not a PLY file");
    expect_ply_error(as_bytes("ply"), "not a PLY file");
    expect_ply_error(as_bytes("ply\nformat binary_middle_endian 1.0\nend_header\n"), "unknown format");
    expect_ply_error(as_bytes("ply\nelement vertex 0\nend_header\n"), "missing format");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"), "missing end_header");
    {
        // Binary data after a header that never ends.
        Bytes b;
        b.text("ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n");
        for (int i = 0; i < 64; ++i) b.put(uint32_t(0x0a0a2020u + i));
        expect_ply_error(b.b, "missing end_header");
    }
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n"),
                     "unknown property type");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex -1\nend_header\n"), "bad element count");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nproperty float x\nend_header\n"), "property before");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nbogus line\nend_header\n"), "unexpected header line");
}

TEST(PlyErrors, MissingCoordinatesOrFaces) {
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty float y\nproperty float z\n"
                              "element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0\n"),
                     "no scalar property 'x'");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
                              "end_header\n"),
                     "no vertex element");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              "property float z\nend_header\n0 0 0\n"),
                     "no face element");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              "property float z\nelement face 0\nproperty list uchar int corners\nend_header\n0 0 0\n"),
                     "no list property vertex_indices");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              "property float z\nelement face 0\nproperty list uchar float vertex_indices\nend_header\n"
                              "0 0 0\n"),
                     "integer type");
}

TEST(PlyErrors, TruncatedBinary) {
    const std::vector<Vec3> v = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    {
        Bytes b = standard_ply(v, {{0, 1, 2}}, 3, 1);
        b.b.resize(b.b.size() - 13 - 5);  // into the vertices
        expect_ply_error(b.b, "truncated");
    }
    {
        Bytes b = standard_ply(v, {{0, 1, 2}, {2, 1, 0}}, 3, 2);
        b.b.resize(b.b.size() - 4);  // into the last face
        expect_ply_error(b.b, "truncated");
    }
    {
        Bytes b = standard_ply(v, {{0, 1, 2}}, 3, 1);
        b.b.back() = 0;
        b.b[b.b.size() - 13] = 255;  // a 255-gon whose indices are not there
        expect_ply_error(b.b, "truncated");
    }
    {
        // The general walker: a face list whose length runs past the end.
        Bytes b;
        b.text("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
               "property float z\nelement face 1\nproperty list uint int vertex_indices\nproperty uchar q\n"
               "end_header\n");
        for (int i = 0; i < 9; ++i) b.put(0.0f);
        b.put(uint32_t(0xFFFFFFFFu)).put(int32_t(0)).put(int32_t(1)).put(int32_t(2)).put(uint8_t(0));
        expect_ply_error(b.b, "truncated");
    }
}

TEST(PlyErrors, EveryPrefixOfAValidFileIsAnError) {
    Bytes bin = standard_ply({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 1}}, {{0, 1, 2}, {0, 1, 2, 3}}, 4, 2);
    const std::string ascii =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element junk 1\nproperty list uchar int j\nelement face 1\nproperty list uchar int vertex_indices\n"
        "end_header\n0 0 0\n1 0 0\n0 1 0\n2 7 7\n3 0 1 2\n";
    for (const std::vector<uint8_t>& full : {bin.b, as_bytes(ascii)}) {
        EXPECT_NO_THROW(grove::parse_ply(full, "full.ply"));
        // (The ASCII file cut before just its final newline would still be whole.)
        for (size_t n = 0; n + 1 < full.size(); ++n) {
            std::vector<uint8_t> cut(full.begin(), full.begin() + n);
            std::string msg = error_of([&] { grove::parse_ply(cut, "cut.ply"); });
            EXPECT_NE(msg.find("cut.ply"), std::string::npos) << n << ": " << msg;
        }
    }
}

// Corrupted bytes anywhere (header digits, counts, indices, list lengths) must give a mesh or a
// grove::Error, never a crash or another exception (run under ASan to check reads).
template <class Parse>
void corrupt_many_times(const std::vector<uint8_t>& good, Parse&& parse, uint32_t seed) {
    static const uint8_t nasty[] = {'0', '9', ' ', '\n', '-', 'e', 0x00, 0x7F, 0x80, 0xFF, 3, 4};
    uint32_t s = seed;
    auto rnd = [&] {
        s = s * 1664525u + 1013904223u;
        return s >> 8;
    };
    for (int iter = 0; iter < 3000; ++iter) {
        std::vector<uint8_t> b = good;
        const int flips = 1 + static_cast<int>(rnd() % 4);
        for (int k = 0; k < flips; ++k) {
            const size_t at = rnd() % b.size();
            b[at] = (rnd() & 1) ? nasty[rnd() % sizeof nasty] : static_cast<uint8_t>(rnd());
        }
        if (rnd() % 8 == 0) b.resize(rnd() % b.size());
        try {
            parse(b);
        } catch (const grove::Error&) {
        } catch (const std::exception& e) {
            ADD_FAILURE() << "iteration " << iter << ": non-grove exception " << e.what();
        }
    }
}

TEST(PlyErrors, RandomCorruptionGivesMeshOrError) {
    Bytes bin = standard_ply({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 1}}, {{0, 1, 2}, {0, 1, 2, 3}, {3, 2, 1}}, 4, 3);
    Bytes be;
    be.big = true;
    be.text("ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty list uchar short l\n"
            "property float y\nproperty int z\nelement face 2\nproperty list ushort int vertex_indices\nend_header\n");
    for (int i = 0; i < 3; ++i) be.put(double(i)).put(uint8_t(1)).put(int16_t(5)).put(float(i)).put(int32_t(i));
    be.put(uint16_t(3)).put(int32_t(0)).put(int32_t(1)).put(int32_t(2));
    be.put(uint16_t(3)).put(int32_t(2)).put(int32_t(1)).put(int32_t(0));
    const std::string ascii =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element junk 1\nproperty list uchar int j\nelement face 2\nproperty list uchar int vertex_indices\n"
        "end_header\n0 0 0\n1 0 0\n0 1 0\n2 7 7\n3 0 1 2\n4 0 1 2 0\n";
    auto parse = [](const std::vector<uint8_t>& b) { grove::parse_ply(b, "fuzz.ply"); };
    corrupt_many_times(bin.b, parse, 1);
    corrupt_many_times(be.b, parse, 2);
    corrupt_many_times(as_bytes(ascii), parse, 3);
}

TEST(PlyErrors, TruncatedAscii) {
    const std::string head =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n";
    expect_ply_error(as_bytes(head + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1\n"), "truncated");
    expect_ply_error(as_bytes(head + "0 0 0\n1 0 0\n0 1\n"), "truncated");
    expect_ply_error(as_bytes(head + "0 0 0\n1 0 0\n0 1 x\n3 0 1 2\n3 0 1 2\n"), "bad number");
}

TEST(PlyErrors, AbsurdCountsFailBeforeAllocating) {
    Bytes b = standard_ply({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}, 1000000000000000ull, 1);
    expect_ply_error(b.b, "declares 1000000000000000");
    Bytes c = standard_ply({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}, 3, 18446744073709551615ull);
    expect_ply_error(c.b, "declares 18446744073709551615");
    expect_ply_error(as_bytes("ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\n"
                              "property float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n"
                              "0 0 0\n"),
                     "declares 99999999999");
    // An element without properties holds no bytes, whatever its count.
    expect_ply_error(as_bytes("ply\nformat binary_little_endian 1.0\nelement nothing 18446744073709551615\n"
                              "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                              "element face 1\nproperty list uchar int vertex_indices\nend_header\n"),
                     "declares 1 entries");
}

TEST(PlyErrors, NonFiniteVerticesNameTheVertex) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    Bytes b = standard_ply({{0, 0, 0}, {1, nan, 0}, {0, 1, 0}}, {{0, 1, 2}}, 3, 1);
    expect_ply_error(b.b, "vertex 1 ");
    Bytes c = standard_ply({{0, 0, 0}, {1, 0, 0}, {0, 1, -inf}}, {{0, 1, 2}}, 3, 1);
    expect_ply_error(c.b, "vertex 2 ");
    const std::string head =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
    expect_ply_error(as_bytes(head + "0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n"), "vertex 1 ");
    expect_ply_error(as_bytes(head + "0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n"), "vertex 2 ");
    expect_ply_error(as_bytes(head + "0 0 0\n1 0 0\n1e39 1 0\n3 0 1 2\n"), "vertex 2 ");
    Bytes d;
    d.text("ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\n"
           "property double z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n");
    d.put(0.0).put(1e300).put(0.0);
    expect_ply_error(d.b, "vertex 0 ");
}

TEST(PlyErrors, BadIndicesNameTheFace) {
    const std::vector<Vec3> v = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    expect_ply_error(standard_ply(v, {{0, 1, 2}, {0, 3, 2}}, 3, 2).b, "face 1 has index 3 out of range");
    expect_ply_error(standard_ply(v, {{0, 1, 2}, {0, 1, 2, 7}}, 3, 2).b, "face 1 has index 7");
    expect_ply_error(standard_ply(v, {{0, 1, 2}, {0, 1}}, 3, 2).b, "face 1 has 2 vertices");
    {
        Bytes b;
        b.text("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
               "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n");
        for (int i = 0; i < 9; ++i) b.put(0.0f);
        b.put(uint8_t(3)).put(int32_t(0)).put(int32_t(-1)).put(int32_t(2));
        expect_ply_error(b.b, "face 0 has a negative index");
    }
    const std::string head =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    expect_ply_error(as_bytes(head + "3 0 -2 1\n"), "face 1 has a negative index");
    expect_ply_error(as_bytes(head + "3 0 3 1\n"), "face 1 has index 3 out of range");
    expect_ply_error(as_bytes(head + "1 0\n"), "face 1 has 1 vertices");
    expect_ply_error(as_bytes(head + "-1 0\n"), "negative list length");
}

TEST(PlyErrors, FileLevelErrorsNameThePath) {
    const std::string missing = temp_path("does_not_exist.ply");
    std::string msg = error_of([&] { grove::load_mesh(missing); });
    EXPECT_NE(msg.find(missing), std::string::npos) << msg;
    msg = error_of([&] { grove::load_mesh(temp_dir() + "/mesh.stl"); });
    EXPECT_NE(msg.find("unknown mesh file extension"), std::string::npos) << msg;
    msg = error_of([&] { grove::load_mesh(temp_dir() + "/mesh.obj.xz"); });
    EXPECT_NE(msg.find(".obj.xz"), std::string::npos) << msg;
    const std::string dir = temp_path("a_dir.ply");
    fs::create_directories(dir);
    msg = error_of([&] { grove::load_mesh(dir); });
    EXPECT_NE(msg.find(dir), std::string::npos) << msg;
    const std::string bad = temp_path("bad_on_disk.ply");
    write_file(bad, std::string("ply\nformat ascii 1.0\n"));
    msg = error_of([&] { grove::load_mesh(bad); });
    EXPECT_NE(msg.find(bad), std::string::npos) << msg;
    msg = error_of([&] { grove::write_ply(tetra(), temp_dir() + "/no/such/dir/x.ply"); });
    EXPECT_NE(msg.find("no/such/dir"), std::string::npos) << msg;
}

// ---------------------------------------------------------------- xz

std::vector<uint8_t> xz_compress(const std::vector<uint8_t>& in) {
    std::vector<uint8_t> out(lzma_stream_buffer_bound(in.size()));
    size_t pos = 0;
    const lzma_ret r = lzma_easy_buffer_encode(0, LZMA_CHECK_CRC64, nullptr, in.data(), in.size(), out.data(), &pos,
                                               out.size());
    EXPECT_EQ(r, LZMA_OK);
    out.resize(pos);
    return out;
}

TEST(Xz, RoundTripThroughLoadMesh) {
    const Mesh m = tetra();
    const std::string plain = temp_path("tetra_xz.ply");
    grove::write_ply(m, plain);
    const std::vector<uint8_t> raw = grove::read_file_bytes(plain);
    const std::string packed = temp_path("tetra_xz.ply.xz");
    write_file(packed, xz_compress(raw));
    EXPECT_EQ(grove::read_file_bytes(packed), raw);
    const Mesh back = grove::load_mesh(packed);
    EXPECT_EQ(back.name, "tetra_xz");
    expect_same_bits(m, back);
}

TEST(Xz, LargeOutputGrowsTheBuffer) {
    std::vector<uint8_t> big(5 << 20);  // past the decoder's first 4 MiB buffer
    uint32_t s = 12345;
    for (size_t i = 0; i < big.size(); ++i) {
        s = s * 1664525u + 1013904223u;
        big[i] = static_cast<uint8_t>((i & 0xFF) ^ ((s >> 28) & 1));
    }
    const std::string packed = temp_path("big.bin.xz");
    write_file(packed, xz_compress(big));
    EXPECT_EQ(grove::read_file_bytes(packed), big);
}

TEST(Xz, CorruptTruncatedAndForeignDataAreErrors) {
    const std::vector<uint8_t> raw = as_bytes(std::string(5000, 'a') + "grove xz test data" + std::string(3000, 'b'));
    const std::vector<uint8_t> packed = xz_compress(raw);
    {
        std::vector<uint8_t> cut(packed.begin(), packed.begin() + packed.size() / 2);
        const std::string p = temp_path("truncated.ply.xz");
        write_file(p, cut);
        std::string msg = error_of([&] { grove::read_file_bytes(p); });
        EXPECT_NE(msg.find(p), std::string::npos) << msg;
        msg = error_of([&] { grove::load_mesh(p); });
        EXPECT_NE(msg.find(p), std::string::npos) << msg;
    }
    {
        std::vector<uint8_t> bad = packed;
        bad[bad.size() / 2] ^= 0x55;
        const std::string p = temp_path("corrupt.ply.xz");
        write_file(p, bad);
        std::string msg = error_of([&] { grove::read_file_bytes(p); });
        EXPECT_NE(msg.find(p), std::string::npos) << msg;
    }
    {
        const std::string p = temp_path("not_xz.ply.xz");
        write_file(p, raw);
        std::string msg = error_of([&] { grove::read_file_bytes(p); });
        EXPECT_NE(msg.find("not an xz file"), std::string::npos) << msg;
    }
    {
        const std::string p = temp_path("empty.ply.xz");
        write_file(p, std::vector<uint8_t>{});
        std::string msg = error_of([&] { grove::read_file_bytes(p); });
        EXPECT_NE(msg.find(p), std::string::npos) << msg;
    }
    {
        std::string msg = error_of([&] { grove::read_file_bytes(temp_path("missing.ply.xz")); });
        EXPECT_NE(msg.find("missing.ply.xz"), std::string::npos) << msg;
    }
}

// ---------------------------------------------------------------- OBJ

TEST(Obj, QuadAndTwoShapesMerge) {
    const std::string p = temp_path("quad.obj");
    write_file(p, std::string("# test\nmtllib missing.mtl\no first\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                              "vn 0 0 1\nf 1//1 2//1 3//1 4//1\no second\nv 5 5 5\nf 1 2 5\nf -1 -3 -4\n"));
    const Mesh m = grove::load_mesh(p);
    EXPECT_EQ(m.name, "quad");
    ASSERT_EQ(m.vertex_count(), 5);
    EXPECT_EQ(m.vertices[4].x, 5.0f);
    ASSERT_EQ(m.triangle_count(), 4);
    // The quad becomes two triangles over its four corners (tinyobjloader picks the diagonal).
    std::vector<int> seen(4, 0);
    for (int k = 0; k < 6; ++k) {
        ASSERT_LT(m.indices[k], 4u);
        seen[m.indices[k]]++;
    }
    for (int c : seen) EXPECT_GE(c, 1);
    EXPECT_EQ(std::vector<uint32_t>(m.indices.begin() + 6, m.indices.end()),
              (std::vector<uint32_t>{0, 1, 4, 4, 2, 1}));
}

TEST(Obj, Errors) {
    const std::string missing = temp_path("missing.obj");
    std::string msg = error_of([&] { grove::load_mesh(missing); });
    EXPECT_NE(msg.find(missing), std::string::npos) << msg;

    const std::string range = temp_path("range.obj");
    write_file(range, std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n"));
    msg = error_of([&] { grove::load_mesh(range); });
    EXPECT_NE(msg.find(range), std::string::npos) << msg;

    const std::string range_quad = temp_path("range_quad.obj");
    write_file(range_quad, std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 7\n"));
    msg = error_of([&] { grove::load_mesh(range_quad); });
    EXPECT_NE(msg.find(range_quad), std::string::npos) << msg;

    const std::string zero = temp_path("zero.obj");
    write_file(zero, std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"));
    msg = error_of([&] { grove::load_mesh(zero); });
    EXPECT_NE(msg.find(zero), std::string::npos) << msg;

    const std::string huge = temp_path("huge.obj");
    write_file(huge, std::string("v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n"));
    msg = error_of([&] { grove::load_mesh(huge); });
    EXPECT_NE(msg.find("vertex 1"), std::string::npos) << msg;
}

// ---------------------------------------------------------------- TRII instances

struct InstBuilder {
    Bytes b;
    InstBuilder& header(uint64_t nmesh, uint32_t version = 1) {
        b.text("TRII").put(version).put(nmesh);
        return *this;
    }
    InstBuilder& mesh(const std::vector<float>& pos, const std::vector<uint32_t>& idx) {
        b.put(uint64_t(pos.size() / 3)).put(uint64_t(idx.size() / 3));
        for (float f : pos) b.put(f);
        for (uint32_t i : idx) b.put(i);
        return *this;
    }
    InstBuilder& places(uint64_t n) {
        b.put(n);
        return *this;
    }
    InstBuilder& place(uint32_t mesh, const std::vector<float>& m) {
        b.put(mesh);
        for (float f : m) b.put(f);
        return *this;
    }
};

const std::vector<float> mesh0_pos = {0, 0, 0, 1, 0, 0, 0, 1, 0};
const std::vector<uint32_t> mesh0_idx = {0, 1, 2};
const std::vector<float> mesh1_pos = {0.1f, 0.2f, 0.3f, 1, 0, -0.0f, 1, 1, 0, 0, 1, 0.7f};
const std::vector<uint32_t> mesh1_idx = {0, 1, 2, 0, 2, 3};
const std::vector<float> identity = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
const std::vector<float> scale_move = {2, 0, 0, 10, 0, 0.5f, 0.25f, -1, 0.1f, 0, 3, 0.3f};
const std::vector<float> mirror = {-1, 0, 0, 0.5f, 0, 1, 0, 0, 0, 0, 1, 7};

InstBuilder three_placements() {
    InstBuilder ib;
    ib.header(2).mesh(mesh0_pos, mesh0_idx).mesh(mesh1_pos, mesh1_idx).places(3);
    ib.place(1, identity).place(0, scale_move).place(1, mirror);
    return ib;
}

// The tool's arithmetic: float64 products summed left to right, plus the translation.
Vec3 transform(const std::vector<float>& m, const float* p) {
    auto row = [&](int r) {
        return static_cast<float>(double(p[0]) * double(m[4 * r]) + double(p[1]) * double(m[4 * r + 1]) +
                                  double(p[2]) * double(m[4 * r + 2]) + double(m[4 * r + 3]));
    };
    return Vec3{row(0), row(1), row(2)};
}

TEST(Inst, FlattensLikeTheTool) {
    const Mesh m = grove::parse_inst(three_placements().b.b, "dir/tiny.inst");
    EXPECT_EQ(m.name, "tiny");
    ASSERT_EQ(m.vertex_count(), 4 + 3 + 4);
    ASSERT_EQ(m.triangle_count(), 2 + 1 + 2);
    std::vector<Vec3> want;
    for (int i = 0; i < 4; ++i) want.push_back(Vec3{mesh1_pos[3 * i], mesh1_pos[3 * i + 1], mesh1_pos[3 * i + 2]});
    for (int i = 0; i < 3; ++i) want.push_back(transform(scale_move, &mesh0_pos[3 * i]));
    for (int i = 0; i < 4; ++i) want.push_back(transform(mirror, &mesh1_pos[3 * i]));
    for (int i = 0; i < 11; ++i) {
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].x), std::bit_cast<uint32_t>(want[i].x)) << i;
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].y), std::bit_cast<uint32_t>(want[i].y)) << i;
        EXPECT_EQ(std::bit_cast<uint32_t>(m.vertices[i].z), std::bit_cast<uint32_t>(want[i].z)) << i;
    }
    // The identity placement keeps -0.0 bit for bit (the tool copies it).
    EXPECT_TRUE(std::signbit(m.vertices[1].z));
    EXPECT_EQ(m.vertices[8].x, -0.5f);  // mirrored: -1 * 1 + 0.5
    // Identity, then mesh 0 at base 4, then the mirror at base 7 with (a, b, c) -> (a, c, b).
    EXPECT_EQ(m.indices, (std::vector<uint32_t>{0, 1, 2, 0, 2, 3, 4, 5, 6, 7, 9, 8, 7, 10, 9}));
}

TEST(Inst, LoadsFromDiskPlainAndXz) {
    const std::vector<uint8_t> raw = three_placements().b.b;
    const Mesh ref = grove::parse_inst(raw, "ref.inst");
    const std::string plain = temp_path("scene.inst");
    write_file(plain, raw);
    const std::string packed = temp_path("scene_xz.inst.xz");
    write_file(packed, xz_compress(raw));
    const Mesh a = grove::load_mesh(plain), b = grove::load_mesh(packed);
    EXPECT_EQ(a.name, "scene");
    EXPECT_EQ(b.name, "scene_xz");
    expect_same_bits(ref, a);
    expect_same_bits(ref, b);
}

TEST(Inst, ManyPlacementsAcrossThreadChunks) {
    // Enough vertices to split into many parallel chunks, with placement boundaries inside
    // them and empty meshes in between.
    std::vector<float> pos;
    std::vector<uint32_t> idx;
    for (uint32_t i = 0; i < 1000; ++i) {
        pos.insert(pos.end(), {float(i), float(i % 7), -float(i)});
        if (i >= 2) idx.insert(idx.end(), {i - 2, i - 1, i});
    }
    InstBuilder ib;
    ib.header(2).mesh(pos, idx).mesh({}, {}).places(120);
    for (uint32_t p = 0; p < 120; ++p) {
        const float s = (p % 3 == 0) ? -1.0f : 1.0f;
        ib.place(p % 2, {s, 0, 0, float(p), 0, 1, 0, 0, 0, 0, 1, 0});
    }
    const Mesh m = grove::parse_inst(ib.b.b, "many.inst");
    ASSERT_EQ(m.vertex_count(), 60 * 1000);
    ASSERT_EQ(m.triangle_count(), 60 * 998);
    uint32_t base = 0;
    size_t t = 0;
    for (uint32_t p = 0; p < 120; p += 2) {
        const bool mirrored = p % 3 == 0;
        for (uint32_t i = 0; i < 1000; ++i) {
            const Vec3& v = m.vertices[base + i];
            ASSERT_EQ(v.x, (mirrored ? -float(i) : float(i)) + float(p));
            ASSERT_EQ(v.z, -float(i));
        }
        for (uint32_t i = 2; i < 1000; ++i, ++t) {
            const uint32_t* tri = &m.indices[3 * t];
            ASSERT_EQ(tri[0], base + i - 2);
            ASSERT_EQ(tri[1], base + (mirrored ? i : i - 1));
            ASSERT_EQ(tri[2], base + (mirrored ? i - 1 : i));
        }
        base += 1000;
    }
}

void expect_inst_error(const std::vector<uint8_t>& bytes, const std::string& what) {
    std::string msg = error_of([&] { grove::parse_inst(bytes, "bad.inst"); });
    EXPECT_NE(msg.find("bad.inst"), std::string::npos) << msg;
    EXPECT_NE(msg.find(what), std::string::npos) << "expected '" << what << "' in: " << msg;
}

TEST(InstErrors, Rejected) {
    {
        InstBuilder ib;
        ib.b.text("TRIX").put(uint32_t(1)).put(uint64_t(0)).put(uint64_t(0));
        expect_inst_error(ib.b.b, "not a TRII file");
    }
    {
        InstBuilder ib;
        ib.header(0, 2).places(0);
        expect_inst_error(ib.b.b, "version 2");
    }
    {
        InstBuilder ib;
        ib.header(1).mesh(mesh0_pos, {0, 1, 3}).places(0);
        expect_inst_error(ib.b.b, "mesh 0 has index 3");
    }
    {
        InstBuilder ib;
        ib.header(1).mesh(mesh0_pos, mesh0_idx).places(1).place(1, identity);
        expect_inst_error(ib.b.b, "refers to mesh 1 of 1");
    }
    {
        InstBuilder ib = three_placements();
        ib.b.put(uint8_t(0));
        expect_inst_error(ib.b.b, "1 trailing bytes");
    }
    {
        InstBuilder ib;
        ib.header(1).mesh(mesh0_pos, mesh0_idx).places(1).place(0, {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, NAN});
        expect_inst_error(ib.b.b, "non-finite matrix");
    }
    {
        InstBuilder ib;
        ib.header(uint64_t(1) << 60).places(0);
        expect_inst_error(ib.b.b, "mesh count");
    }
    {
        InstBuilder ib;
        ib.header(1);
        ib.b.put(uint64_t(1) << 62).put(uint64_t(1));
        expect_inst_error(ib.b.b, "overflow");
    }
    {
        InstBuilder ib;
        ib.header(1);
        ib.b.put(uint64_t(1000)).put(uint64_t(1));
        expect_inst_error(ib.b.b, "truncated");
    }
    {
        InstBuilder ib;
        ib.header(1).mesh(mesh0_pos, mesh0_idx).places(uint64_t(1) << 58);
        expect_inst_error(ib.b.b, "truncated");
    }
    {
        // A vertex that the placement pushes past float range.
        InstBuilder ib;
        ib.header(1).mesh({0, 0, 0, 3e38f, 0, 0, 0, 1, 0}, mesh0_idx).places(1);
        ib.place(0, {1e10f, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0});
        expect_inst_error(ib.b.b, "vertex 1 (placement 0");
    }
    {
        // 70,000 placements of a 70,000-vertex mesh flatten to more than 2^32 vertices.
        InstBuilder ib;
        std::vector<float> pos(3 * 70000, 0.0f);
        ib.header(1).mesh(pos, {}).places(70000);
        for (int p = 0; p < 70000; ++p) ib.place(0, identity);
        expect_inst_error(ib.b.b, "32-bit indices");
    }
    corrupt_many_times(three_placements().b.b, [](const std::vector<uint8_t>& b) { grove::parse_inst(b, "fuzz.inst"); }, 4);
    // Every prefix of a valid file is an error.
    const std::vector<uint8_t> full = three_placements().b.b;
    for (size_t n = 0; n < full.size(); ++n) {
        std::vector<uint8_t> cut(full.begin(), full.begin() + n);
        std::string msg = error_of([&] { grove::parse_inst(cut, "cut.inst"); });
        EXPECT_NE(msg.find("cut.inst"), std::string::npos) << n << ": " << msg;
    }
}

// ---------------------------------------------------------------- the shared scenes

TEST(SceneFiles, Bunny) {
    const std::string path = scenes_dir() + "/bunny_69k.ply";
    if (!fs::exists(path)) GTEST_SKIP() << "no scenes folder at " << scenes_dir() << " (set GROVE_SCENES)";
    const Mesh m = grove::load_mesh(path);
    EXPECT_EQ(m.name, "bunny_69k");
    EXPECT_EQ(m.triangle_count(), 69451);
    EXPECT_EQ(m.vertex_count(), 35947);
    // Bounds from the folder's README (rounded there to 4 digits).
    Vec3 lo = m.vertices[0], hi = m.vertices[0];
    for (const Vec3& v : m.vertices) {
        lo = Vec3{std::min(lo.x, v.x), std::min(lo.y, v.y), std::min(lo.z, v.z)};
        hi = Vec3{std::max(hi.x, v.x), std::max(hi.y, v.y), std::max(hi.z, v.z)};
    }
    EXPECT_NEAR(lo.x, -0.09469, 1e-4);
    EXPECT_NEAR(lo.y, 0.03299, 1e-4);
    EXPECT_NEAR(hi.y, 0.1873, 1e-4);
    EXPECT_NEAR(hi.z, 0.0588, 1e-4);

    // write_ply reproduces the scene file byte for byte.
    const std::string copy = temp_path("bunny_copy.ply");
    grove::write_ply(m, copy);
    EXPECT_EQ(grove::read_file_bytes(copy), grove::read_file_bytes(path));
}

}  // namespace
