// PLY reader and writer, and load_mesh's dispatch by extension.
//
// The reader trusts nothing in the file: every count is checked against the bytes that follow
// the header before anything is allocated, and every read is bounds-checked. The standard scene
// layout (float x, y, z; "list uchar uint vertex_indices") takes a memcpy for the vertices and a
// tight loop over 13-byte faces.
#include <algorithm>
#include <bit>
#include <cfloat>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {
namespace {

static_assert(sizeof(Vec3) == 12, "Vec3 must be three packed floats for the vertex memcpy");

constexpr bool host_is_big_endian = std::endian::native == std::endian::big;

bool iends_with(std::string_view s, std::string_view suffix) {
    if (s.size() < suffix.size()) return false;
    for (size_t i = 0; i < suffix.size(); ++i) {
        char a = s[s.size() - suffix.size() + i];
        if (a >= 'A' && a <= 'Z') a = static_cast<char>(a - 'A' + 'a');
        if (a != suffix[i]) return false;
    }
    return true;
}

// "dir/crown_3.5m.ply.xz" -> "crown_3.5m": only known extensions are stripped, since scene
// names may contain dots.
std::string mesh_stem(const std::string& path) {
    const size_t slash = path.find_last_of("/\\");
    std::string_view s(path);
    if (slash != std::string::npos) s.remove_prefix(slash + 1);
    if (iends_with(s, ".xz")) s.remove_suffix(3);
    for (std::string_view ext : {".ply", ".obj", ".inst"})
        if (iends_with(s, ext)) {
            s.remove_suffix(ext.size());
            break;
        }
    return std::string(s);
}

enum class Scalar : uint8_t { i8, u8, i16, u16, i32, u32, f32, f64 };
enum class Format { ascii, binary_le, binary_be };

int scalar_size(Scalar t) {
    switch (t) {
        case Scalar::i8: case Scalar::u8: return 1;
        case Scalar::i16: case Scalar::u16: return 2;
        case Scalar::i32: case Scalar::u32: case Scalar::f32: return 4;
        case Scalar::f64: return 8;
    }
    return 0;
}

bool is_integer(Scalar t) { return t != Scalar::f32 && t != Scalar::f64; }

bool parse_scalar(std::string_view s, Scalar& t) {
    struct Name {
        std::string_view name;
        Scalar type;
    };
    static constexpr Name names[] = {
        {"char", Scalar::i8},     {"int8", Scalar::i8},     {"uchar", Scalar::u8},
        {"uint8", Scalar::u8},    {"short", Scalar::i16},   {"int16", Scalar::i16},
        {"ushort", Scalar::u16},  {"uint16", Scalar::u16},  {"int", Scalar::i32},
        {"int32", Scalar::i32},   {"uint", Scalar::u32},    {"uint32", Scalar::u32},
        {"float", Scalar::f32},   {"float32", Scalar::f32}, {"double", Scalar::f64},
        {"float64", Scalar::f64},
    };
    for (const Name& n : names)
        if (n.name == s) {
            t = n.type;
            return true;
        }
    return false;
}

struct Property {
    std::string name;
    bool is_list = false;
    Scalar count_type = Scalar::u8;  // lists only
    Scalar type = Scalar::f32;       // the scalar, or a list's items
};

struct Element {
    std::string name;
    uint64_t count = 0;
    std::vector<Property> props;

    bool all_scalar() const {
        return std::none_of(props.begin(), props.end(), [](const Property& p) { return p.is_list; });
    }
    uint64_t fixed_stride() const {  // bytes of one entry when all_scalar()
        uint64_t s = 0;
        for (const Property& p : props) s += p.is_list ? 0 : scalar_size(p.type);
        return s;
    }
};

struct Header {
    Format format = Format::ascii;
    std::vector<Element> elements;
    size_t data_offset = 0;
};

std::vector<std::string_view> split_words(std::string_view line) {
    std::vector<std::string_view> out;
    size_t i = 0;
    while (i < line.size()) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
        size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
        if (j > i) out.push_back(line.substr(i, j - i));
        i = j;
    }
    return out;
}

[[noreturn]] void fail(const std::string& name, const std::string& problem) { throw Error(name + ": " + problem); }

