// The frames a command runs over: one .bin file, or every .bin file of a folder in name order.
#pragma once

#include <filesystem>
#include <vector>

namespace cn3d {

// A missing path, or a folder without .bin files: std::runtime_error naming it.
std::vector<std::filesystem::path> list_point_files(const std::filesystem::path& path);

}  // namespace cn3d
