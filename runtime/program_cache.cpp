#include "runtime/program_cache.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <vector>

#include "runtime/error.h"

namespace cn3d::rt {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr char kMagic[] = "CN3D-PROGRAM-1\n";
constexpr size_t kMagicSize = sizeof(kMagic) - 1;

// FNV-1a, 64 bits, over the bytes forwards or backwards: two hashes that are cheap and stable
// across compilers (std::hash is neither), 128 bits together.
uint64_t fnv1a(const void* data, size_t size, bool backwards = false) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  uint64_t hash = 0xcbf29ce484222325ull;
  for (size_t i = 0; i < size; ++i) {
    hash ^= bytes[backwards ? size - 1 - i : i];
    hash *= 0x100000001b3ull;
  }
  return hash;
}

std::string hex(uint64_t value) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out(16, '0');
  for (int i = 15; i >= 0; --i, value >>= 4) out[static_cast<size_t>(i)] = kDigits[value & 15];
  return out;
}

std::string hash128(const std::string& text) {
  return hex(fnv1a(text.data(), text.size())) + hex(fnv1a(text.data(), text.size(), true));
}

// What an entry must match: everything that changes the binary a driver makes.
std::string entry_key(const DeviceInfo& device, const std::string& source,
                      const std::string& options) {
  return "device: " + device.name + "\nvendor: " + device.vendor +
         "\ndriver: " + device.driver_version + "\nplatform: " + device.platform_name + " " +
         device.platform_version + "\noptions: " + options + "\nsource: " + hash128(source) + " " +
         std::to_string(source.size()) + " bytes\n";
}

void put_u64(std::string& out, uint64_t value) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xff));
}

bool get_u64(const std::string& in, size_t& pos, uint64_t& value) {
  if (in.size() < pos + 8) return false;
  value = 0;
  for (int i = 0; i < 8; ++i)
    value |= static_cast<uint64_t>(static_cast<unsigned char>(in[pos + static_cast<size_t>(i)]))
             << (8 * i);
  pos += 8;
  return true;
}

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

}  // namespace

ProgramCache::ProgramCache(fs::path dir) : dir_(std::move(dir)) {}

fs::path ProgramCache::default_dir() {
  if (const char* dir = std::getenv("CN3D_PROGRAM_CACHE_DIR")) {
    const std::string value = dir;
    if (value.empty() || value == "off") return {};
    return value;
  }
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg != nullptr && *xdg != '\0')
    return fs::path(xdg) / "centernet3d-cl" / "programs";
  if (const char* home = std::getenv("HOME"); home != nullptr && *home != '\0')
    return fs::path(home) / ".cache" / "centernet3d-cl" / "programs";
  return {};
}

fs::path ProgramCache::entry_path(const DeviceInfo& device, const std::string& source,
                                  const std::string& options) const {
  return dir_ / (hash128(entry_key(device, source, options)) + ".clbin");
}

cl::Program ProgramCache::get(const cl::Context& context, const DeviceInfo& device,
                              const std::string& source, const std::string& options) {
  if (dir_.empty()) return build_from_source(context, device, source, options);
  const std::string key = entry_key(device, source, options);
  const fs::path file = entry_path(device, source, options);
  cl::Program program;
  std::error_code error;
  if (fs::exists(file, error)) {
    const auto start = Clock::now();
    const bool ok = load(context, device, file, key, options, program);
    stats_.load_ms += ms_since(start);
    if (ok) {
      ++stats_.loaded;
      return program;
    }
    ++stats_.rejected;
  }
  program = build_from_source(context, device, source, options);
  store(file, key, program);
  return program;
}

cl::Program ProgramCache::build_from_source(const cl::Context& context, const DeviceInfo& device,
                                            const std::string& source, const std::string& options) {
  const auto start = Clock::now();
  cl_int status = CL_SUCCESS;
  cl::Program program(context, source, false, &status);
  check(status, "clCreateProgramWithSource");
  status = program.build(std::vector<cl::Device>{device.device}, options.c_str());
  if (status != CL_SUCCESS) {
    std::string log;
    program.getBuildInfo(device.device, CL_PROGRAM_BUILD_LOG, &log);
    // The first line of the source names the file (#line 1 "x.cl"), which says what failed.
    const std::string first_line = source.substr(0, source.find('\n'));
    throw ClError(status, "clBuildProgram(" + first_line + ", " + options + ")", log);
  }
  ++stats_.built;
  stats_.build_ms += ms_since(start);
  return program;
}

bool ProgramCache::load(const cl::Context& context, const DeviceInfo& device, const fs::path& file,
                        const std::string& key, const std::string& options, cl::Program& program) {
  std::ifstream in(file, std::ios::binary);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.good() && !in.eof()) return false;
  // Header: magic, the key text, then the binary's length and hash.
  if (data.compare(0, kMagicSize, kMagic) != 0) return false;
  size_t pos = kMagicSize;
  uint64_t key_size = 0, binary_size = 0, binary_hash = 0;
  if (!get_u64(data, pos, key_size) || key_size != key.size() || data.size() - pos < key.size() ||
      data.compare(pos, key.size(), key) != 0)
    return false;  // another key's entry (stale) or a damaged header
  pos += key.size();
  if (!get_u64(data, pos, binary_size) || !get_u64(data, pos, binary_hash) ||
      data.size() - pos != binary_size || binary_size == 0 ||
      fnv1a(data.data() + pos, binary_size) != binary_hash)
    return false;  // truncated or corrupt: never handed to the driver
  const std::vector<unsigned char> binary(data.begin() + static_cast<std::ptrdiff_t>(pos),
                                          data.end());
  cl_int status = CL_SUCCESS;
  std::vector<cl_int> binary_statuses;
  program = cl::Program(context, std::vector<cl::Device>{device.device},
                        cl::Program::Binaries{binary}, &binary_statuses, &status);
  if (status != CL_SUCCESS || binary_statuses.empty() || binary_statuses[0] != CL_SUCCESS)
    return false;
  // A program from a binary still needs clBuildProgram (cheap: nothing is compiled again).
  return program.build(std::vector<cl::Device>{device.device}, options.c_str()) == CL_SUCCESS;
}

void ProgramCache::store(const fs::path& file, const std::string& key, const cl::Program& program) {
  std::vector<std::vector<unsigned char>> binaries;
  if (program.getInfo(CL_PROGRAM_BINARIES, &binaries) != CL_SUCCESS || binaries.size() != 1 ||
      binaries[0].empty()) {
    ++stats_.store_failures;  // the driver offers no binary
    return;
  }
  const auto& binary = binaries[0];
  std::string data(kMagic, kMagicSize);
  put_u64(data, key.size());
  data += key;
  put_u64(data, binary.size());
  put_u64(data, fnv1a(binary.data(), binary.size()));
  data.append(reinterpret_cast<const char*>(binary.data()), binary.size());

  // A name no other writer uses (process id, a counter), renamed over the entry when complete.
  static std::atomic<unsigned> counter{0};
  const fs::path temporary = file.string() + ".tmp." + std::to_string(::getpid()) + "." +
                             std::to_string(counter.fetch_add(1));
  std::error_code error;
  fs::create_directories(dir_, error);
  {
    std::ofstream out(temporary, std::ios::binary | std::ios::trunc);
    out.write(data.data(), static_cast<std::streamsize>(data.size()));
    if (!out) {
      ++stats_.store_failures;
      fs::remove(temporary, error);
      return;
    }
  }
  fs::rename(temporary, file, error);
  if (error) {
    ++stats_.store_failures;
    fs::remove(temporary, error);
  }
}

}  // namespace cn3d::rt
