// Device binaries of built OpenCL programs, kept on disk so that a process started again skips
// the compiler: clGetProgramInfo(CL_PROGRAM_BINARIES) after a build from source, then
// clCreateProgramWithBinary on the next start. GPU drivers without a cache of their own (and
// PoCL with an empty one) otherwise compile every kernel at every start.
//
// An entry's file name is a 128-bit hash of its key: the device, vendor, driver and platform
// versions, the build options and the full source. The file repeats the key text and carries
// the binary's length and hash, so a file that is truncated, corrupt or left by another key
// (stale) is never handed to the driver; one the driver refuses anyway (CL_INVALID_BINARY, a
// failed build) is rebuilt too. Either way the program is built from source and the entry
// rewritten. Entries are written to a temporary file and renamed, so processes sharing the
// directory never read half an entry. A cache that cannot be written only costs speed.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <utility>

#include "runtime/cl.h"
#include "runtime/device.h"

namespace cn3d::rt {

class ProgramCache {
 public:
  struct Stats {
    size_t built = 0;           // from source (no usable entry, or the cache off)
    size_t loaded = 0;          // from a cache entry
    size_t rejected = 0;        // entries found unusable (and rebuilt)
    size_t store_failures = 0;  // entries that could not be written
    double build_ms = 0.0;      // wall time of the builds from source
    double load_ms = 0.0;       // wall time of the loads (reading, creating, building binaries)
  };

  // dir empty: off, every program is built from source.
  explicit ProgramCache(std::filesystem::path dir = {});

  // The built program for `source` with `options` on `device`. A failed build from source throws
  // ClError with the build log.
  cl::Program get(const cl::Context& context, const DeviceInfo& device, const std::string& source,
                  const std::string& options);

  const std::filesystem::path& dir() const { return dir_; }
  void set_dir(std::filesystem::path dir) { dir_ = std::move(dir); }
  const Stats& stats() const { return stats_; }
  // The file an entry for this key lives in (tests corrupt it).
  std::filesystem::path entry_path(const DeviceInfo& device, const std::string& source,
                                   const std::string& options) const;

  // The default directory: $CN3D_PROGRAM_CACHE_DIR if set ("" or "off": none), else
  // $XDG_CACHE_HOME/centernet3d-cl/programs, else $HOME/.cache/centernet3d-cl/programs, else
  // none.
  static std::filesystem::path default_dir();

 private:
  cl::Program build_from_source(const cl::Context& context, const DeviceInfo& device,
                                const std::string& source, const std::string& options);
  bool load(const cl::Context& context, const DeviceInfo& device, const std::filesystem::path& file,
            const std::string& key, const std::string& options, cl::Program& program);
  void store(const std::filesystem::path& file, const std::string& key, const cl::Program& program);

  std::filesystem::path dir_;
  Stats stats_;
};

}  // namespace cn3d::rt
