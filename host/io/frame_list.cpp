#include "host/io/frame_list.h"

#include <algorithm>
#include <stdexcept>

namespace cn3d {

std::vector<std::filesystem::path> list_point_files(const std::filesystem::path& path) {
  std::error_code error;
  if (!std::filesystem::exists(path, error))
    throw std::runtime_error("point file or folder " + path.string() + ": no such file");
  if (!std::filesystem::is_directory(path, error)) return {path};
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(path))
    if (entry.path().extension() == ".bin" && !entry.is_directory()) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  if (files.empty()) throw std::runtime_error("folder " + path.string() + " holds no .bin files");
  return files;
}

}  // namespace cn3d
