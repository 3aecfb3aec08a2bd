// Whole-file reads, with streaming xz decompression for names ending in ".xz".
#include <lzma.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {
namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Closes the FILE on every path out, exceptions included.
struct FileCloser {
    std::FILE* f;
    ~FileCloser() {
        if (f) std::fclose(f);
    }
};

struct LzmaEnd {
    lzma_stream* s;
    ~LzmaEnd() { lzma_end(s); }
};

std::FILE* open_or_throw(const std::string& path) {
    std::FILE* f = std::fopen(path.c_str(), "rb");
    if (!f) throw Error(path + ": cannot open: " + std::strerror(errno));
    return f;
}

// Reads up to `n` bytes; throws on a read error (a directory reads as EISDIR here).
size_t read_chunk(std::FILE* f, uint8_t* dst, size_t n, const std::string& path) {
    size_t got = std::fread(dst, 1, n, f);
    if (got < n && std::ferror(f)) throw Error(path + ": read error: " + std::strerror(errno));
    return got;
}

std::vector<uint8_t> read_plain(const std::string& path) {
    FileCloser fc{open_or_throw(path)};
    struct stat st {};
    if (fstat(fileno(fc.f), &st) != 0) throw Error(path + ": cannot stat: " + std::strerror(errno));
    if (S_ISDIR(st.st_mode)) throw Error(path + ": is a directory");
    // One read of the stat size for regular files, then a probe loop for anything that is
    // longer than stat said (pipes, files that grew).
    std::vector<uint8_t> out(S_ISREG(st.st_mode) ? static_cast<size_t>(st.st_size) : 0);
    out.resize(read_chunk(fc.f, out.data(), out.size(), path));
    uint8_t probe[1 << 16];
    for (;;) {
        size_t got = read_chunk(fc.f, probe, sizeof probe, path);
        if (got == 0) break;
        out.insert(out.end(), probe, probe + got);
    }
    return out;
}

const char* lzma_problem(lzma_ret r) {
    switch (r) {
        case LZMA_FORMAT_ERROR: return "not an xz file";
        case LZMA_DATA_ERROR: return "corrupt xz data";
        case LZMA_BUF_ERROR: return "truncated xz data";
        case LZMA_MEM_ERROR: return "out of memory in the xz decoder";
        case LZMA_MEMLIMIT_ERROR: return "xz memory limit reached";
        case LZMA_OPTIONS_ERROR: return "unsupported xz options";
        case LZMA_UNSUPPORTED_CHECK: return "unsupported xz integrity check";
        default: return "xz decoder error";
    }
}

std::vector<uint8_t> read_xz(const std::string& path) {
    FileCloser fc{open_or_throw(path)};
    lzma_stream strm = LZMA_STREAM_INIT;
    // LZMA_CONCATENATED: `cat a.xz b.xz` is valid xz, as for the xz tool.
    lzma_ret r = lzma_stream_decoder(&strm, UINT64_MAX, LZMA_CONCATENATED);
    if (r != LZMA_OK) throw Error(path + ": " + lzma_problem(r));
    LzmaEnd end{&strm};

    std::vector<uint8_t> in(size_t(1) << 20);
    std::vector<uint8_t> out;
    try {
        out.resize(size_t(4) << 20);
        lzma_action action = LZMA_RUN;
        strm.next_out = out.data();
        strm.avail_out = out.size();
        for (;;) {
            if (strm.avail_in == 0 && action == LZMA_RUN) {
                strm.next_in = in.data();
                strm.avail_in = read_chunk(fc.f, in.data(), in.size(), path);
                if (std::feof(fc.f)) action = LZMA_FINISH;
            }
            r = lzma_code(&strm, action);
            if (r == LZMA_STREAM_END) break;
            if (r != LZMA_OK) throw Error(path + ": " + lzma_problem(r));
            if (strm.avail_out == 0) {
                // Grow geometrically; xz files here unpack to a few times their size.
                size_t used = out.size();
                out.resize(used * 2);
                strm.next_out = out.data() + used;
                strm.avail_out = out.size() - used;
            }
        }
        out.resize(out.size() - strm.avail_out);
    } catch (const std::bad_alloc&) {
        throw Error(path + ": out of memory while decompressing");
    }
    return out;
}

}  // namespace

std::vector<uint8_t> read_file_bytes(const std::string& path) {
    try {
        return ends_with(path, ".xz") ? read_xz(path) : read_plain(path);
    } catch (const std::bad_alloc&) {
        throw Error(path + ": out of memory while reading");
    }
}

}  // namespace grove
