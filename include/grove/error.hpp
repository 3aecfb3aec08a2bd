#pragma once
#include <stdexcept>
#include <string>

namespace grove {

// Every failure the library reports: bad input, I/O, CUDA errors, out of memory.
class Error : public std::runtime_error {
public:
    explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace grove
