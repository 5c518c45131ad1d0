// runtime/limits: GPU-like limits imposed through the environment, the fitting of preferred
// local sizes, and the launches the runtime refuses (with the limit named) instead of handing
// them to a driver that cannot run them.
#include <gtest/gtest.h>

#include <cstdlib>
#include <numeric>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/error.h"
#include "runtime/limits.h"
#include "tests/support/cl_environment.h"

namespace cn3d {
namespace {

using rt::DeviceInfo;
using rt::KernelLimits;

DeviceInfo big_device() {
  DeviceInfo info;
  info.max_work_group_size = 4096;
  info.max_work_item_sizes = {4096, 4096, 4096};
  info.local_memory_bytes = 256 * 1024;
  info.max_allocation_bytes = cl_ulong{1} << 34;
  info.address_bits = 64;
  return info;
}

std::vector<size_t> sizes(const cl::NDRange& range) {
  return {range.get(), range.get() + range.dimensions()};
}

// Sets environment variables for one test and unsets them after.
class ScopedEnvironment {
 public:
  ScopedEnvironment(std::initializer_list<std::pair<const char*, const char*>> values) {
    for (const auto& [name, value] : values) {
      setenv(name, value, 1);
      names_.push_back(name);
    }
  }
  ~ScopedEnvironment() {
    for (const char* name : names_) unsetenv(name);
  }

