#include <stb/stb_image_write.h>

#include "grove/error.hpp"
#include "grove/io.hpp"

namespace grove {

void write_png(const std::string& path, int width, int height, int channels, const std::vector<uint8_t>& pixels) {
    if (width <= 0 || height <= 0 || (channels != 1 && channels != 3) ||
        pixels.size() != static_cast<size_t>(width) * height * channels)
        throw Error(path + ": bad image dimensions");
    if (!stbi_write_png(path.c_str(), width, height, channels, pixels.data(), width * channels))
        throw Error(path + ": cannot write PNG");
}

}  // namespace grove