Header parse_header(const std::vector<uint8_t>& bytes, const std::string& name) {
    std::string_view all(reinterpret_cast<const char*>(bytes.data()), bytes.size());
    Header h;
    size_t pos = 0;
    bool have_format = false, done = false;
    int line_no = 0;
    while (!done) {
        size_t nl = all.find('\n', pos);
        // The last line may lack its newline (an empty ASCII mesh ending in "end_header").
        const size_t line_end = nl == std::string_view::npos ? all.size() : nl;
        std::string_view line = all.substr(pos, line_end - pos);
        if (nl == std::string_view::npos && line_no == 0) fail(name, "not a PLY file (missing the 'ply' magic line)");
        if (nl == std::string_view::npos && line != "end_header" && line != "end_header\r")
            fail(name, "missing end_header (the header runs to the end of the file)");
        nl = line_end;
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        pos = std::min(nl + 1, all.size());
        if (line_no++ == 0) {
            if (line != "ply") fail(name, "not a PLY file (missing the 'ply' magic line)");
            continue;
        }
        std::vector<std::string_view> w = split_words(line);
        if (w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
        const std::string shown = line.size() > 80 ? std::string(line.substr(0, 80)) + "..." : std::string(line);
        const std::string where = " in header line " + std::to_string(line_no) + " '" + shown + "'";
        if (w[0] == "format") {
            if (w.size() < 2) fail(name, "format without a name" + where);
            if (w[1] == "ascii") h.format = Format::ascii;
            else if (w[1] == "binary_little_endian") h.format = Format::binary_le;
            else if (w[1] == "binary_big_endian") h.format = Format::binary_be;
            else fail(name, "unknown format '" + std::string(w[1]) + "'");
            have_format = true;
        } else if (w[0] == "element") {
            if (w.size() != 3) fail(name, "malformed element" + where);
            Element e;
            e.name = std::string(w[1]);
            auto [p, ec] = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
            if (ec != std::errc() || p != w[2].data() + w[2].size())
                fail(name, "bad element count '" + std::string(w[2]) + "'" + where);
            for (const Element& o : h.elements)
                if (o.name == e.name) fail(name, "duplicate element '" + e.name + "'");
            h.elements.push_back(std::move(e));
        } else if (w[0] == "property") {
            if (h.elements.empty()) fail(name, "property before any element" + where);
            Property p;
            if (w.size() == 5 && w[1] == "list") {
                p.is_list = true;
                if (!parse_scalar(w[2], p.count_type) || !parse_scalar(w[3], p.type))
                    fail(name, "unknown property type" + where);
                if (!is_integer(p.count_type)) fail(name, "list count type must be an integer" + where);
                p.name = std::string(w[4]);
            } else if (w.size() == 3) {
                if (!parse_scalar(w[1], p.type)) fail(name, "unknown property type" + where);
                p.name = std::string(w[2]);
            } else {
                fail(name, "malformed property" + where);
            }
            h.elements.back().props.push_back(std::move(p));
        } else if (w[0] == "end_header") {
            done = true;
        } else {
            // Binary data read as header lines usually means the header never ended.
            if (all.find("end_header") == std::string_view::npos)
                fail(name, "missing end_header (no end_header line in the file)");
            fail(name, "unexpected header line " + std::to_string(line_no) + " '" + shown + "'");
        }
    }
    if (!have_format) fail(name, "missing format line");
    h.data_offset = pos;
    return h;
}

uint16_t bswap(uint16_t v) { return __builtin_bswap16(v); }
uint32_t bswap(uint32_t v) { return __builtin_bswap32(v); }
uint64_t bswap(uint64_t v) { return __builtin_bswap64(v); }

template <class U>
U load_bits(const uint8_t* p, bool swap) {
    U v;
    std::memcpy(&v, p, sizeof v);
    if constexpr (sizeof(U) > 1)
        if (swap) v = bswap(v);
    return v;
}

int64_t load_int(const uint8_t* p, Scalar t, bool swap) {
    switch (t) {
        case Scalar::i8: return static_cast<int8_t>(p[0]);
        case Scalar::u8: return p[0];
        case Scalar::i16: return static_cast<int16_t>(load_bits<uint16_t>(p, swap));
        case Scalar::u16: return load_bits<uint16_t>(p, swap);
        case Scalar::i32: return static_cast<int32_t>(load_bits<uint32_t>(p, swap));
        case Scalar::u32: return load_bits<uint32_t>(p, swap);
        default: return 0;  // float types are rejected where an integer is needed
    }
}

double load_real(const uint8_t* p, Scalar t, bool swap) {
    switch (t) {
        case Scalar::f32: return std::bit_cast<float>(load_bits<uint32_t>(p, swap));
        case Scalar::f64: return std::bit_cast<double>(load_bits<uint64_t>(p, swap));
        default: return static_cast<double>(load_int(p, t, swap));
    }
}

// Doubles beyond float range become NaN so that the finiteness check reports them (a plain
// cast would be undefined behaviour).
float narrow(double d) {
    return std::fabs(d) <= FLT_MAX ? static_cast<float>(d) : std::numeric_limits<float>::quiet_NaN();
}

int find_prop(const Element& e, std::string_view n) {
    for (size_t i = 0; i < e.props.size(); ++i)
        if (e.props[i].name == n) return static_cast<int>(i);
    return -1;
}

// What the parser needs to know about the two elements it keeps.
struct Layout {
    int vertex_elem = -1, face_elem = -1;
    int px = -1, py = -1, pz = -1;  // property indices in the vertex element
    int plist = -1;                 // property index of the face index list
    uint64_t vertex_count = 0, face_count = 0;
};

Layout find_layout(const Header& h, const std::string& name) {
    Layout L;
    for (size_t i = 0; i < h.elements.size(); ++i) {
        if (h.elements[i].name == "vertex") L.vertex_elem = static_cast<int>(i);
        if (h.elements[i].name == "face") L.face_elem = static_cast<int>(i);
    }
    if (L.vertex_elem < 0) fail(name, "no vertex element (missing x, y, z)");
    const Element& v = h.elements[L.vertex_elem];
    int* slots[3] = {&L.px, &L.py, &L.pz};
    const char* axes[3] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
        *slots[a] = find_prop(v, axes[a]);
        if (*slots[a] < 0 || v.props[*slots[a]].is_list)
            fail(name, std::string("vertex element has no scalar property '") + axes[a] + "'");
    }
    if (L.face_elem < 0) fail(name, "no face element (missing the face list)");
    const Element& f = h.elements[L.face_elem];
    for (size_t i = 0; i < f.props.size(); ++i)
        if (f.props[i].is_list && (f.props[i].name == "vertex_indices" || f.props[i].name == "vertex_index")) {
            L.plist = static_cast<int>(i);
            break;
        }
    if (L.plist < 0) fail(name, "face element has no list property vertex_indices or vertex_index");
    if (!is_integer(f.props[L.plist].type)) fail(name, "face vertex indices must have an integer type");
    L.vertex_count = v.count;
    L.face_count = f.count;
    // Indices are uint32: more vertices than that could not be addressed.
    if (L.vertex_count > (uint64_t(1) << 32)) fail(name, "too many vertices (" + std::to_string(v.count) + ")");
    return L;
}

