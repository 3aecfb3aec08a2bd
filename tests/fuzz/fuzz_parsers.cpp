// libFuzzer harness for the mesh parsers that take bytes (parse_ply, parse_inst): any input must
// give a mesh or a grove::Error, never a crash, a sanitizer report or a hang. Built by
// -DGROVE_FUZZ=ON with clang (targets grove_fuzz_ply, grove_fuzz_inst); see tests/fuzz/README.md.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "grove/error.hpp"
#include "grove/io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::vector<uint8_t> bytes(data, data + size);
    try {
#if defined(GROVE_FUZZ_INST)
        const grove::Mesh m = grove::parse_inst(bytes, "fuzz.inst");
#else
        const grove::Mesh m = grove::parse_ply(bytes, "fuzz.ply");
#endif
        // What a parsed mesh promises: indices in range.
        for (uint32_t i : m.indices)
            if (i >= m.vertices.size()) __builtin_trap();
    } catch (const grove::Error&) {
    }
    return 0;
}
