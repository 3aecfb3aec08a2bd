// libFuzzer harness for the mesh parsers (parse_ply, parse_inst; parse_obj through a file, as it
// reads one): any input must give a mesh or a grove::Error, never a crash, a sanitizer report or
// a hang. Built by -DGROVE_FUZZ=ON with clang (grove_fuzz_ply, _inst, _obj); see
// tests/fuzz/README.md.
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <string>
#include <unistd.h>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    try {
#if defined(GROVE_FUZZ_OBJ)
        // tinyobjloader reads files only; one per process (parallel -jobs stay apart).
        static const std::string path = "/tmp/grove-fuzz-" + std::to_string(getpid()) + ".obj";
        std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<long>(size));
        const grove::Mesh m = grove::parse_obj(path);
#else
        const std::vector<uint8_t> bytes(data, data + size);
#if defined(GROVE_FUZZ_INST)
        const grove::Mesh m = grove::parse_inst(bytes, "fuzz.inst");
#else
        const grove::Mesh m = grove::parse_ply(bytes, "fuzz.ply");
#endif
#endif
        // What a parsed mesh promises: indices in range.
        for (uint32_t i : m.indices)
            if (i >= m.vertices.size()) __builtin_trap();
    } catch (const grove::Error&) {
    }
    return 0;
}