// Rejects counts that cannot fit in the bytes after the header, before anything is allocated.
// Binary: every entry needs its fixed-size properties and the count field of each list. ASCII:
// every value needs a token and a separator. (Short faces are left to the reader, which names
// them.)
void check_sizes(const Header& h, uint64_t remaining, const std::string& name) {
    uint64_t need = 0;
    for (size_t i = 0; i < h.elements.size(); ++i) {
        const Element& e = h.elements[i];
        uint64_t per = 0;
        for (const Property& p : e.props) {
            if (h.format == Format::ascii) per += 1;
            else per += scalar_size(p.is_list ? p.count_type : p.type);
        }
        if (h.format == Format::ascii) per *= 2;  // a token and a separator
        uint64_t bytes;
        if (__builtin_mul_overflow(e.count, per, &bytes) || __builtin_add_overflow(need, bytes, &need) ||
            need > remaining + (h.format == Format::ascii ? 1 : 0))
            fail(name, "element '" + e.name + "' declares " + std::to_string(e.count) +
                           " entries, more than the " + std::to_string(remaining) +
                           " bytes after the header can hold (truncated file or corrupt count)");
    }
}

// Output indices with amortised growth: sized for all-triangle faces up front, grown only for
// polygons.
struct IndexSink {
    std::vector<uint32_t>& out;
    size_t used = 0;

