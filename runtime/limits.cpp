#include "runtime/limits.h"

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstdlib>
#include <stdexcept>

#include "runtime/error.h"

namespace cn3d::rt {
namespace {

// The value of a CN3D_LIMIT_* variable: unset gives 0 (no limit imposed).
unsigned long long limit_from_environment(const char* variable) {
  const char* text = std::getenv(variable);
  if (text == nullptr || *text == '\0') return 0;
  // strtoull alone would take " -5" as a huge value and an overflow as ULLONG_MAX, i.e. as no
  // limit at all: digits only, and ERANGE refused.
  char* end = nullptr;
  errno = 0;
  const unsigned long long value = std::strtoull(text, &end, 10);
  if (*text < '0' || *text > '9' || *end != '\0' || errno == ERANGE || value == 0)
    throw std::invalid_argument(std::string(variable) + "='" + text +
                                "': expected a positive whole number below 2^64");
  return value;
}

template <typename T>
void tighten(T& limit, unsigned long long imposed, const std::string& what, const char* variable,
             std::vector<std::string>& imposed_limits) {
  if (imposed == 0 || imposed >= limit) return;
  limit = static_cast<T>(imposed);
  imposed_limits.push_back(what + " " + std::to_string(imposed) + " (" + variable + ")");
}

// "device max work-group size 1024" or "max work-group size 256 (CN3D_LIMIT_MAX_WORK_GROUP)":
// where a limit came from, for error messages.
std::string limit_text(const DeviceInfo& device, const std::string& what,
                       unsigned long long value) {
  for (const auto& imposed : device.imposed_limits)
    if (imposed.starts_with(what + " ")) return imposed;
  return "device " + what + " " + std::to_string(value);
}

std::string range_text(const cl::NDRange& range) {
  std::string text;
  for (size_t d = 0; d < range.dimensions(); ++d)
    text += (d ? " x " : "") + std::to_string(range.get()[d]);
  return text;
}

size_t product(const cl::NDRange& range) {
  size_t items = 1;
  for (size_t d = 0; d < range.dimensions(); ++d) items *= range.get()[d];
  return items;
}

// The largest divisor of n below n (1 for n <= 1).
size_t next_divisor_down(size_t n) {
  for (size_t d = n / 2; d > 1; --d)
    if (n % d == 0) return d;
  return 1;
}

}  // namespace

void apply_environment_limits(DeviceInfo& info) {
  auto& imposed = info.imposed_limits;
  tighten(info.max_work_group_size, limit_from_environment("CN3D_LIMIT_MAX_WORK_GROUP"),
          "max work-group size", "CN3D_LIMIT_MAX_WORK_GROUP", imposed);
  for (auto& items : info.max_work_item_sizes) items = std::min(items, info.max_work_group_size);
  tighten(info.local_memory_bytes, limit_from_environment("CN3D_LIMIT_LOCAL_MEM"),
          "local memory bytes", "CN3D_LIMIT_LOCAL_MEM", imposed);
  tighten(info.max_allocation_bytes, limit_from_environment("CN3D_LIMIT_MAX_ALLOC"),
          "max allocation bytes", "CN3D_LIMIT_MAX_ALLOC", imposed);
  const unsigned long long bits = limit_from_environment("CN3D_LIMIT_ADDRESS_BITS");
  if (bits != 0 && bits != 32 && bits != 64)
    throw std::invalid_argument("CN3D_LIMIT_ADDRESS_BITS='" + std::to_string(bits) +
                                "': expected 32 or 64");
  tighten(info.address_bits, bits, "address bits", "CN3D_LIMIT_ADDRESS_BITS", imposed);
  if (info.address_bits < 64)
    info.max_allocation_bytes =
        std::min<cl_ulong>(info.max_allocation_bytes, (cl_ulong{1} << info.address_bits) - 1);

  if (const char* tunables = std::getenv("CN3D_TUNABLES"); tunables && *tunables) {
    const std::string value = tunables;
    if (value != "gpu" && value != "cpu")
      throw std::invalid_argument("CN3D_TUNABLES='" + value + "': expected gpu or cpu");
    info.gpu_tunables = value == "gpu";
  }
  if (const char* tile = std::getenv("CN3D_WINOGRAD_TILE"); tile && *tile) {
    const std::string value = tile;
    if (value != "2" && value != "4" && value != "6")
      throw std::invalid_argument("CN3D_WINOGRAD_TILE='" + value + "': expected 2, 4 or 6");
    info.winograd_tile = value[0] - '0';
  }
  if (const char* vector = std::getenv("CN3D_VECTOR_WIDTH"); vector && *vector) {
    const std::string value = vector;
    if (value != "8" && value != "16")
      throw std::invalid_argument("CN3D_VECTOR_WIDTH='" + value + "': expected 8 or 16");
    info.vector_width = std::stoi(value);
  }
  if (const char* band = std::getenv("CN3D_WINOGRAD_BAND_KIB"); band && *band) {
    const std::string value = band;
    if (value.find_first_not_of("0123456789") != std::string::npos || value.size() > 7)
      throw std::invalid_argument("CN3D_WINOGRAD_BAND_KIB='" + value +
                                  "': expected a whole number of KiB (0: the whole map)");
    info.winograd_band_kib = std::stoi(value);
  }
}

KernelLimits kernel_limits(const cl::Kernel& kernel, const DeviceInfo& device) {
  KernelLimits limits;
  check(kernel.getWorkGroupInfo(device.device, CL_KERNEL_WORK_GROUP_SIZE, &limits.work_group_size),
        "clGetKernelWorkGroupInfo(WORK_GROUP_SIZE)");
  check(
      kernel.getWorkGroupInfo(device.device, CL_KERNEL_LOCAL_MEM_SIZE, &limits.local_memory_bytes),
      "clGetKernelWorkGroupInfo(LOCAL_MEM_SIZE)");
  return limits;
}

cl::NDRange fit_local_size(const DeviceInfo& device, const KernelLimits& kernel,
                           const cl::NDRange& preferred) {
  const size_t dims = preferred.dimensions();
  if (dims == 0) return preferred;
  size_t sizes[3] = {1, 1, 1};
  for (size_t d = 0; d < dims; ++d) {
    sizes[d] = std::max<size_t>(preferred.get()[d], 1);
    while (sizes[d] > std::max<size_t>(device.max_work_item_sizes[d], 1))
      sizes[d] = next_divisor_down(sizes[d]);
  }
  size_t limit = std::max<size_t>(device.max_work_group_size, 1);
  if (kernel.work_group_size > 0) limit = std::min(limit, kernel.work_group_size);
  for (size_t d = dims; d-- > 0;)
    while (sizes[0] * sizes[1] * sizes[2] > limit && sizes[d] > 1)
      sizes[d] = next_divisor_down(sizes[d]);
  if (dims == 1) return cl::NDRange(sizes[0]);
  if (dims == 2) return cl::NDRange(sizes[0], sizes[1]);
  return cl::NDRange(sizes[0], sizes[1], sizes[2]);
}

void check_local_memory(const DeviceInfo& device, const KernelLimits& kernel,
                        const std::string& name) {
  if (kernel.local_memory_bytes > device.local_memory_bytes)
    throw ClError(CL_OUT_OF_RESOURCES,
                  name + ": the kernel needs " + std::to_string(kernel.local_memory_bytes) +
                      " bytes of local memory > " +
                      limit_text(device, "local memory bytes", device.local_memory_bytes));
}

void check_launch(const DeviceInfo& device, const KernelLimits& kernel, const std::string& name,
                  const cl::NDRange& global, const cl::NDRange& local) {
  const std::string where = "clEnqueueNDRangeKernel(" + name + ")";
  check_local_memory(device, kernel, where);
  // Every kernel turns its global ids into int (32-bit on every device) before indexing.
  for (size_t d = 0; d < global.dimensions(); ++d)
    if (global.get()[d] > static_cast<size_t>(INT_MAX))
      throw ClError(CL_INVALID_GLOBAL_WORK_SIZE,
                    where + ": global size " + range_text(global) +
                        " exceeds the int range of the kernels' index arithmetic");
  if (device.address_bits < 64 &&
      product(global) > (size_t{1} << std::min<cl_uint>(device.address_bits, 63)) - 1)
    throw ClError(CL_INVALID_GLOBAL_WORK_SIZE,
                  where + ": global size " + range_text(global) + " exceeds " +
                      limit_text(device, "address bits", device.address_bits));
  if (local.dimensions() == 0) return;
  if (local.dimensions() != global.dimensions())
    throw ClError(CL_INVALID_WORK_GROUP_SIZE, where + ": local size " + range_text(local) +
                                                  " has other dimensions than global size " +
                                                  range_text(global));
  for (size_t d = 0; d < local.dimensions(); ++d) {
    const size_t items = local.get()[d];
    if (items == 0 || global.get()[d] % items != 0)
      throw ClError(CL_INVALID_WORK_GROUP_SIZE, where + ": local size " + range_text(local) +
                                                    " does not divide global size " +
                                                    range_text(global));
    if (items > device.max_work_item_sizes[d])
      throw ClError(CL_INVALID_WORK_ITEM_SIZE, where + ": local size " + range_text(local) +
                                                   " exceeds the device's " +
                                                   std::to_string(device.max_work_item_sizes[d]) +
                                                   " work-items in dimension " + std::to_string(d));
  }
  const size_t items = product(local);
  if (items > device.max_work_group_size)
    throw ClError(CL_INVALID_WORK_GROUP_SIZE,
                  where + ": local size " + range_text(local) + " = " + std::to_string(items) +
                      " work-items > " +
                      limit_text(device, "max work-group size", device.max_work_group_size));
  if (kernel.work_group_size > 0 && items > kernel.work_group_size)
    throw ClError(CL_INVALID_WORK_GROUP_SIZE,
                  where + ": local size " + range_text(local) + " = " + std::to_string(items) +
                      " work-items > the kernel's CL_KERNEL_WORK_GROUP_SIZE " +
                      std::to_string(kernel.work_group_size) + " on this device");
}

}  // namespace cn3d::rt
