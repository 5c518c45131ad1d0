// Kernel sources compiled into the binary (kernels/*.cl, embedded by kernels/CMakeLists.txt).
#pragma once

#include <map>
#include <string>
#include <string_view>

namespace cn3d::rt {

// File name ("voxel_features.cl") to its text, exactly as on disk.
const std::map<std::string_view, std::string_view>& embedded_kernel_sources();

// The text of an embedded .cl file ready to build: every `#include "other.cl"` line is replaced
// by that embedded file's text (once per program, like an include guard), with #line markers so
// build logs name the right file and line. Unknown names throw std::invalid_argument.
std::string kernel_source(std::string_view file_name);

}  // namespace cn3d::rt