    uint32_t* room(size_t n) {
        if (out.size() - used < n) out.resize(std::max(out.size() * 2, used + n));
        uint32_t* p = out.data() + used;
        used += n;
        return p;
    }
};

struct FaceChecker {
    const std::string& name;
    uint64_t vertex_count;

    [[noreturn]] void bad_index(uint64_t face, int64_t idx) const {
        if (idx < 0) fail(name, "face " + std::to_string(face) + " has a negative index " + std::to_string(idx));
        fail(name, "face " + std::to_string(face) + " has index " + std::to_string(idx) +
                       " out of range (" + std::to_string(vertex_count) + " vertices)");
    }
    uint32_t check(uint64_t face, int64_t idx) const {
        if (idx < 0 || static_cast<uint64_t>(idx) >= vertex_count) bad_index(face, idx);
        return static_cast<uint32_t>(idx);
    }
    void check_n(uint64_t face, int64_t n) const {
        if (n < 3) fail(name, "face " + std::to_string(face) + " has " + std::to_string(n) + " vertices (need at least 3)");
    }
};

// Fan triangulation of an n-gon whose indices come from `get(k)`.
template <class Get>
void emit_polygon(IndexSink& sink, const FaceChecker& fc, uint64_t face, int64_t n, Get&& get) {
    fc.check_n(face, n);
    uint32_t first = fc.check(face, get(0));
    uint32_t prev = fc.check(face, get(1));
    uint32_t* dst = sink.room(3 * static_cast<size_t>(n - 2));
    for (int64_t k = 2; k < n; ++k) {
        uint32_t cur = fc.check(face, get(k));
        *dst++ = first;
        *dst++ = prev;
        *dst++ = cur;
        prev = cur;
    }
}

const char* role_word(int role) { return role == 1 ? "vertex" : role == 2 ? "face" : "entry"; }

[[noreturn]] void truncated(const std::string& name, const Element& e, int role, uint64_t i) {
    fail(name, "truncated: the " + e.name + " section ends at " + role_word(role) + " " + std::to_string(i) +
                   " of " + std::to_string(e.count));
}