 private:
  std::vector<const char*> names_;
};

TEST(DeviceLimits, EnvironmentTightensAndNamesEachLimit) {
  const ScopedEnvironment env{{"CN3D_LIMIT_MAX_WORK_GROUP", "256"},
                              {"CN3D_LIMIT_LOCAL_MEM", "32768"},
                              {"CN3D_LIMIT_MAX_ALLOC", "1048576"},
                              {"CN3D_LIMIT_ADDRESS_BITS", "32"},
                              {"CN3D_TUNABLES", "gpu"}};
  DeviceInfo info = big_device();
  rt::apply_environment_limits(info);
  EXPECT_EQ(info.max_work_group_size, 256u);
  EXPECT_EQ(sizes(cl::NDRange(info.max_work_item_sizes[0], info.max_work_item_sizes[1],
                              info.max_work_item_sizes[2])),
            (std::vector<size_t>{256, 256, 256}));
  EXPECT_EQ(info.local_memory_bytes, 32768u);
  EXPECT_EQ(info.max_allocation_bytes, 1048576u);
  EXPECT_EQ(info.address_bits, 32u);
  EXPECT_TRUE(info.gpu_tunables);
  ASSERT_EQ(info.imposed_limits.size(), 4u);
  EXPECT_EQ(info.imposed_limits[0], "max work-group size 256 (CN3D_LIMIT_MAX_WORK_GROUP)");
}

TEST(DeviceLimits, LooserLimitsChangeNothingAndThirtyTwoBitsCapTheAllocation) {
  const ScopedEnvironment env{{"CN3D_LIMIT_MAX_WORK_GROUP", "100000"},
                              {"CN3D_LIMIT_ADDRESS_BITS", "32"}};
  DeviceInfo info = big_device();
  rt::apply_environment_limits(info);
  EXPECT_EQ(info.max_work_group_size, 4096u);
  EXPECT_EQ(info.max_allocation_bytes, (cl_ulong{1} << 32) - 1);
  ASSERT_EQ(info.imposed_limits.size(), 1u);
  EXPECT_FALSE(info.gpu_tunables);
}

TEST(DeviceLimits, MalformedValuesNameTheVariable) {
  for (const char* value : {"32k", "-1", " -1", "+8", "0", "99999999999999999999", ""}) {
    const ScopedEnvironment env{{"CN3D_LIMIT_LOCAL_MEM", value}};
    DeviceInfo info = big_device();
    if (*value == '\0') {
      EXPECT_NO_THROW(rt::apply_environment_limits(info));  // empty: unset
      continue;
    }
    try {
      rt::apply_environment_limits(info);
      ADD_FAILURE() << "accepted " << value;
    } catch (const std::invalid_argument& error) {
      EXPECT_NE(std::string(error.what()).find("CN3D_LIMIT_LOCAL_MEM"), std::string::npos);
    }
  }
  const ScopedEnvironment env{{"CN3D_TUNABLES", "fast"}};
  DeviceInfo info = big_device();
  EXPECT_THROW(rt::apply_environment_limits(info), std::invalid_argument);
}

// The Winograd band budget: KiB as a whole number (0: the whole map); anything else is refused.
TEST(DeviceLimits, WinogradBandBudget) {
  {
    const ScopedEnvironment env{{"CN3D_WINOGRAD_BAND_KIB", "4096"}};
    DeviceInfo info = big_device();
    rt::apply_environment_limits(info);
    EXPECT_EQ(info.winograd_band_kib, 4096);
  }
  {
    const ScopedEnvironment env{{"CN3D_WINOGRAD_BAND_KIB", "0"}};
    DeviceInfo info = big_device();
    rt::apply_environment_limits(info);
    EXPECT_EQ(info.winograd_band_kib, 0);
  }
  for (const char* value : {"8M", "-1", "1.5", "99999999"}) {
    const ScopedEnvironment env{{"CN3D_WINOGRAD_BAND_KIB", value}};
    DeviceInfo info = big_device();
    try {
      rt::apply_environment_limits(info);
      ADD_FAILURE() << "accepted " << value;
    } catch (const std::invalid_argument& error) {
      EXPECT_NE(std::string(error.what()).find("CN3D_WINOGRAD_BAND_KIB"), std::string::npos);
    }
  }
}

TEST(DeviceLimits, PreferredLocalSizesShrinkToDivisorsThatFit) {
  DeviceInfo device = big_device();
  device.max_work_group_size = 16;
  const KernelLimits any_kernel{.work_group_size = 4096};
  // z, then y, then x give way: the pixel dimension stays wide longest.
  EXPECT_EQ(sizes(rt::fit_local_size(device, any_kernel, cl::NDRange(16, 4, 2))),
            (std::vector<size_t>{16, 1, 1}));
  EXPECT_EQ(sizes(rt::fit_local_size(device, any_kernel, cl::NDRange(64))),
            (std::vector<size_t>{16}));
  device.max_work_group_size = 8;
  EXPECT_EQ(sizes(rt::fit_local_size(device, any_kernel, cl::NDRange(12, 1))),
            (std::vector<size_t>{6, 1}));  // a divisor of 12, so a global size of 12k still fits
  device.max_work_group_size = 16;
  EXPECT_EQ(sizes(rt::fit_local_size(device, any_kernel, cl::NDRange(8, 2))),
            (std::vector<size_t>{8, 2}));  // fits already
  // The kernel's own CL_KERNEL_WORK_GROUP_SIZE counts too (register-heavy kernels on a GPU).
  EXPECT_EQ(sizes(rt::fit_local_size(big_device(), KernelLimits{.work_group_size = 32},
                                     cl::NDRange(64, 4))),
            (std::vector<size_t>{32, 1}));
  // Per-dimension limits: a mobile GPU's 64 x 64 x 4.
  device = big_device();
  device.max_work_item_sizes = {64, 64, 4};
  EXPECT_EQ(sizes(rt::fit_local_size(device, any_kernel, cl::NDRange(1, 1, 16))),
            (std::vector<size_t>{1, 1, 4}));
  EXPECT_EQ(rt::fit_local_size(device, any_kernel, cl::NullRange).dimensions(), 0u);
}

const char* kIotaKernel = R"(
__kernel void iota(__global int* out, const int n) {
  const int i = (int)get_global_id(0);
  if (i < n) out[i] = i;
}
)";

const char* kLocalMemoryKernel = R"(
__kernel void staged(__global float* out) {
  __local float tile[4096];
  const int i = (int)get_local_id(0);
  tile[i] = (float)i;
  barrier(CLK_LOCAL_MEM_FENCE);
  out[get_global_id(0)] = tile[(i + 1) % (int)get_local_size(0)];
}
)";

cl::Kernel text_kernel(rt::Context& context, const char* source, const char* name) {
  cl_int status = CL_SUCCESS;
  cl::Kernel kernel(context.program_from_text(source), name, &status);
  rt::check(status, "clCreateKernel");
  return kernel;
}

// A device whose work-groups hold 4 work-items runs a launch that prefers 64, correctly.
TEST(DeviceLimits, LaunchWithATooLargePreferredLocalSizeRunsFitted) {
  DeviceInfo device = test::context().device();
  device.max_work_group_size = 4;
  device.max_work_item_sizes = {4, 4, 4};
  rt::Context context(device);
  cl::Kernel kernel = text_kernel(context, kIotaKernel, "iota");
  const int n = 100;
  rt::Buffer<int> out(context, 128);
  rt::check(kernel.setArg(0, out.cl()), "setArg");
  rt::check(kernel.setArg(1, n), "setArg");
  context.enqueue(kernel, "iota", cl::NDRange(128), cl::NDRange(64));
  context.finish();
  std::vector<int> expected(n);
  std::iota(expected.begin(), expected.end(), 0);
  const auto values = out.read(context.queue());
  EXPECT_EQ(std::vector<int>(values.begin(), values.begin() + n), expected);
}

