// runtime/: device selection, errors, program cache, buffers, arena, profiler.
#include <gtest/gtest.h>

#include <algorithm>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "runtime/arena.h"
#include "runtime/buffer.h"
#include "runtime/device.h"
#include "runtime/embedded_sources.h"
#include "runtime/error.h"
#include "tests/support/cl_environment.h"

namespace cn3d::rt {
namespace {

TEST(ClErrorName, KnownAndUnknownCodes) {
  EXPECT_EQ(cl_error_name(CL_OUT_OF_RESOURCES), "CL_OUT_OF_RESOURCES");
  EXPECT_EQ(cl_error_name(CL_INVALID_KERNEL_NAME), "CL_INVALID_KERNEL_NAME");
  EXPECT_EQ(cl_error_name(-1001), "CL_PLATFORM_NOT_FOUND_KHR");
  EXPECT_EQ(cl_error_name(-4242), "CL_UNKNOWN_ERROR(-4242)");
}

TEST(ClError, MessageCarriesNameWhereAndLog) {
  const ClError error(CL_BUILD_PROGRAM_FAILURE, "clBuildProgram(x.cl)", "x.cl:3: error: boom");
  const std::string message = error.what();
  EXPECT_NE(message.find("clBuildProgram(x.cl) failed: CL_BUILD_PROGRAM_FAILURE"),
            std::string::npos);
  EXPECT_NE(message.find("x.cl:3: error: boom"), std::string::npos);
  EXPECT_EQ(error.code(), CL_BUILD_PROGRAM_FAILURE);
  EXPECT_THROW(check(CL_INVALID_VALUE, "clFoo"), ClError);
  EXPECT_NO_THROW(check(CL_SUCCESS, "clFoo"));
}

TEST(DeviceSelection, SelectorsFindTheTestDevice) {
  const auto devices = list_devices();
  ASSERT_FALSE(devices.empty());
  const DeviceInfo& first = devices.front();
  const std::string index =
      std::to_string(first.platform_index) + ":" + std::to_string(first.device_index);
  EXPECT_EQ(select_device(devices, index).name, first.name);
  EXPECT_EQ(select_device(devices, first.name.substr(0, 4)).name, first.name);
  if (first.is_cpu()) {
    EXPECT_TRUE(select_device(devices, "CPU").is_cpu());
  }
  const DeviceInfo chosen = select_device(devices, "");
  const bool only_simulators = std::all_of(devices.begin(), devices.end(),
                                           [](const DeviceInfo& d) { return d.is_simulator(); });
  const bool any_gpu = std::any_of(devices.begin(), devices.end(), [&](const DeviceInfo& d) {
    return d.is_gpu() && (only_simulators || !d.is_simulator());
  });
  EXPECT_EQ(chosen.is_gpu(), any_gpu);
  EXPECT_EQ(chosen.is_simulator(), only_simulators);
}

DeviceInfo fake_device(int platform, const std::string& platform_name, cl_device_type type) {
  DeviceInfo info;
  info.platform_index = platform;
  info.platform_name = platform_name;
  info.name = platform_name + " device";
  info.type = type;
  return info;
}

// Oclgrind says it is a GPU (and a CPU): were its ICD registered beside PoCL, the default
// would otherwise pick the simulator for every test and command (docs/oclgrind.md).
TEST(DeviceSelection, DefaultsPassOverTheSimulator) {
  const DeviceInfo oclgrind =
      fake_device(0, "Oclgrind", CL_DEVICE_TYPE_GPU | CL_DEVICE_TYPE_CPU | CL_DEVICE_TYPE_DEFAULT);
  const DeviceInfo pocl = fake_device(1, "Portable Computing Language", CL_DEVICE_TYPE_CPU);
  EXPECT_TRUE(oclgrind.is_simulator());
  EXPECT_FALSE(pocl.is_simulator());
  const std::vector<DeviceInfo> both{oclgrind, pocl};
  EXPECT_EQ(select_device(both, "").platform_name, pocl.platform_name);
  EXPECT_EQ(select_device(both, "cpu").platform_name, pocl.platform_name);
  EXPECT_THROW(select_device(both, "gpu"), std::runtime_error);          // no real GPU
  EXPECT_EQ(select_device(both, "oclgrind").platform_name, "Oclgrind");  // by name: yes
  EXPECT_EQ(select_device(both, "0:0").platform_name, "Oclgrind");
  // Under the `oclgrind` wrapper it is the only platform, and every selector finds it.
  const std::vector<DeviceInfo> alone{oclgrind};
  for (const char* selector : {"", "gpu", "cpu"})
    EXPECT_EQ(select_device(alone, selector).platform_name, "Oclgrind") << selector;
}

TEST(DeviceSelection, NoMatchListsWhatExists) {
  const auto devices = list_devices();
  try {
    select_device(devices, "no-such-device-xyz");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("no-such-device-xyz"), std::string::npos);
    EXPECT_NE(message.find(devices.front().summary()), std::string::npos) << message;
  }
  EXPECT_THROW(select_device(devices, "9:9"), std::runtime_error);
}

TEST(KernelSource, IncludesAreInlinedOnce) {
  const std::string text = kernel_source("voxel_features.cl");
  EXPECT_EQ(text.find("\n#include"), std::string::npos);
  EXPECT_NE(text.find("#line 1 \"common.cl\""), std::string::npos);
  EXPECT_NE(text.find("inline float leaky_relu(float x)"), std::string::npos);
  EXPECT_THROW(kernel_source("missing.cl"), std::invalid_argument);
}

TEST(ProgramCache, BuildsOncePerSourceAndOptions) {
  auto& context = test::context();
  const std::string source = "__kernel void k(__global float* x) { x[0] = VALUE; }";
  const size_t before = context.programs_built();
  const auto& a = context.program_from_text(source, BuildOptions().define("VALUE", 1));
  const auto& b = context.program_from_text(source, BuildOptions().define("VALUE", 1));
  const auto& c = context.program_from_text(source, BuildOptions().define("VALUE", 2));
  EXPECT_EQ(&a, &b);
  EXPECT_NE(&a, &c);
  EXPECT_EQ(context.programs_built(), before + 2);
}

TEST(ProgramCache, BuildFailureCarriesTheBuildLog) {
  auto& context = test::context();
  try {
    context.program_from_text(
        "__kernel void broken(__global float* x) { x[0] = undeclared_name; }");
    FAIL() << "expected a build failure";
  } catch (const ClError& error) {
    EXPECT_EQ(error.code(), CL_BUILD_PROGRAM_FAILURE);
    EXPECT_NE(error.build_log().find("undeclared_name"), std::string::npos) << error.build_log();
    EXPECT_NE(std::string(error.what()).find("undeclared_name"), std::string::npos);
  }
}

TEST(Buffer, RoundTripAndRangeChecks) {
  auto& context = test::context();
  Buffer<int> buffer(context, 10);
  const std::vector<int> data = {1, 2, 3, 4, 5};
  buffer.write(context.queue(), data, 5);
  buffer.fill(context.queue(), -1, 5, 0);
  const auto back = buffer.read(context.queue());
  EXPECT_EQ(back, (std::vector<int>{-1, -1, -1, -1, -1, 1, 2, 3, 4, 5}));
  EXPECT_THROW(buffer.write(context.queue(), data, 6), std::out_of_range);
  std::vector<int> too_many(11);
  EXPECT_THROW(buffer.read(context.queue(), std::span<int>(too_many)), std::out_of_range);
  Buffer<float> empty(context, 0);
  EXPECT_EQ(empty.size(), 0u);
  EXPECT_TRUE(empty.read(context.queue()).empty());
}

TEST(Buffer, WriteMappedFillsEveryElementAndUnmapsOnError) {
  auto& context = test::context();
  Buffer<int> buffer(context, 7);
  buffer.write_mapped(context.queue(), [](std::span<int> mapped) {
    ASSERT_EQ(mapped.size(), 7u);
    for (size_t i = 0; i < mapped.size(); ++i) mapped[i] = static_cast<int>(i * i) - 3;
  });
  EXPECT_EQ(buffer.read(context.queue()), (std::vector<int>{-3, -2, 1, 6, 13, 22, 33}));
  // The fill's error comes out, and the buffer is unmapped (its map count, a debugging value
  // in OpenCL 1.2, is exact once the queue has finished).
  EXPECT_THROW(buffer.write_mapped(context.queue(),
                                   [](std::span<int>) { throw std::runtime_error("fill failed"); }),
               std::runtime_error);
  context.queue().finish();
  EXPECT_EQ(buffer.cl().getInfo<CL_MEM_MAP_COUNT>(), 0u);
  buffer.write_mapped(context.queue(),
                      [](std::span<int> mapped) { std::fill(mapped.begin(), mapped.end(), 5); });
  EXPECT_EQ(buffer.read(context.queue()), std::vector<int>(7, 5));
  Buffer<float> empty(context, 0);
  bool called = false;
  empty.write_mapped(context.queue(), [&](std::span<float>) { called = true; });
  EXPECT_FALSE(called);  // nothing to map
}

TEST(BufferArena, PlansThenAllocatesOnce) {
  auto& context = test::context();
  BufferArena arena;
  const auto a = arena.plan<float>("a", 100);
  const auto b = arena.plan<int32_t>("b", 7);
  EXPECT_EQ(arena.planned_bytes(), 100 * 4 + 7 * 4u);
  EXPECT_THROW(arena.get(a), std::logic_error);
  const size_t before = context.allocation_count();
  arena.allocate(context);
  EXPECT_EQ(context.allocation_count(), before + 2);
  EXPECT_EQ(arena.get(a).size(), 100u);
  EXPECT_EQ(arena.get(b).size(), 7u);
  EXPECT_THROW(arena.plan<float>("late", 1), std::logic_error);
  EXPECT_THROW(arena.allocate(context), std::logic_error);
  // Fetching buffers allocates nothing: the steady state of a model.
  for (int i = 0; i < 10; ++i) arena.get(a).fill(context.queue(), 1.0f);
  EXPECT_EQ(context.allocation_count(), before + 2);
  EXPECT_NE(arena.report().find("400 bytes: a"), std::string::npos);
}

TEST(Profiler, AggregatesPerKernelName) {
  Context context(test::context().device(),
                  Context::Options{.profiling = true, .extra_build_options = {}});
  cl::Kernel kernel(context.program_from_text(
                        "__kernel void add1(__global float* x) { x[get_global_id(0)] += 1.0f; }"),
                    "add1");
  Buffer<float> buffer(context, 64);
  buffer.fill(context.queue(), 0.0f);
  ASSERT_EQ(kernel.setArg(0, buffer.cl()), CL_SUCCESS);
  for (int i = 0; i < 3; ++i) context.enqueue(kernel, "add1", cl::NDRange(64));
  const auto& timings = context.profiler().collect();
  ASSERT_EQ(timings.count("add1"), 1u);
  EXPECT_EQ(timings.at("add1").count, 3u);
  EXPECT_GE(timings.at("add1").total_ms, 0.0);
  EXPECT_LE(timings.at("add1").min_ms, timings.at("add1").max_ms);
  EXPECT_EQ(buffer.read(context.queue())[63], 3.0f);
}

}  // namespace
}  // namespace cn3d::rt