void read_binary(const Header& h, const Layout& L, const std::vector<uint8_t>& bytes, const std::string& name,
                 Mesh& mesh) {
    const bool swap = (h.format == Format::binary_be) != host_is_big_endian;
    const uint8_t* p = bytes.data() + h.data_offset;
    const uint8_t* const end = bytes.data() + bytes.size();
    FaceChecker fc{name, L.vertex_count};
    IndexSink sink{mesh.indices};

    for (size_t ei = 0; ei < h.elements.size(); ++ei) {
        const Element& e = h.elements[ei];
        const int role = static_cast<int>(ei) == L.vertex_elem ? 1 : static_cast<int>(ei) == L.face_elem ? 2 : 0;
        const size_t left = static_cast<size_t>(end - p);

        if (e.all_scalar()) {
            // Fixed-size entries: one bounds check for the whole element.
            const uint64_t stride = e.fixed_stride();
            if (stride != 0 && e.count > left / stride) truncated(name, e, role, left / stride);
            if (role == 1) {
                const Property &X = e.props[L.px], &Y = e.props[L.py], &Z = e.props[L.pz];
                size_t ox = 0, oy = 0, oz = 0, off = 0;
                for (size_t k = 0; k < e.props.size(); ++k) {
                    if (static_cast<int>(k) == L.px) ox = off;
                    if (static_cast<int>(k) == L.py) oy = off;
                    if (static_cast<int>(k) == L.pz) oz = off;
                    off += scalar_size(e.props[k].type);
                }
                mesh.vertices.resize(e.count);
                if (!swap && stride == 12 && X.type == Scalar::f32 && Y.type == Scalar::f32 &&
                    Z.type == Scalar::f32 && ox == 0 && oy == 4 && oz == 8) {
                    if (e.count) std::memcpy(mesh.vertices.data(), p, e.count * 12);
                } else {
                    for (uint64_t i = 0; i < e.count; ++i) {
                        const uint8_t* q = p + i * stride;
                        mesh.vertices[i] = Vec3{narrow(load_real(q + ox, X.type, swap)),
                                                narrow(load_real(q + oy, Y.type, swap)),
                                                narrow(load_real(q + oz, Z.type, swap))};
                    }
                }
            }
            p += e.count * stride;
            continue;
        }

        if (role == 1) mesh.vertices.resize(e.count);
        if (role == 2) {
            // Room for all-triangle faces, as far as the bytes left can hold them; more only
            // if there are polygons.
            const Property& lp = e.props[L.plist];
            const uint64_t tri_bytes = scalar_size(lp.count_type) + 3 * scalar_size(lp.type);
            mesh.indices.resize(3 * std::min<uint64_t>(e.count, left / tri_bytes));
            const bool is32 = lp.type == Scalar::u32 || lp.type == Scalar::i32;
            if (e.props.size() == 1 && scalar_size(lp.count_type) == 1 && is32) {
                // The standard layout: a byte count and 32-bit indices, 13 bytes a triangle.
                const bool sign = lp.type == Scalar::i32;
                const bool scount = lp.count_type == Scalar::i8;
                const uint64_t nv = L.vertex_count;
                for (uint64_t f = 0; f < e.count; ++f) {
                    if (p == end) truncated(name, e, role, f);
                    const int64_t n = scount ? static_cast<int8_t>(p[0]) : p[0];
                    if (n == 3 && end - p >= 13) {
                        uint32_t a = load_bits<uint32_t>(p + 1, swap), b = load_bits<uint32_t>(p + 5, swap),
                                 c = load_bits<uint32_t>(p + 9, swap);
                        // Unsigned compare also rejects negative int32 values; sort out which below.
                        if (a >= nv || b >= nv || c >= nv) {
                            for (uint32_t v : {a, b, c}) {
                                int64_t idx = sign ? static_cast<int64_t>(static_cast<int32_t>(v)) : v;
                                fc.check(f, idx);
                            }
                        }
                        uint32_t* dst = sink.room(3);
                        dst[0] = a;
                        dst[1] = b;
                        dst[2] = c;
                        p += 13;
                        continue;
                    }
                    fc.check_n(f, n);
                    if (static_cast<uint64_t>(end - p - 1) / 4 < static_cast<uint64_t>(n)) truncated(name, e, role, f);
                    const uint8_t* q = p + 1;
                    emit_polygon(sink, fc, f, n, [&](int64_t k) { return load_int(q + 4 * k, lp.type, swap); });
                    p = q + 4 * n;
                }
                continue;
            }
        }

        // General walk: entry by entry, property by property.
        for (uint64_t i = 0; i < e.count; ++i) {
            float xyz[3] = {0, 0, 0};
            for (size_t k = 0; k < e.props.size(); ++k) {
                const Property& pr = e.props[k];
                if (!pr.is_list) {
                    const size_t sz = scalar_size(pr.type);
                    if (static_cast<size_t>(end - p) < sz) truncated(name, e, role, i);
                    if (role == 1) {
                        const int kk = static_cast<int>(k);
                        const int axis = kk == L.px ? 0 : kk == L.py ? 1 : kk == L.pz ? 2 : -1;
                        if (axis >= 0) xyz[axis] = narrow(load_real(p, pr.type, swap));
                    }
                    p += sz;
                    continue;
                }
                const size_t cs = scalar_size(pr.count_type), is = scalar_size(pr.type);
                if (static_cast<size_t>(end - p) < cs) truncated(name, e, role, i);
                const int64_t n = load_int(p, pr.count_type, swap);
                p += cs;
                if (n < 0) fail(name, "negative list length " + std::to_string(n) + " in " + e.name + " " + std::to_string(i));
                if (static_cast<uint64_t>(end - p) / is < static_cast<uint64_t>(n)) truncated(name, e, role, i);
                if (role == 2 && static_cast<int>(k) == L.plist) {
                    const uint8_t* q = p;
                    emit_polygon(sink, fc, i, n, [&](int64_t j) { return load_int(q + is * j, pr.type, swap); });
                }
                p += is * n;
            }
            if (role == 1) mesh.vertices[i] = Vec3{xyz[0], xyz[1], xyz[2]};
        }
    }
    mesh.indices.resize(sink.used);
}

