// RAYS.bin and HITS.bin: raw little-endian records (the types' own layout on x86/ARM).
#include <cstring>
#include <fstream>

#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {
namespace {

template <class T>
std::vector<T> read_records(const std::string& path, const char* what) {
    const std::vector<uint8_t> bytes = read_file_bytes(path);
    if (bytes.size() % sizeof(T) != 0)
        throw Error(path + ": size " + std::to_string(bytes.size()) + " is not a multiple of the " +
                    std::to_string(sizeof(T)) + "-byte " + what + " record (truncated?)");
    std::vector<T> out(bytes.size() / sizeof(T));
    if (!out.empty()) std::memcpy(out.data(), bytes.data(), bytes.size());
    return out;
}

template <class T>
void write_records(const std::string& path, const std::vector<T>& v) {
    std::ofstream f(path, std::ios::binary);
    if (!f) throw Error(path + ": cannot open for writing");
    f.write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(T)));
    if (!f) throw Error(path + ": write failed");
}

}  // namespace

std::vector<Ray> read_rays(const std::string& path) { return read_records<Ray>(path, "ray"); }
void write_rays(const std::string& path, const std::vector<Ray>& rays) { write_records(path, rays); }
std::vector<Hit> read_hits(const std::string& path) { return read_records<Hit>(path, "hit"); }
void write_hits(const std::string& path, const std::vector<Hit>& hits) { write_records(path, hits); }

}  // namespace grove
