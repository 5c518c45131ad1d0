#include "runtime/device.h"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <sstream>
#include <stdexcept>

#include "runtime/error.h"
#include "runtime/limits.h"

namespace cn3d::rt {
namespace {

template <typename T>
T device_value(const cl::Device& device, cl_device_info what, const char* where) {
  T value{};
  check(device.getInfo(what, &value), where);
  return value;
}

std::string trimmed(std::string text) {
  while (!text.empty() &&
         (text.back() == '\0' || std::isspace(static_cast<unsigned char>(text.back()))))
    text.pop_back();
  return text;
}

std::string lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

DeviceInfo query(const cl::Platform& platform, const cl::Device& device, int p, int d) {
  DeviceInfo info;
  info.platform_index = p;
  info.device_index = d;
  info.device = device;
  std::string text;
  check(platform.getInfo(CL_PLATFORM_NAME, &text), "clGetPlatformInfo(NAME)");
  info.platform_name = trimmed(text);
  check(platform.getInfo(CL_PLATFORM_VERSION, &text), "clGetPlatformInfo(VERSION)");
  info.platform_version = trimmed(text);
  info.name = trimmed(device_value<std::string>(device, CL_DEVICE_NAME, "clGetDeviceInfo(NAME)"));
  info.vendor =
      trimmed(device_value<std::string>(device, CL_DEVICE_VENDOR, "clGetDeviceInfo(VENDOR)"));
  info.driver_version =
      trimmed(device_value<std::string>(device, CL_DRIVER_VERSION, "clGetDeviceInfo(DRIVER)"));
  info.opencl_c_version = trimmed(
      device_value<std::string>(device, CL_DEVICE_OPENCL_C_VERSION, "clGetDeviceInfo(C_VERSION)"));
  info.type = device_value<cl_device_type>(device, CL_DEVICE_TYPE, "clGetDeviceInfo(TYPE)");
  info.compute_units =
      device_value<cl_uint>(device, CL_DEVICE_MAX_COMPUTE_UNITS, "clGetDeviceInfo(COMPUTE_UNITS)");
  info.global_memory_bytes =
      device_value<cl_ulong>(device, CL_DEVICE_GLOBAL_MEM_SIZE, "clGetDeviceInfo(GLOBAL_MEM)");
  info.max_allocation_bytes =
      device_value<cl_ulong>(device, CL_DEVICE_MAX_MEM_ALLOC_SIZE, "clGetDeviceInfo(MAX_ALLOC)");
  info.local_memory_bytes =
      device_value<cl_ulong>(device, CL_DEVICE_LOCAL_MEM_SIZE, "clGetDeviceInfo(LOCAL_MEM)");
  info.max_work_group_size =
      device_value<size_t>(device, CL_DEVICE_MAX_WORK_GROUP_SIZE, "clGetDeviceInfo(MAX_WG)");
  const auto item_sizes = device_value<std::vector<size_t>>(device, CL_DEVICE_MAX_WORK_ITEM_SIZES,
                                                            "clGetDeviceInfo(MAX_ITEM_SIZES)");
  for (size_t dim = 0; dim < info.max_work_item_sizes.size(); ++dim)
    info.max_work_item_sizes[dim] = dim < item_sizes.size() ? item_sizes[dim] : 1;
  info.address_bits =
      device_value<cl_uint>(device, CL_DEVICE_ADDRESS_BITS, "clGetDeviceInfo(ADDRESS_BITS)");
  info.preferred_float_vector_width = device_value<cl_uint>(
      device, CL_DEVICE_PREFERRED_VECTOR_WIDTH_FLOAT, "clGetDeviceInfo(PREF_VEC_FLOAT)");
  const auto extensions =
      device_value<std::string>(device, CL_DEVICE_EXTENSIONS, "clGetDeviceInfo(EXTENSIONS)");
  info.has_fp16 = extensions.find("cl_khr_fp16") != std::string::npos;
  info.has_fp64 = extensions.find("cl_khr_fp64") != std::string::npos;
  info.gpu_tunables = info.is_gpu();
  apply_environment_limits(info);
  return info;
}

std::string list_for_error(const std::vector<DeviceInfo>& devices) {
  std::string text;
  for (const auto& info : devices) text += "\n  " + info.summary();
  return text.empty() ? "\n  (none)" : text;
}

}  // namespace

std::string DeviceInfo::type_name() const {
  if (is_gpu()) return "GPU";
  if (is_cpu()) return "CPU";
  if ((type & CL_DEVICE_TYPE_ACCELERATOR) != 0) return "ACCELERATOR";
  return "OTHER";
}

bool DeviceInfo::is_simulator() const {
  return lower(platform_name).find("oclgrind") != std::string::npos;
}

std::string DeviceInfo::summary() const {
  return std::to_string(platform_index) + ":" + std::to_string(device_index) + " " + name + " (" +
         type_name() + ", " + platform_name + ")";
}

std::vector<DeviceInfo> list_devices() {
  std::vector<cl::Platform> platforms;
  const cl_int status = cl::Platform::get(&platforms);
  if (status == -1001 /* CL_PLATFORM_NOT_FOUND_KHR */ ||
      (status == CL_SUCCESS && platforms.empty()))
    throw std::runtime_error(
        "no OpenCL platform found: install an OpenCL driver, e.g. on Debian "
        "`apt-get install ocl-icd-libopencl1 pocl-opencl-icd` for the CPU (PoCL), or your GPU "
        "vendor's ICD; /etc/OpenCL/vendors/ lists the installed ones");
  check(status, "clGetPlatformIDs");

  std::vector<DeviceInfo> devices;
  for (size_t p = 0; p < platforms.size(); ++p) {
    std::vector<cl::Device> platform_devices;
    const cl_int device_status = platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &platform_devices);
    if (device_status == CL_DEVICE_NOT_FOUND) continue;  // a platform may have no devices
    check(device_status, "clGetDeviceIDs");
    for (size_t d = 0; d < platform_devices.size(); ++d)
      devices.push_back(
          query(platforms[p], platform_devices[d], static_cast<int>(p), static_cast<int>(d)));
  }
  if (devices.empty())
    throw std::runtime_error("OpenCL platforms were found but none has a device; check the driver");
  return devices;
}

