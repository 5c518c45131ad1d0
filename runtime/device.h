// Device discovery and selection. Knows nothing of CenterNet3D.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "runtime/cl.h"

namespace cn3d::rt {

struct DeviceInfo {
  int platform_index = 0;
  int device_index = 0;
  std::string platform_name;
  std::string platform_version;
  std::string name;
  std::string vendor;
  std::string driver_version;
  std::string opencl_c_version;
  cl_device_type type = 0;
  cl_uint compute_units = 0;
  cl_ulong global_memory_bytes = 0;
  cl_ulong max_allocation_bytes = 0;
  cl_ulong local_memory_bytes = 0;
  size_t max_work_group_size = 0;
  std::array<size_t, 3> max_work_item_sizes{};
  cl_uint address_bits = 0;
  cl_uint preferred_float_vector_width = 0;
  bool has_fp16 = false;
  bool has_fp64 = false;
  cl::Device device;
  // The limits above are the device's own, tightened by CN3D_LIMIT_* (runtime/limits.h); each
  // tightened one is named here, e.g. "max work-group size 256 (CN3D_LIMIT_MAX_WORK_GROUP)".
  std::vector<std::string> imposed_limits;
  // Ops take their GPU tunables: a GPU, or CN3D_TUNABLES=gpu on any device.
  bool gpu_tunables = false;
  // CN3D_WINOGRAD_TILE=2|4|6: the Winograd output tile of the CPU conv tunables (0: the op's
  // default), so the parity and speed of both can be measured on one build (docs/conv2d.md).
  int winograd_tile = 0;
  // CN3D_VECTOR_WIDTH=8|16: the accumulator width of the CPU kernels written for both (the
  // Winograd GEMM, the sparse conv); 0: from preferred_float_vector_width (16 on AVX-512).
  int vector_width = 0;
  // CN3D_WINOGRAD_BAND_KIB=N: the Winograd conv's band budget on the CPU (KiB of V and M per
  // band; 0: the whole map at once); -1: the op's default.
  int winograd_band_kib = -1;
  // The width those kernels take on this device.
  int cpu_vector_width() const {
    return vector_width != 0 ? vector_width : preferred_float_vector_width >= 16 ? 16 : 8;
  }

  bool is_gpu() const { return (type & CL_DEVICE_TYPE_GPU) != 0; }
  bool is_cpu() const { return (type & CL_DEVICE_TYPE_CPU) != 0; }
  // Oclgrind, the OpenCL simulator: it reports itself as GPU, CPU and accelerator at once and
  // runs orders of magnitude slower than PoCL, so it is never a default (select_device).
  bool is_simulator() const;
  // "GPU", "CPU", "ACCELERATOR" or "OTHER".
  std::string type_name() const;
  // "0:1 pthread-haswell (CPU, Portable Computing Language)".
  std::string summary() const;
};

// Every device of every platform. Throws std::runtime_error naming the ICD loader and PoCL
// packages when no OpenCL platform is installed.
std::vector<DeviceInfo> list_devices();

// Selector grammar: "" (default: first GPU, else first CPU, else the first device), "cpu", "gpu",
// "P:D" (platform and device index), or a case-insensitive substring of the device or platform
// name. "", "cpu" and "gpu" pass over a simulator (Oclgrind) while any other device exists, so
// registering Oclgrind's ICD beside PoCL changes no default; under the `oclgrind` wrapper it is
// the only device and is picked. No match: std::runtime_error listing every device that exists.
DeviceInfo select_device(const std::vector<DeviceInfo>& devices, const std::string& selector);

// The selector from --device if given, else from the CN3D_DEVICE environment variable, else "".
std::string device_selector(const std::string& from_command_line);

// A multi-line human description (the `centernet3d devices` output for one device).
std::string describe(const DeviceInfo& info);

}  // namespace cn3d::rt