// Whitespace-separated tokens of the ASCII body.
struct Tokens {
    const char* p;
    const char* end;

    bool next(std::string_view& tok) {
        while (p < end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r' || *p == '\f' || *p == '\v')) ++p;
        if (p == end) return false;
        const char* s = p;
        while (p < end && !(*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r' || *p == '\f' || *p == '\v')) ++p;
        tok = std::string_view(s, static_cast<size_t>(p - s));
        return true;
    }
};

bool parse_int_token(std::string_view t, int64_t& v) {
    const char* b = t.data();
    const char* e = b + t.size();
    if (b < e && *b == '+') ++b;
    auto [q, ec] = std::from_chars(b, e, v);
    return ec == std::errc() && q == e;
}

bool parse_real_token(std::string_view t, double& v) {
    const char* b = t.data();
    const char* e = b + t.size();
    if (b < e && *b == '+') ++b;
    auto [q, ec] = std::from_chars(b, e, v);
    // Out-of-range values become infinities so that the finiteness check names the vertex.
    if (ec == std::errc::result_out_of_range && q == e) {
        v = std::numeric_limits<double>::infinity();
        return true;
    }
    return ec == std::errc() && q == e;
}

void read_ascii(const Header& h, const Layout& L, const std::vector<uint8_t>& bytes, const std::string& name,
                Mesh& mesh) {
    const char* base = reinterpret_cast<const char*>(bytes.data());
    Tokens tk{base + h.data_offset, base + bytes.size()};
    FaceChecker fc{name, L.vertex_count};
    IndexSink sink{mesh.indices};
    std::vector<int64_t> poly;
    std::string_view tok;

    for (size_t ei = 0; ei < h.elements.size(); ++ei) {
        const Element& e = h.elements[ei];
        const int role = static_cast<int>(ei) == L.vertex_elem ? 1 : static_cast<int>(ei) == L.face_elem ? 2 : 0;
        if (e.props.empty()) continue;  // entries without properties hold no tokens
        if (role == 1) mesh.vertices.resize(e.count);
        if (role == 2) mesh.indices.resize(3 * std::min<uint64_t>(e.count, static_cast<uint64_t>(tk.end - tk.p) / 8));
        auto bad_token = [&](uint64_t i) {
            fail(name, "bad number '" + std::string(tok) + "' in " + e.name + " " + std::to_string(i));
        };
        for (uint64_t i = 0; i < e.count; ++i) {
            double xyz[3] = {0, 0, 0};
            for (size_t k = 0; k < e.props.size(); ++k) {
                const Property& pr = e.props[k];
                const int kk = static_cast<int>(k);
                if (!pr.is_list) {
                    if (!tk.next(tok)) truncated(name, e, role, i);
                    const int axis = role != 1 ? -1 : kk == L.px ? 0 : kk == L.py ? 1 : kk == L.pz ? 2 : -1;
                    if (axis >= 0) {
                        if (!parse_real_token(tok, xyz[axis])) bad_token(i);
                    }
                    continue;
                }
                if (!tk.next(tok)) truncated(name, e, role, i);
                int64_t n;
                if (!parse_int_token(tok, n)) bad_token(i);
                if (n < 0) fail(name, "negative list length " + std::to_string(n) + " in " + e.name + " " + std::to_string(i));
                const bool keep = role == 2 && kk == L.plist;
                if (keep) {
                    fc.check_n(i, n);
                    poly.clear();
                }
                for (int64_t j = 0; j < n; ++j) {
                    if (!tk.next(tok)) truncated(name, e, role, i);
                    if (keep) {
                        int64_t v;
                        if (!parse_int_token(tok, v)) bad_token(i);
                        poly.push_back(v);
                    }
                }
                if (keep) emit_polygon(sink, fc, i, n, [&](int64_t j) { return poly[j]; });
            }
            if (role == 1) mesh.vertices[i] = Vec3{narrow(xyz[0]), narrow(xyz[1]), narrow(xyz[2])};
        }
    }
    mesh.indices.resize(sink.used);
}

void check_finite(const Mesh& mesh, const std::string& name) {
    const Vec3* v = mesh.vertices.data();
    const size_t n = mesh.vertices.size();
    for (size_t i = 0; i < n; ++i)
        if (!std::isfinite(v[i].x) || !std::isfinite(v[i].y) || !std::isfinite(v[i].z))
            fail(name, "vertex " + std::to_string(i) + " has a non-finite (or out of float range) coordinate");
}

}  // namespace

Mesh parse_ply(const std::vector<uint8_t>& bytes, const std::string& name) {
    Header h = parse_header(bytes, name);
    Layout L = find_layout(h, name);
    check_sizes(h, bytes.size() - h.data_offset, name);
    Mesh mesh;
    mesh.name = mesh_stem(name);
    try {
        if (h.format == Format::ascii)
            read_ascii(h, L, bytes, name, mesh);
        else
            read_binary(h, L, bytes, name, mesh);
    } catch (const std::bad_alloc&) {
        fail(name, "out of memory while reading the mesh");
    }
    check_finite(mesh, name);
    return mesh;
}

void write_ply(const Mesh& mesh, const std::string& path) {
    if (mesh.indices.size() % 3 != 0) fail(path, "index count is not a multiple of 3");
    if (iends_with(path, ".xz")) fail(path, "write_ply writes uncompressed PLY only");
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) fail(path, std::string("cannot open for writing: ") + std::strerror(errno));
    bool ok = true;
    const std::string header = "ply\nformat binary_little_endian 1.0\nelement vertex " +
                               std::to_string(mesh.vertices.size()) +
                               "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
                               std::to_string(mesh.indices.size() / 3) +
                               "\nproperty list uchar uint vertex_indices\nend_header\n";
    ok = ok && std::fwrite(header.data(), 1, header.size(), f) == header.size();

    // Chunks of converted records keep memory flat for any mesh size.
    constexpr size_t chunk = 1 << 16;
    std::vector<uint8_t> buf;
    buf.reserve(chunk * 13);
    if (!host_is_big_endian) {
        const size_t vb = mesh.vertices.size() * 12;
        ok = ok && (vb == 0 || std::fwrite(mesh.vertices.data(), 1, vb, f) == vb);
    } else {
        for (size_t i = 0; ok && i < mesh.vertices.size(); i += chunk) {
            buf.clear();
            for (size_t j = i; j < std::min(mesh.vertices.size(), i + chunk); ++j)
                for (float c : {mesh.vertices[j].x, mesh.vertices[j].y, mesh.vertices[j].z}) {
                    uint32_t u = bswap(std::bit_cast<uint32_t>(c));
                    const uint8_t* b = reinterpret_cast<const uint8_t*>(&u);
                    buf.insert(buf.end(), b, b + 4);
                }
            ok = std::fwrite(buf.data(), 1, buf.size(), f) == buf.size();
        }
    }
    const size_t tris = mesh.indices.size() / 3;
    for (size_t i = 0; ok && i < tris; i += chunk) {
        const size_t n = std::min(tris - i, chunk);
        buf.resize(n * 13);
        uint8_t* d = buf.data();
        for (size_t t = 0; t < n; ++t, d += 13) {
            d[0] = 3;
            for (int k = 0; k < 3; ++k) {
                uint32_t u = mesh.indices[3 * (i + t) + k];
                if (host_is_big_endian) u = bswap(u);
                std::memcpy(d + 1 + 4 * k, &u, 4);
            }
        }
        ok = std::fwrite(buf.data(), 1, buf.size(), f) == buf.size();
    }
    const int err = ok ? 0 : errno;
    if (std::fclose(f) != 0 && ok) fail(path, std::string("write error: ") + std::strerror(errno));
    if (!ok) fail(path, std::string("write error: ") + std::strerror(err));
}

Mesh load_mesh(const std::string& path) {
    const bool xz = iends_with(path, ".xz");
    const std::string_view base(path.data(), path.size() - (xz ? 3 : 0));
    if (iends_with(base, ".ply")) return parse_ply(read_file_bytes(path), path);
    if (iends_with(base, ".inst")) return parse_inst(read_file_bytes(path), path);
    if (iends_with(base, ".obj")) {
        if (xz) fail(path, "compressed OBJ (.obj.xz) is not supported; decompress it first");
        return parse_obj(path);
    }
    fail(path, "unknown mesh file extension (expected .ply, .obj or .inst, optionally followed by .xz)");
}

}  // namespace grove