DeviceInfo select_device(const std::vector<DeviceInfo>& devices, const std::string& selector) {
  const auto first = [&](auto&& predicate) -> const DeviceInfo* {
    auto it = std::find_if(devices.begin(), devices.end(), predicate);
    return it == devices.end() ? nullptr : &*it;
  };
  // The devices "", "cpu" and "gpu" choose from: a simulator only where nothing else exists.
  const bool only_simulators = std::all_of(devices.begin(), devices.end(),
                                           [](const DeviceInfo& d) { return d.is_simulator(); });
  const auto eligible = [&](const DeviceInfo& d) { return only_simulators || !d.is_simulator(); };
  const std::string wanted = lower(selector);
  const DeviceInfo* found = nullptr;
  if (wanted.empty()) {
    found = first([&](const DeviceInfo& d) { return eligible(d) && d.is_gpu(); });
    if (!found) found = first([&](const DeviceInfo& d) { return eligible(d) && d.is_cpu(); });
    if (!found) found = first(eligible);
  } else if (wanted == "gpu") {
    found = first([&](const DeviceInfo& d) { return eligible(d) && d.is_gpu(); });
  } else if (wanted == "cpu") {
    found = first([&](const DeviceInfo& d) { return eligible(d) && d.is_cpu(); });
  } else if (int p = 0, d = 0, used = 0;
             std::sscanf(wanted.c_str(), "%d:%d%n", &p, &d, &used) == 2 &&
             used == static_cast<int>(wanted.size())) {
    found =
        first([&](const DeviceInfo& x) { return x.platform_index == p && x.device_index == d; });
  } else {
    found = first([&](const DeviceInfo& x) {
      return lower(x.name).find(wanted) != std::string::npos ||
             lower(x.platform_name).find(wanted) != std::string::npos;
    });
  }
  if (!found)
    throw std::runtime_error(
        "no OpenCL device matches '" + selector +
        "' (use cpu, gpu, P:D or part of a name); devices:" + list_for_error(devices));
  return *found;
}

std::string device_selector(const std::string& from_command_line) {
  if (!from_command_line.empty()) return from_command_line;
  const char* env = std::getenv("CN3D_DEVICE");
  return env ? std::string(env) : std::string();
}

std::string describe(const DeviceInfo& info) {
  std::ostringstream out;
  constexpr double kMiB = 1024.0 * 1024.0;
  out << info.summary() << "\n"
      << "    vendor:            " << info.vendor << "\n"
      << "    platform version:  " << info.platform_version << "\n"
      << "    driver:            " << info.driver_version << "\n"
      << "    OpenCL C:          " << info.opencl_c_version << "\n"
      << "    compute units:     " << info.compute_units << "\n"
      << "    global memory:     " << static_cast<double>(info.global_memory_bytes) / kMiB
      << " MiB\n"
      << "    max allocation:    " << static_cast<double>(info.max_allocation_bytes) / kMiB
      << " MiB\n"
      << "    local memory:      " << static_cast<double>(info.local_memory_bytes) / 1024.0
      << " KiB\n"
      << "    max work-group:    " << info.max_work_group_size << " (per dimension "
      << info.max_work_item_sizes[0] << " x " << info.max_work_item_sizes[1] << " x "
      << info.max_work_item_sizes[2] << ")\n"
      << "    address bits:      " << info.address_bits << "\n"
      << "    tunables:          " << (info.gpu_tunables ? "GPU" : "CPU") << "\n"
      << "    float vector width (preferred): " << info.preferred_float_vector_width << "\n"
      << "    fp16: " << (info.has_fp16 ? "yes" : "no")
      << ", fp64: " << (info.has_fp64 ? "yes" : "no") << "\n";
  for (const auto& limit : info.imposed_limits) out << "    imposed: " << limit << "\n";
  return out.str();
}

}  // namespace cn3d::rt
