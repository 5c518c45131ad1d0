#include "tests/support/cl_environment.h"

#include <gtest/gtest.h>

#include <iostream>
#include <memory>

#include "runtime/device.h"

namespace cn3d::test {
namespace {

std::unique_ptr<rt::Context>& slot() {
  static std::unique_ptr<rt::Context> context;
  return context;
}

// Releases the context before the OpenCL library unloads.
class ClEnvironment : public ::testing::Environment {
 public:
  void TearDown() override { slot().reset(); }
};

}  // namespace

// Created on first use, so tests that never touch the device (parsers, evaluation) do not pay
// for the OpenCL set-up.
rt::Context& context() {
  if (!slot()) {
    const auto devices = rt::list_devices();
    auto device = rt::select_device(devices, rt::device_selector(""));
    std::cout << "[ OpenCL   ] platform: " << device.platform_name << " ("
              << device.platform_version << ")\n"
              << "[ OpenCL   ] device:   " << device.summary() << ", driver "
              << device.driver_version << std::endl;
    slot() = std::make_unique<rt::Context>(std::move(device));
  }
  return *slot();
}

}  // namespace cn3d::test

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ::testing::AddGlobalTestEnvironment(new cn3d::test::ClEnvironment);
  return RUN_ALL_TESTS();
}