rt::ClError launch_error(const DeviceInfo& device, const KernelLimits& kernel,
                         const cl::NDRange& global, const cl::NDRange& local) {
  try {
    rt::check_launch(device, kernel, "test_kernel", global, local);
  } catch (const rt::ClError& error) {
    return error;
  }
  return rt::ClError(CL_SUCCESS, "no error");
}

TEST(DeviceLimits, LaunchesBeyondALimitAreRefusedNamingIt) {
  const KernelLimits kernel{.work_group_size = 4096};
  DeviceInfo device = big_device();
  EXPECT_EQ(launch_error(device, kernel, cl::NDRange(96), cl::NDRange(64)).code(),
            CL_INVALID_WORK_GROUP_SIZE);  // does not divide
  EXPECT_EQ(launch_error(device, kernel, cl::NDRange(size_t{1} << 31), cl::NDRange(64)).code(),
            CL_INVALID_GLOBAL_WORK_SIZE);  // past the kernels' int ids
  device.address_bits = 32;
  const auto wide = launch_error(device, kernel, cl::NDRange(65536, 65536), cl::NDRange(64, 1));
  EXPECT_EQ(wide.code(), CL_INVALID_GLOBAL_WORK_SIZE);
  EXPECT_NE(std::string(wide.what()).find("address bits 32"), std::string::npos) << wide.what();
  device = big_device();
  device.max_work_group_size = 64;
  device.imposed_limits = {"max work-group size 64 (CN3D_LIMIT_MAX_WORK_GROUP)"};
  const auto big = launch_error(device, kernel, cl::NDRange(256), cl::NDRange(128));
  EXPECT_EQ(big.code(), CL_INVALID_WORK_GROUP_SIZE);
  EXPECT_NE(std::string(big.what()).find("CN3D_LIMIT_MAX_WORK_GROUP"), std::string::npos)
      << big.what();
  EXPECT_NE(std::string(big.what()).find("test_kernel"), std::string::npos);
  EXPECT_EQ(launch_error(device, kernel, cl::NDRange(256), cl::NDRange(64)).code(), CL_SUCCESS);
}

// Local memory cannot be fitted away: a kernel needing more than the limit is refused.
TEST(DeviceLimits, KernelNeedingMoreLocalMemoryThanTheLimitIsRefused) {
  DeviceInfo device = test::context().device();
  device.local_memory_bytes = 8192;
  device.imposed_limits = {"local memory bytes 8192 (CN3D_LIMIT_LOCAL_MEM)"};
  rt::Context context(device);
  cl::Kernel kernel = text_kernel(context, kLocalMemoryKernel, "staged");
  EXPECT_GE(rt::kernel_limits(kernel, device).local_memory_bytes, 4096u * sizeof(float));
  rt::Buffer<float> out(context, 64);
  rt::check(kernel.setArg(0, out.cl()), "setArg");
  try {
    context.enqueue(kernel, "staged", cl::NDRange(64), cl::NDRange(64));
    FAIL() << "launched a kernel over the local memory limit";
  } catch (const rt::ClError& error) {
    EXPECT_EQ(error.code(), CL_OUT_OF_RESOURCES);
    EXPECT_NE(std::string(error.what()).find("CN3D_LIMIT_LOCAL_MEM"), std::string::npos)
        << error.what();
  }
}

// A buffer too long for the kernels' int indices is refused before any allocation, even where
// the device would allocate it.
TEST(DeviceLimits, BufferBeyondTheIntIndexRangeIsRefused) {
  DeviceInfo device = test::context().device();
  device.max_allocation_bytes = cl_ulong{1} << 40;
  device.global_memory_bytes = cl_ulong{1} << 41;
  rt::Context context(device);
  try {
    rt::Buffer<float> huge(context, size_t{1} << 31);
    FAIL() << "allocated 2^31 floats";
  } catch (const rt::ClError& error) {
    EXPECT_EQ(error.code(), CL_INVALID_BUFFER_SIZE);
    EXPECT_NE(std::string(error.what()).find("int index range"), std::string::npos);
  }
  EXPECT_EQ(context.allocation_count(), 0u);
}

}  // namespace
}  // namespace cn3d
