// The repository's models/ folder (shipped model configs), compiled in by CMake.
#pragma once

#include <filesystem>

namespace cn3d::test {

inline std::filesystem::path source_dir() { return CN3D_SOURCE_DIR; }
inline std::filesystem::path models_dir() { return source_dir() / "models"; }

}  // namespace cn3d::test
