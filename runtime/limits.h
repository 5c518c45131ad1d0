// The device limits every launch must respect, the tighter limits a user may impose on top of
// the device's (to run on a CPU what a GPU allows: docs/portability.md), and the fitting of an
// op's preferred work-group size to them. Knows nothing of CenterNet3D.
#pragma once

#include <cstddef>
#include <string>

#include "runtime/cl.h"
#include "runtime/device.h"

namespace cn3d::rt {

// Applies the CN3D_LIMIT_*, CN3D_TUNABLES, CN3D_WINOGRAD_TILE, CN3D_VECTOR_WIDTH and
// CN3D_WINOGRAD_BAND_KIB environment variables to a device just queried (list_devices() calls it):
//   CN3D_LIMIT_MAX_WORK_GROUP=N  work-items per work-group (and per dimension)
//   CN3D_LIMIT_LOCAL_MEM=BYTES   local memory per work-group
//   CN3D_LIMIT_MAX_ALLOC=BYTES   largest single buffer
//   CN3D_LIMIT_ADDRESS_BITS=32   device address width (also caps the largest buffer below 4 GiB)
//   CN3D_TUNABLES=gpu|cpu        which per-device-type tunables the ops take (default: the type)
//   CN3D_WINOGRAD_TILE=2|4|6     the Winograd output tile of the CPU conv tunables
//   (info.winograd_tile)
//   CN3D_VECTOR_WIDTH=8|16       the accumulator width of the CPU Winograd GEMM, sparse conv, DCNv2
//   and transposed conv
//   (info.vector_width)
//   CN3D_WINOGRAD_BAND_KIB=N     the CPU Winograd conv's band of V and M (0: the whole map)
//   (info.winograd_band_kib)
// A limit only ever tightens: one looser than the device's own changes nothing. Each imposed
// limit is listed in info.imposed_limits. A malformed value throws std::invalid_argument naming
// the variable.
void apply_environment_limits(DeviceInfo& info);

// What one built kernel allows on its device (clGetKernelWorkGroupInfo): a register-heavy kernel
// may allow fewer work-items than the device maximum.
struct KernelLimits {
  size_t work_group_size = 0;
  cl_ulong local_memory_bytes = 0;
};
KernelLimits kernel_limits(const cl::Kernel& kernel, const DeviceInfo& device);

// The largest local size not above `preferred` that the device and the kernel allow: each
// dimension is replaced by a divisor of itself (z first, then y, then x, which keeps
// consecutive work-items on consecutive pixels longest) until it fits. A divisor of the
// preferred size still divides a global size rounded up to it, and no kernel of this project
// depends on its work-group shape (no local memory, barriers or group ids: kernel_build_test
// checks), so fitting never changes a result. NullRange stays NullRange (the driver picks).
cl::NDRange fit_local_size(const DeviceInfo& device, const KernelLimits& kernel,
                           const cl::NDRange& preferred);

// Throws ClError naming `name`, the limit and its source (device or CN3D_LIMIT_*) where the
// launch exceeds one: CL_OUT_OF_RESOURCES for the kernel's local memory, CL_INVALID_WORK_GROUP_SIZE
// for a local size (after fitting, only if the caller passes one that does not divide the
// global size), CL_INVALID_GLOBAL_WORK_SIZE for a global size beyond the int range the
// kernels index with or the device's address width.
void check_launch(const DeviceInfo& device, const KernelLimits& kernel, const std::string& name,
                  const cl::NDRange& global, const cl::NDRange& local);

// The kernel's local memory against the device's (imposed) limit, at kernel creation.
void check_local_memory(const DeviceInfo& device, const KernelLimits& kernel,
                        const std::string& name);

}  // namespace cn3d::rt
